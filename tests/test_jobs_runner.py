"""The job runner on the local process pool: complete jobs, resume, cancel, failing episodes, the embeddable thread."""

from __future__ import annotations

import os
import time

import pytest

from lanechange.core.episode import run_episode
from lanechange.jobs.executors import InlineExecutor, LocalExecutor
from lanechange.jobs.runner import JobRunner
from lanechange.jobs.spec import parse_spec
from lanechange.jobs.store import RECORD_KEYS, Store
from lanechange.jobs.worker import FAULT_SEEDS_ENV, worker_info

TINY = {"planners": ["heuristic"], "lams": [1.0, 2.0], "rhos": [0.0, 1.0], "episodes": 5, "seed": 11}


@pytest.fixture(scope="module")
def pool():
    """One two-worker pool shared by the tests that need real processes."""
    ex = LocalExecutor(2)
    ex.start()
    yield ex
    ex.close()


def test_workers_are_separate_processes_with_one_numba_thread(pool):
    infos = [f.result(timeout=60) for f in [pool._pool.submit(worker_info) for _ in range(4)]]
    assert all(i["numba_threads"] == 1 for i in infos)
    assert all(i["pid"] != os.getpid() for i in infos)


def test_local_job_stores_exactly_the_grid(tmp_path, pool):
    store = Store(tmp_path / "j.sqlite")
    runner = JobRunner(store, pool)
    seen = []
    job_id = runner.submit(TINY)
    job = runner.run_job(job_id, on_progress=seen.append)
    assert job["status"] == "done" and job["episodes_done"] == 20 and job["ran"] == 20 and job["error"] is None
    rows = list(store.episodes(job_id))
    assert sorted((r["cell"], r["episode"]) for r in rows) == [(c, k) for c in range(4) for k in range(5)]
    spec = parse_spec(TINY)
    cells = spec.cells()
    for r in rows:  # every SPEC §8 field, equal to running the same episode here (timings aside)
        assert r["seed"] == 11 + r["episode"]
        ref = run_episode(spec.episode_config(cells[r["cell"]], r["episode"]))
        skip = {"mean_plan_ms", "max_plan_ms"}
        assert {k: r[k] for k in RECORD_KEYS if k not in skip} == {k: ref[k] for k in RECORD_KEYS if k not in skip}
    # Progress: monotone, ends with the final status.
    done = [p.done for p in seen]
    assert done == sorted(done) and seen[-1].status == "done" and seen[-1].done == 20 and seen[-1].fraction == 1.0
    # Same spec again: the job is done, so this is a new job; an unfinished one would be resumed.
    assert runner.submit(TINY) != job_id


def test_resubmitting_an_unfinished_job_resumes_it_and_runs_only_missing_episodes(tmp_path):
    store = Store(tmp_path / "j.sqlite")
    runner = JobRunner(store, InlineExecutor())
    spec = parse_spec(TINY)
    job_id = runner.submit(spec)
    # Pretend an earlier run stored some episodes and then died.
    cells = spec.cells()
    pre = [(c.index, k, run_episode(spec.episode_config(c, k)), 0.0) for c in cells[:3] for k in range(4)]
    store.write_results(job_id, pre, run=0)
    store.request_cancel(job_id)
    assert runner.submit(TINY) == job_id and store.status(job_id) == "queued"
    job = runner.run_job(job_id)
    assert job["status"] == "done" and job["ran"] == 20 - 12 and store.count_episodes(job_id) == 20
    runs = {(r["cell"], r["episode"]): r["run"] for r in store.episodes(job_id)}
    assert sorted(runs.values()) == [0] * 12 + [1] * 8 and job["runs"] == 1


def test_a_failing_episode_is_recorded_and_the_job_completes(tmp_path, monkeypatch):
    monkeypatch.setenv(FAULT_SEEDS_ENV, "13")  # read inside the worker processes
    store = Store(tmp_path / "j.sqlite")
    with LocalExecutor(2) as ex:
        runner = JobRunner(store, ex)
        job_id = runner.submit(TINY)
        job = runner.run_job(job_id)
    assert job["status"] == "done" and job["episodes_done"] == 16 and job["episodes_failed"] == 4
    assert "4 episode(s) raised" in job["error"]
    errors = store.errors(job_id)
    assert [(e["cell"], e["episode"], e["seed"]) for e in errors] == [(c, 2, 13) for c in range(4)]
    assert all("injected fault for seed 13" in e["error"] for e in errors)
    assert all("Traceback (most recent call last)" in e["traceback"] and "run_task" in e["traceback"] for e in errors)
    # Failed episodes are not retried on a plain resume, but are with retry_failed.
    monkeypatch.delenv(FAULT_SEEDS_ENV)
    assert runner.resume(job_id, retry_failed=True)
    job = JobRunner(store, InlineExecutor()).run_job(job_id)
    assert job["status"] == "done" and job["episodes_failed"] == 0 and store.count_episodes(job_id) == 20


def test_cancel_stops_a_running_job_within_seconds(tmp_path, pool):
    store = Store(tmp_path / "j.sqlite")
    runner = JobRunner(store, pool, task_seconds=0.3)
    runner.start()
    try:
        job_id = runner.submit({"planners": "heuristic", "lams": [1.0], "episodes": 40_000})
        deadline = time.monotonic() + 60
        while store.get_job(job_id)["episodes_done"] == 0:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        t0 = time.monotonic()
        assert runner.cancel(job_id)
        while runner.current_job == job_id:
            assert time.monotonic() - t0 < 3.0, "the runner did not stop within 3 s"
            time.sleep(0.02)
        job = store.get_job(job_id)
        assert job["status"] == "cancelled" and 0 < job["episodes_done"] < 40_000
        n = store.count_episodes(job_id)
        time.sleep(0.6)
        assert store.count_episodes(job_id) == n  # nothing is written after the cancel
        assert not runner.cancel(job_id)  # already cancelled
    finally:
        runner.stop()


def test_background_runner_submit_stop_and_resume_on_start(tmp_path):
    store = Store(tmp_path / "j.sqlite")
    progress = []
    runner = JobRunner(store, InlineExecutor(), task_seconds=0.05)
    runner.subscribe(progress.append)
    runner.start()
    assert runner.running
    a = runner.submit(TINY)
    b = runner.submit({**TINY, "episodes": 400})
    assert runner.wait(a, timeout=60) == "done"
    deadline = time.monotonic() + 60
    while store.get_job(b)["episodes_done"] == 0:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    runner.stop()  # b goes back to the queue ...
    assert not runner.running
    job = store.get_job(b)
    assert job["status"] == "queued" and 0 < job["episodes_done"] < 1600
    assert {p.job_id for p in progress} == {a, b} and any(p.status == "done" and p.job_id == a for p in progress)
    runner2 = JobRunner(store, InlineExecutor())
    runner2.start()  # ... and a new runner resumes it
    try:
        assert runner2.wait(b, timeout=120) == "done"
    finally:
        runner2.stop()
    assert store.count_episodes(b) == 1600 and store.get_job(b)["runs"] == 2


def test_unknown_planner_at_run_time_fails_the_job(tmp_path):
    store = Store(tmp_path / "j.sqlite")
    spec = parse_spec({"planners": ["ghost"], "episodes": 2}, context={"known_planners": ["ghost"]})
    job_id = store.create_job(spec)
    job = JobRunner(store, InlineExecutor()).run_job(job_id)
    assert job["status"] == "failed" and "unknown planner 'ghost'" in job["error"]
