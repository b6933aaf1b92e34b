"""rerun recordings: `lanechange record`, the service's recording.rrd and the web viewer, read back with rerun."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from server_helpers import free_port, make_settings

from lanechange.cli.main import main as cli_main
from lanechange.server.app import create_app
from lanechange.server.views.recording import ENTITY_PATHS, EpisodeRecorder, record_episode

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402


def rerun_cli() -> str | None:
    """The `rerun` command shipped in the wheel (next to this interpreter), or on PATH."""
    here = Path(sys.executable).with_name("rerun")
    return str(here) if here.exists() else shutil.which("rerun")


def read_rrd(path: Path) -> tuple[set[str], dict[str, list[int]], list]:
    """Entity paths, the `step` values logged per entity and the blueprint stores of a recording."""
    reader = RrdReader(path)
    steps: dict[str, list[int]] = {}
    paths = set()
    for chunk in reader.stream().to_chunks():
        p = chunk.entity_path.lstrip("/")
        paths.add(p)
        if "step" in chunk.timeline_names:
            steps.setdefault(p, []).extend(chunk.to_record_batch().column("step").to_pylist())
    return paths, steps, reader.blueprints()


def test_record_cli_writes_a_verified_rrd(tmp_path, capsys):
    out = tmp_path / "episode.rrd"
    code = cli_main(
        ["record", "--planner", "pomcpow", "--lam", "1", "--rho", "0.75", "--seed", "2", "--iterations", "50",
         "--max-steps", "6", "--out", str(out), "--quiet"]
    )  # fmt: skip
    assert code == 0
    assert "wrote" in capsys.readouterr().out
    assert out.stat().st_size > 0
    cli = rerun_cli()
    if cli is not None:
        res = subprocess.run([cli, "rrd", "verify", str(out)], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
    paths, steps, blueprints = read_rrd(out)
    assert set(ENTITY_PATHS) <= paths, set(ENTITY_PATHS) - paths
    assert blueprints, "the default blueprint is in the file"
    # One frame per step: s_0 ... s_5 with their decisions, and the final state s_6.
    assert sorted(steps["scene/cars"]) == list(range(7))
    assert sorted(steps["scene/tree"]) == list(range(7))
    assert sorted(steps["scene/particles"]) == list(range(7))
    assert sorted(steps["metrics/plan_ms"]) == list(range(6))
    assert sorted(steps["log/actions"]) == list(range(7))


def test_record_cli_rejects_bad_arguments(tmp_path, capsys):
    assert cli_main(["record", "--planner", "nope", "--out", str(tmp_path / "x.rrd")]) == 2
    assert "--planner" in capsys.readouterr().err
    assert cli_main(["record", "--lam", "-1", "--out", str(tmp_path / "x.rrd")]) == 2
    assert cli_main(["record", "--out", str(tmp_path / "x.txt")]) == 2


def test_file_and_live_grpc_sinks_together(tmp_path):
    from lanechange.core.episode import Episode, EpisodeConfig

    out = tmp_path / "live.rrd"
    rec = EpisodeRecorder(out, grpc_port=free_port())
    assert rec.grpc_uri and rec.grpc_uri.startswith("rerun+http://")
    ep = Episode(EpisodeConfig(planner="heuristic", seed=1))
    frames = record_episode(ep, rec, max_steps=3)
    rec.close()
    assert frames == 4
    _, steps, _ = read_rrd(out)
    assert sorted(steps["scene/cars"]) == [0, 1, 2, 3]


@pytest.fixture
def client(tmp_path):
    app = create_app(make_settings(tmp_path, start_views=True, viser_port=0))
    with TestClient(app) as c:
        yield c


def test_service_recording_endpoint(client, tmp_path):
    r = client.post(
        "/api/episodes",
        json={"planner": "omniscient", "seed": 4, "settings": {"iterations": 30, "depth": 20}},
    )
    assert r.status_code == 201, r.text
    eid = r.json()["id"]
    assert client.post(f"/api/episodes/{eid}/step", json={"n": 3}).status_code == 200
    r = client.get(f"/api/episodes/{eid}/recording.rrd")
    assert r.status_code == 200
    assert r.headers["content-type"] == "application/octet-stream"
    path = tmp_path / "api.rrd"
    path.write_bytes(r.content)
    paths, steps, _ = read_rrd(path)
    assert {"scene/cars", "scene/tree", "scene/values", "metrics/speed", "log/actions"} <= paths
    assert sorted(steps["scene/cars"]) == [0, 1, 2, 3]
    assert client.get("/api/episodes/nope/recording.rrd").status_code == 404
    # The scene the canvas draws.
    s = client.get(f"/api/episodes/{eid}/scene").json()
    assert s["step"] == 3 and s["n_nodes"] > 0 and len(s["seg_points"]) > 0 and s["tree_from_previous"]


def test_web_viewer_served_from_the_wheel(client, tmp_path, monkeypatch):
    monkeypatch.setenv("LANECHANGE_CACHE", str(tmp_path / "cache"))
    r = client.get("/rerun/")
    if r.status_code == 503:
        pytest.skip(f"this rerun build ships no web viewer: {r.json()['detail']}")
    assert r.status_code == 200
    assert "re_viewer.js" in r.text and "fonts.googleapis.com" not in r.text
    js = client.get("/rerun/re_viewer.js")
    assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript")
    wasm = client.get("/rerun/re_viewer_bg.wasm")
    assert wasm.status_code == 200 and wasm.headers["content-type"] == "application/wasm"
    assert wasm.content[:4] == b"\0asm"
    assert client.get("/rerun/../secret").status_code == 404


def _texts(path: Path) -> list[str]:
    out = []
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path == "/log/actions":
            out += [t[0] for t in chunk.to_record_batch().column("TextLog:text").to_pylist()]
    return out


def test_replay_matches_the_live_episode(tmp_path):
    """The service replays an episode from its seed; keeping the tree and rollouts must not change its actions."""
    from lanechange.core.episode import Episode, EpisodeConfig
    from lanechange.server.views.recording import episode_rrd_bytes

    config = EpisodeConfig(planner="qmdp", seed=5, iterations=40, collect_tree=False, collect_rollouts=False)
    live = Episode(config)
    actions = [live.step().action for _ in range(4)]
    good, bad = tmp_path / "good.rrd", tmp_path / "bad.rrd"
    good.write_bytes(episode_rrd_bytes(config, 4, actions))
    bad.write_bytes(episode_rrd_bytes(config, 4, [(a + 1) % 9 for a in actions]))
    assert not any("differ" in t for t in _texts(good))
    assert any("differ" in t for t in _texts(bad))
    assert sum(t.startswith("step ") and "final" not in t for t in _texts(good)) == 4


def test_recording_shows_the_original_runs_plan_times(tmp_path):
    """Plan times in a recording come from the run it replays (issue 10 defect 4), not from the replay."""
    from lanechange.core.episode import EpisodeConfig
    from lanechange.server.views.recording import episode_rrd_bytes

    config = EpisodeConfig(planner="qmdp", seed=5, iterations=40)
    original = [1234.5, 2345.5, 3456.5]
    path = tmp_path / "r.rrd"
    path.write_bytes(episode_rrd_bytes(config, 3, None, original))
    logged = []
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path == "/metrics/plan_ms":
            batch = chunk.to_record_batch()
            if "Scalars:scalars" in batch.column_names:  # (the other chunk is the static series style)
                logged += [v[0] for v in batch.column("Scalars:scalars").to_pylist()]
    assert logged == original
