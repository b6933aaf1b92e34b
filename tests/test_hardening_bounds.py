"""Issue 10 defect 2 and issue 12 item 4: one range definition of an episode's config (core.bounds) used by the
CLIs (one line, exit 2), the HTTP API (422 naming the field) and job specs; records validated before they are
written; a finished job's done + failed equal to its stored rows."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from fastapi.testclient import TestClient
from server_helpers import REPO, make_settings

from lanechange.core.bounds import EPISODE_BOUNDS, SEED_MAX, ConfigError, check_value
from lanechange.core.episode import EpisodeConfig, run_episode
from lanechange.jobs.runner import JobRunner
from lanechange.jobs.spec import parse_spec
from lanechange.jobs.store import RecordError, Store, validate_record
from lanechange.jobs.worker import EpisodeTask, run_task
from lanechange.server.app import create_app

ABSURD = {
    "lam": 1e308,
    "rho": 1.5,
    "plan_rho": -0.1,
    "expansion": 1e308,
    "plan_expansion": 0.0,
    "seed": -1,
    "iterations": 0,
    "depth": 10**6,
}


@pytest.mark.parametrize(("field", "value"), sorted(ABSURD.items()))
def test_episode_config_refuses_out_of_range(field, value):
    with pytest.raises(ConfigError) as err:
        EpisodeConfig(**{field: value})
    assert err.value.field == field and "must be in" in err.value.message


def test_non_finite_and_non_numbers_refused():
    for bad in (math.nan, math.inf, "1", True, None):
        with pytest.raises(ConfigError):
            check_value("lam", bad)
    with pytest.raises(ConfigError, match="whole number"):
        check_value("iterations", 2.5)
    assert check_value("seed", SEED_MAX) == SEED_MAX
    with pytest.raises(ConfigError):
        check_value("seed", SEED_MAX + 1)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", "import sys; from cli.main import main; sys.exit(main())", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["episode", "--planner", "heuristic", "--expansion", "1e308"], "--expansion must be in [0.01, 10]"),
        (["episode", "--planner", "heuristic", "--lam", "nan"], "--lam must be a finite number"),
        (
            ["simulate", "--policy", "heuristic", "--rho", "0", "--episodes", "1", "--seed", "0", "--lam", "1e9"],
            "--lam must be in [0, 1e+06]",
        ),
        (
            ["sweep", "--planners", "heuristic", "--expansions", "1e308", "--episodes", "1", "--db", "/dev/null/x"],
            "expansions: must be in [0.01, 10]",
        ),
    ],
)
def test_cli_one_line_exit_2(argv, line):
    proc = run_cli(*argv)
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and line in err and "Traceback" not in err, err


@pytest.fixture
def client(tmp_path):
    settings = make_settings(tmp_path, start_jobs=True, job_backend="inline")
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"expansions": [1e308]}, "expansions"),
        ({"lams": [1.0, 1e308]}, "lams"),
        ({"rhos": [2.0]}, "rhos"),
        ({"seed": SEED_MAX + 1}, "seed"),
    ],
)
def test_job_spec_shares_the_episode_bounds(client, body, field):
    r = client.post("/api/jobs", json={"planners": ["heuristic"], "episodes": 1, **body})
    assert r.status_code == 422, r.text
    assert field in r.json()["detail"] and any(e["field"] == field for e in r.json()["errors"])


def test_episode_endpoint_uses_the_same_bounds(client):
    for field, value in (("expansion", 11.0), ("lam", 2e6), ("seed", -1)):
        r = client.post("/api/episodes", json={field: value})
        assert r.status_code == 422 and any(e["field"] == field for e in r.json()["errors"]), r.text
    r = client.post("/api/episodes", json={"planner": "nosuch"})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "planner"
    schema = client.get("/openapi.json").json()["components"]["schemas"]["EpisodeCreate"]["properties"]
    assert schema["expansion"]["maximum"] == EPISODE_BOUNDS["expansion"].hi


def test_bad_record_is_an_error_never_a_dropped_row(tmp_path):
    record = run_episode(EpisodeConfig(seed=1))
    validate_record(record)
    store = Store(tmp_path / "s.sqlite")
    job = store.create_job(parse_spec({"planners": ["heuristic"], "episodes": 2}))
    bad = dict(record, min_speed=math.nan)
    with pytest.raises(RecordError, match="min_speed"):
        store.write_results(job, [(0, 0, record, 0.1), (0, 1, bad, 0.1)])
    assert store.count_episodes(job) == 0  # nothing of the batch was written
    for broken in ({k: v for k, v in record.items() if k != "steps"}, dict(record, steps=2.5), dict(record, lam=None)):
        with pytest.raises(RecordError):
            validate_record(broken)


def test_worker_turns_an_out_of_range_stored_config_into_an_error_with_traceback():
    # A config written before the bounds existed (an old stored spec) is an episode error, not a NaN row.
    config = EpisodeConfig(planner="heuristic", seed=2)
    object.__setattr__(config, "expansion", 1e308)
    from dataclasses import asdict

    out = run_task(EpisodeTask(1, 0, 0, asdict(config)))
    assert out.record is None and "expansion" in out.error and "Traceback" in out.traceback, out


def test_finished_job_counts_match_its_rows(tmp_path):
    store = Store(tmp_path / "s.sqlite")
    runner = JobRunner(store, backend="inline")
    job = runner.run_job(store.create_job(parse_spec({"planners": ["heuristic"], "lams": [1, 2], "episodes": 2})))
    assert job["status"] == "done" and job["episodes_done"] == store.count_episodes(job["id"]) == 4
    assert runner._count_mismatch(job) is None
    with store._write() as conn:  # a row lost behind the runner's back
        conn.execute("DELETE FROM episodes WHERE job_id = ? AND cell = 1 AND episode = 1", (job["id"],))
    assert "store holds 3 episode rows" in runner._count_mismatch(store.get_job(job["id"]))
