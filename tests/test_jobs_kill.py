"""Crash safety with real processes: SIGKILL `lanechange sweep` mid-job, then re-run it; cancel it from elsewhere."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from lanechange.cli.main import main
from lanechange.jobs.store import Store

ROOT = Path(__file__).resolve().parents[1]
GRID = ["--planners", "heuristic", "--lams", "1,2", "--rhos", "0,1", "--seed", "5"]


def sweep(db: Path, episodes: int) -> subprocess.Popen:
    """`lanechange sweep` in its own process group (so the test can kill everything it started)."""
    cmd = [sys.executable, "-m", "lanechange.cli.main", "sweep", *GRID, "--episodes", str(episodes), "--workers", "2"]
    cmd += ["--db", str(db), "--json", "--quiet"]
    return subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )


def wait_for_rows(db: Path, proc: subprocess.Popen, timeout: float = 90.0) -> int:
    """Block until the sweep has stored some episodes of job 1."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if db.exists():
            job = Store(db).get_job(1)
            if job is not None and job["episodes_done"] > 0:
                return job["episodes_done"]
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    raise AssertionError("the sweep stored nothing")


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    # Zombies of the group count as gone.
    out = subprocess.run(["ps", "-o", "stat=", "-g", str(pgid)], capture_output=True, text=True).stdout.split()
    return any(not s.startswith("Z") for s in out)


def test_sigkill_mid_job_then_rerun_finishes_without_loss_or_repeats(tmp_path):
    db = tmp_path / "jobs.sqlite"
    episodes = 800  # 4 cells: 3200 episodes, a few seconds on two workers
    proc = sweep(db, episodes)
    try:
        wait_for_rows(db, proc)
        proc.send_signal(signal.SIGKILL)  # the runner process only: its workers must notice and exit
        proc.wait(10)
        deadline = time.monotonic() + 10
        while group_alive(proc.pid):
            assert time.monotonic() < deadline, "orphaned workers kept running after the runner was killed"
            time.sleep(0.1)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    store = Store(db)
    job = store.get_job(1)
    before = {(r["cell"], r["episode"]) for r in store.episodes(1)}
    assert job["status"] == "running" and 0 < len(before) == job["episodes_done"] < 4 * episodes

    proc = sweep(db, episodes)  # the same command again: resumes job 1
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    res = json.loads(out)
    assert res["job_id"] == 1 and res["status"] == "done" and res["episodes"] == 4 * episodes
    assert res["ran"] == 4 * episodes - len(before)  # only the missing episodes ran
    rows = list(store.episodes(1))
    keys = [(r["cell"], r["episode"]) for r in rows]
    assert len(keys) == len(set(keys)) == 4 * episodes
    assert set(keys) == {(c, k) for c in range(4) for k in range(episodes)}
    assert {(r["cell"], r["episode"]) for r in rows if r["run"] == 1} == before  # nothing stored was lost
    assert all(r["run"] == 2 for r in rows if (r["cell"], r["episode"]) not in before)
    assert all(r["seed"] == 5 + r["episode"] for r in rows)
    assert [c["n"] for c in res["cells"]] == [episodes] * 4 and store.get_job(1)["runs"] == 2


def test_cancel_from_another_process_stops_the_sweep(tmp_path, capsys):
    db = tmp_path / "jobs.sqlite"
    proc = sweep(db, 100_000)
    try:
        wait_for_rows(db, proc)
        t0 = time.monotonic()
        assert main(["jobs", "cancel", "1", "--db", str(db)]) == 0
        out, _ = proc.communicate(timeout=30)
        assert time.monotonic() - t0 < 5.0
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    res = json.loads(out)
    assert proc.returncode == 1 and res["status"] == "cancelled" and 0 < res["episodes"] < 400_000
    assert main(["jobs", "list", "--db", str(db)]) == 0
    assert "cancelled" in capsys.readouterr().out
