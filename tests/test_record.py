"""The per-episode record has one definition (core.record): the episode, the store and the API all follow it."""

from __future__ import annotations

from pathlib import Path

from core.episode import Episode, EpisodeConfig
from core.record import EPISODE_RECORD, RECORD_KEYS
from jobs.store import EPISODE_FIELDS, Store
from server.schemas import EpisodeRecordOut


def test_episode_store_and_schema_share_the_record_definition(tmp_path: Path) -> None:
    rec = Episode(EpisodeConfig(planner="heuristic", seed=1)).run()
    assert tuple(rec) == RECORD_KEYS
    for f in EPISODE_RECORD:
        assert type(rec[f.name]) is f.type, f.name
    assert tuple(name for name, _ in EPISODE_FIELDS) == RECORD_KEYS
    with Store(tmp_path / "s.sqlite") as store:
        cols = [r[1] for r in store._conn().execute("PRAGMA table_info(episodes)")]
    assert [c for c in cols if c in RECORD_KEYS] == list(RECORD_KEYS)
    props = EpisodeRecordOut.model_json_schema()["properties"]
    assert list(props) == list(RECORD_KEYS)
    assert all(props[f.name]["description"] == f.description for f in EPISODE_RECORD)
    assert EpisodeRecordOut.model_validate(rec).model_dump() == rec
