"""The SQLite job store: schema creation and versioning, round trips, duplicates, interrupted jobs, two writers."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
import textwrap

import pytest

from lanechange.core.episode import run_episode
from lanechange.jobs.spec import parse_spec
from lanechange.jobs.store import RECORD_KEYS, SCHEMA_VERSION, Store, StoreError, new_owner

SPEC = {"planners": ["heuristic"], "lams": [1.0, 2.0], "rhos": [0.0, 1.0], "episodes": 3, "seed": 7}


def test_schema_created_on_first_use(tmp_path):
    path = tmp_path / "sub" / "dir" / "jobs.sqlite"
    store = Store(path)
    assert path.exists() and store.schema_version() == SCHEMA_VERSION
    conn = sqlite3.connect(path)
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert {"schema_version", "jobs", "cells", "episodes", "errors"} <= tables
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    cols = {r[1] for r in conn.execute("PRAGMA table_info(episodes)")}
    assert set(RECORD_KEYS) <= cols and {"job_id", "cell", "episode"} <= cols
    conn.close()
    store.close()
    assert Store(path).schema_version() == SCHEMA_VERSION  # reopening keeps one version row
    assert sqlite3.connect(path).execute("SELECT COUNT(*) FROM schema_version").fetchone()[0] == 1


def test_newer_schema_is_refused(tmp_path):
    path = tmp_path / "jobs.sqlite"
    Store(path).close()
    conn = sqlite3.connect(path)
    conn.execute("UPDATE schema_version SET version = ?", (SCHEMA_VERSION + 1,))
    conn.commit()
    conn.close()
    with pytest.raises(StoreError, match="newer"):
        Store(path)


def test_round_trip(tmp_path):
    store = Store(tmp_path / "jobs.sqlite")
    spec = parse_spec(SPEC)
    job_id = store.create_job(spec)
    job = store.get_job(job_id)
    assert job["status"] == "queued" and job["total"] == 12 and job["progress"] == 0.0
    assert job["spec"] == json.loads(spec.canonical_json()) and job["spec_hash"] == spec.spec_hash()
    assert store.job_spec(job_id) == spec
    assert [c["cell"] for c in store.cells(job_id)] == [0, 1, 2, 3]
    assert store.cells(job_id)[1] | {} == {
        "cell": 1,
        "planner": "heuristic",
        "lam": 1.0,
        "rho_sim": 1.0,
        "rho_plan": 1.0,
        "expansion": 1.0,
        "terminate_unsafe": False,
    }

    cells = spec.cells()
    recs = {(c.index, k): run_episode(spec.episode_config(c, k)) for c in cells[:2] for k in range(2)}
    rows = [(cell, k, rec, 0.01) for (cell, k), rec in recs.items()]
    assert store.write_results(job_id, rows, [(3, 0, 7, "ValueError: x", "Traceback ...")], run=1) == (4, 1)
    # Writing the same episodes again stores nothing twice; an error for a stored episode is ignored.
    assert store.write_results(job_id, rows, [(0, 0, 7, "E", "T")], run=2) == (0, 0)

    back = list(store.episodes(job_id))
    assert len(back) == 4 == store.count_episodes(job_id)
    for row in back:
        rec = recs[(row["cell"], row["episode"])]
        assert {k: row[k] for k in RECORD_KEYS} == rec
        assert row["run"] == 1 and row["job_id"] == job_id
    assert [r["episode"] for r in store.episodes(job_id, cell=1)] == [0, 1]
    errors = store.errors(job_id)
    assert errors == [
        {"cell": 3, "episode": 0, "seed": 7, "error": "ValueError: x", "traceback": "Traceback ...", "run": 1}
    ]
    job = store.get_job(job_id)
    assert (job["episodes_done"], job["episodes_failed"], job["progress"]) == (4, 1, 5 / 12)
    mask = store.finished_mask(job_id, 4, 3)
    assert mask.sum() == 5 and mask[0, :2].all() and mask[3, 0] and not mask[2].any()
    sums = store.cell_sums(job_id)
    assert [s["n"] for s in sums] == [2, 2, 0, 0] and sums[3]["errors"] == 1

    assert store.list_jobs()[0]["id"] == job_id and store.list_jobs(status="done") == []
    assert store.find_unfinished(spec.spec_hash())["id"] == job_id
    assert store.delete_job(job_id) and store.get_job(job_id) is None and store.count_episodes(job_id) == 0


def test_status_claim_cancel_and_interrupted_jobs(tmp_path):
    store = Store(tmp_path / "jobs.sqlite")
    job_id = store.create_job(parse_spec(SPEC))
    me = new_owner()
    assert store.claim(job_id, me) == 1
    assert store.claim(job_id, new_owner()) is None  # a live owner keeps it (this process)
    assert store.requeue_interrupted() == []
    # An owner whose process is gone: re-queued, then claimable again with the next run number.
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    ghost = me.split("|")[0] + "|" + dead.stdout.strip() + "|x"
    store._conn().execute("UPDATE jobs SET owner = ? WHERE id = ?", (ghost, job_id))
    assert store.requeue_interrupted() == [job_id] and store.status(job_id) == "queued"
    assert store.claim(job_id, me) == 2 and store.heartbeat(job_id, me) == "running"
    assert store.heartbeat(job_id, new_owner()) == "lost"  # a runner that was taken over learns it
    assert store.request_cancel(job_id) and store.status(job_id) == "cancelled"
    assert not store.finish(job_id, me, "done")  # a cancelled job stays cancelled
    assert store.find_unfinished(parse_spec(SPEC).spec_hash())["id"] == job_id
    assert store.requeue(job_id) and store.status(job_id) == "queued"
    assert store.claim(job_id, me) == 3 and store.finish(job_id, me, "done")
    assert store.status(job_id) == "done" and store.find_unfinished(parse_spec(SPEC).spec_hash()) is None
    assert not store.request_cancel(job_id)


WRITER = textwrap.dedent(
    """
    import sys, time
    from lanechange.jobs.store import Store
    from lanechange.core.episode import run_episode, EpisodeConfig
    path, job_id, first, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    store = Store(path)
    rec = run_episode(EpisodeConfig(planner="heuristic", seed=0))
    sys.stdout.write("ready\\n"); sys.stdout.flush(); sys.stdin.readline()
    for k in range(first, first + n, 5):
        store.write_results(job_id, [(c, e, rec, 0.0) for c in (0, 1) for e in range(k, min(k + 5, first + n))])
    print("ok")
    """
)


def test_two_processes_write_concurrently(tmp_path):
    path = tmp_path / "jobs.sqlite"
    store = Store(path)
    spec = parse_spec({"planners": "heuristic", "lams": [1, 2], "episodes": 300})
    job_id = store.create_job(spec)
    # Two writers with overlapping episode ranges (100..199 written by both): every row once, counters exact.
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", WRITER, str(path), str(job_id), str(first), "200"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        for first in (0, 100)
    ]
    for p in procs:
        assert p.stdout.readline().strip() == "ready"
    for p in procs:  # release both at once
        p.stdin.write("go\n")
        p.stdin.flush()
    for p in procs:
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 0 and out.strip() == "ok"
    keys = [(r["cell"], r["episode"]) for r in store.episodes(job_id)]
    assert len(keys) == len(set(keys)) == 2 * 300
    assert store.get_job(job_id)["episodes_done"] == 600
