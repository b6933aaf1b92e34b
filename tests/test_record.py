"""The per-episode record has one definition (core.record): the episode, the store and the API all follow it."""

from __future__ import annotations

from pathlib import Path

import pytest

from lanechange.core.episode import Episode, EpisodeConfig
from lanechange.core.record import EPISODE_RECORD, RECORD_KEYS, make_record
from lanechange.jobs.store import EPISODE_FIELDS, Store
from lanechange.server.schemas import EpisodeRecordOut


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


def test_make_record_takes_exactly_the_defined_fields() -> None:
    """A producer must fill every field and no other; values come out in the definition's order and types."""
    rec = Episode(EpisodeConfig(planner="heuristic", seed=1)).run()
    shuffled = {k: rec[k] for k in reversed(RECORD_KEYS)}
    shuffled["seed"] = float(rec["seed"])
    again = make_record(shuffled)
    assert again == rec and tuple(again) == RECORD_KEYS and type(again["seed"]) is int
    with pytest.raises(KeyError, match="missing \\['depth'\\]"):
        make_record({k: v for k, v in rec.items() if k != "depth"})
    with pytest.raises(KeyError, match="unknown \\['colour'\\]"):
        make_record({**rec, "colour": "red"})
