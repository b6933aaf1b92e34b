"""Fault injection (issue 19, item 7): a full disk (runner, CLI, server, recordings), the store deleted under a
running server, corrupt stores, and a runner that must come back clean after each.  Every test asserts exact rows,
a clear status, and that the service keeps serving.

Covered elsewhere, with the same three assertions, and not repeated here:
- a read-only store or store directory: refused at start in one line, tests/test_hardening_store.py (a store that
  turns read-only mid-run fails its writes like a full disk, SQLITE_READONLY: 503 instead of 507);
- a worker process killed mid-batch: tests/test_jobs_kill.py and the lost-batch retry in tests/test_jobs_runner.py;
- the server (or `lanechange sweep`) killed during a write, then restarted: tests/test_jobs_kill.py
  (SIGKILL mid-sweep, re-run to exact rows) and tests/test_server_jobs.py (server killed, job resumed on restart);
- a Ray node killed mid-sweep: tests/test_jobs_ray_cluster.py.

A full disk is a real one for SQLite: the server process's RLIMIT_FSIZE is lowered from outside (prlimit), so its
next write past the current file sizes fails inside SQLite (SQLITE_IOERR_WRITE), exactly where a full filesystem
fails (SQLITE_FULL); raising the limit again is freeing the disk.  No root, no mount.
"""

from __future__ import annotations

import json
import resource
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from server_helpers import LiveServer

from lanechange.jobs.executors import InlineExecutor
from lanechange.jobs.runner import JobRunner
from lanechange.jobs.spec import parse_spec
from lanechange.jobs.store import Store, StoreError, StoreWriteError

ROOT = Path(__file__).resolve().parents[1]
WAL_ROOM = 48 * 1024  # what a CLI run may add to the store's files before its "disk" is full: the job, a few batches
BATCH_ROOM = 8 * 1024  # what a running job may add: two pages, less than a stored batch needs
GRID = {"planners": ["heuristic"], "lams": [1.0, 2.0], "rhos": [0.0], "episodes": 6, "iterations": 20, "depth": 10}
FULL_EPISODES = 1500
"""Episodes per cell of the job whose disk fills mid-way (test_server_disk_full_mid_job_then_freed)."""


class FlakyStore(Store):
    """A real store whose result writes fail with SQLite's full-disk error while `full` is set."""

    full = False
    writes = 0

    def write_results(self, job_id, rows, errors=(), **kw):  # type: ignore[no-untyped-def]
        self.writes += 1
        if self.full:
            err = sqlite3.OperationalError("database or disk is full")
            err.sqlite_errorname = "SQLITE_FULL"
            raise self._write_failed(err)
        return super().write_results(job_id, rows, errors, **kw)


def rows(store: Store, job_id: int) -> list[tuple[int, int]]:
    return sorted((r["cell"], r["episode"]) for r in store.episodes(job_id))


def test_runner_after_a_failed_write_runs_later_jobs_and_resumes_the_failed_one(tmp_path):
    """D1: the write fails with batches in flight; they are dropped, so the next jobs get only their own results."""
    store = FlakyStore(tmp_path / "j.sqlite")
    runner = JobRunner(store, InlineExecutor(), max_batch=1)  # one episode a batch: two in flight at any time
    failing = runner.submit({**GRID, "seed": 1})
    seen = []

    def fill_disk(p):  # the disk fills after the first stored batch of the job
        seen.append(p.done)
        if p.done >= 1:
            store.full = True

    job = runner.run_job(failing, on_progress=fill_disk)
    assert job["status"] == "failed" and "cannot write the store" in job["error"] and "free on its disk" in job["error"]
    assert job["ran"] == job["episodes_done"] == len(rows(store, failing)) == 1  # counts are what was stored
    assert runner.problem is not None and "database or disk is full" in runner.problem
    assert runner.episodes_per_node.total() == 1  # the lost batch is not counted as run
    store.full = False
    for seed in (2, 3):  # two more jobs to completion, each with exactly its own grid
        other = runner.submit({**GRID, "seed": seed})
        job = runner.run_job(other)
        assert job["status"] == "done", job["error"]
        assert rows(store, other) == [(c, k) for c in range(2) for k in range(6)]
        assert {r["seed"] for r in store.episodes(other)} == {seed + k for k in range(6)}
    assert runner.problem is None
    again = runner.submit({**GRID, "seed": 1})  # the failed spec resumes the same job
    assert again == failing
    job = runner.run_job(again)
    assert job["status"] == "done" and job["ran"] == 11
    assert rows(store, failing) == [(c, k) for c in range(2) for k in range(6)] and store.count_errors(failing) == 0


def test_background_runner_reports_the_problem_until_a_probe_write_succeeds(tmp_path):
    """D1: the embedded runner's health() is what /health shows: not ok while the store refuses writes."""
    store = FlakyStore(tmp_path / "j.sqlite")
    runner = JobRunner(store, InlineExecutor(), heartbeat_s=0.2, poll_s=0.05)
    runner.start()
    try:
        store.full = True
        job_id = runner.submit({**GRID, "seed": 4})
        assert runner.wait(job_id, timeout=60) == "failed"
        ok, why = runner.health()
        assert not ok and "cannot write the store" in why
        store.full = False
        deadline = time.monotonic() + 30
        while not runner.health()[0] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert runner.health() == (True, None)
        assert runner.submit({**GRID, "seed": 4}) == job_id
        assert runner.wait(job_id, timeout=60) == "done"
        assert store.count_episodes(job_id) == 12
    finally:
        runner.stop()


def test_store_write_error_names_the_store_and_free_space(tmp_path):
    store = FlakyStore(tmp_path / "j.sqlite")
    store.full = True
    with pytest.raises(StoreWriteError, match=r"j\.sqlite: cannot write the store: database or disk is full \("):
        store.write_results(1, [])


# ------------------------------------------------------------------------------------------ a real full disk, CLI
SWEEP = [
    "--planners",
    "heuristic",
    "--lams",
    "1,2",
    "--rhos",
    "0",
    "--seed",
    "3",
    "--iterations",
    "20",
    "--depth",
    "10",
]


def fsize_limited(limit: int | None):  # type: ignore[no-untyped-def]
    """A preexec_fn that caps the size of every file the child writes (None: no cap)."""

    def cap() -> None:
        if limit is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))

    return cap


def sweep(db: Path, episodes: int, limit: int | None = None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "lanechange.cli.main", "sweep", *SWEEP, "--episodes", str(episodes)]
    cmd += ["--workers", "1", "--db", str(db), "--json", "--quiet"]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, preexec_fn=fsize_limited(limit))


def test_cli_disk_full_is_one_line_with_true_counts_and_the_job_resumes(tmp_path):
    """D3: the store fills mid-sweep: one stderr line naming the store and the free space, exit 1, the JSON counts
    what is stored, the job is failed (not running); the same command on a still-full disk leaves it resumable; on
    a freed disk it finishes with exactly the grid."""
    db = tmp_path / "full.sqlite"
    Store(db).close()  # the schema, checkpointed into the main file: the run's WAL starts empty
    limit = db.stat().st_size + WAL_ROOM
    proc = sweep(db, 40, limit)
    err = proc.stderr.strip()
    assert proc.returncode == 1, (proc.returncode, err)
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("lanechange sweep: error: ") and str(db) in err and "free on its disk" in err, err
    out = json.loads(proc.stdout)
    with Store(db) as store:
        stored = store.count_episodes(out["job_id"])
        assert 0 < stored < 80, "the disk must fill mid-job"
        assert out["episodes"] == stored and out["ran"] == stored and sum(out["nodes"].values()) == stored
        assert out["status"] == "failed" and store.status(out["job_id"]) == "failed"
        assert f"{stored}/80 episodes stored" in err
    again = sweep(db, 40, limit)  # still full: one line, exit 1, the job never left running
    assert again.returncode == 1 and len(again.stderr.strip().splitlines()) == 1, again.stderr
    with Store(db) as store:
        assert store.status(out["job_id"]) in ("failed", "queued")
    done = sweep(db, 40)
    assert done.returncode == 0, done.stderr
    final = json.loads(done.stdout)
    assert final["job_id"] == out["job_id"] and final["status"] == "done" and final["episodes"] == 80
    with Store(db) as store:
        assert rows(store, final["job_id"]) == [(c, k) for c in range(2) for k in range(40)]


# --------------------------------------------------------------------------------------- a real full disk, server
def wait_status(client: httpx.Client, job_id: int, wanted: tuple[str, ...], timeout: float = 180.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/jobs/{job_id}").json()
        if job["status"] in wanted:
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} never reached {wanted}: {job}")


def wait_health(client: httpx.Client, runner_ok: bool, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        health = client.get("/health").json()
        if health["jobs_runner"] is runner_ok:
            return health
        time.sleep(0.1)
    raise AssertionError(f"/health never said jobs_runner {runner_ok}: {health}")


def store_sizes(db: Path) -> int:
    return max(p.stat().st_size for p in db.parent.iterdir() if p.is_file())


def test_server_disk_full_mid_job_then_freed(tmp_path):
    """D1 end to end: the disk fills during a job (failed, /health says why, reads still served, a new job is
    refused 503/507), then it is freed: /health recovers, two more jobs finish, the failed one resumes to exact
    rows."""
    db = tmp_path / "jobs.sqlite"
    # Heuristic episodes take about a millisecond each: 2 x 1500 are a few seconds of batches, so the disk fills long
    # before the end (2 x 150 could all be written before the limit was set).
    full_grid = {**GRID, "episodes": FULL_EPISODES, "seed": 7}
    with (
        LiveServer(db, env={"LANECHANGE_WARM_UP": "0"}) as server,
        httpx.Client(base_url=server.url, timeout=30) as client,
    ):
        warm = client.post("/api/jobs", json={**GRID, "seed": 100}).json()  # workers exist before the disk fills
        assert wait_status(client, warm["id"], ("done",))["done"] == 12
        job_id = client.post("/api/jobs", json=full_grid).json()["id"]
        deadline = time.monotonic() + 120
        while client.get(f"/api/jobs/{job_id}").json()["done"] == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        resource.prlimit(server.proc.pid, resource.RLIMIT_FSIZE, (store_sizes(db) + BATCH_ROOM, resource.RLIM_INFINITY))
        failed = wait_status(client, job_id, ("failed", "done"))
        assert failed["status"] == "failed" and "cannot write the store" in failed["error"], failed
        assert 0 < failed["done"] < 2 * FULL_EPISODES
        health = wait_health(client, False)
        assert health["status"] == "ok" and "cannot write the store" in health["jobs_problem"]
        assert client.get("/api/jobs").status_code == 200  # reads are served
        refused = client.post("/api/jobs", json={**GRID, "seed": 101})
        assert refused.status_code in (503, 507) and refused.json()["errors"][0]["field"] == "storage", refused.text
        resource.prlimit(server.proc.pid, resource.RLIMIT_FSIZE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
        assert wait_health(client, True)["jobs_problem"] is None
        for seed in (8, 9):
            other = client.post("/api/jobs", json={**GRID, "seed": seed}).json()
            assert wait_status(client, other["id"], ("done", "failed"))["status"] == "done"
            got = client.get(f"/api/jobs/{other['id']}/episodes", params={"limit": 100}).json()
            assert sorted((r["cell"], r["episode"], r["seed"]) for r in got["rows"]) == [
                (c, k, seed + k) for c in range(2) for k in range(6)
            ]
        resumed = client.post("/api/jobs", json=full_grid)
        assert resumed.status_code == 200 and resumed.json()["id"] == job_id and resumed.json()["resumed"]
        now = client.get(f"/api/jobs/{job_id}").json()  # issue 28: it read `failed`, old error, for about 1.5 s
        assert now["status"] in ("queued", "running") and now["error"] is None, now
        assert wait_status(client, job_id, ("done", "failed"))["status"] == "done"
    with Store(db) as store:
        assert rows(store, job_id) == [(c, k) for c in range(2) for k in range(FULL_EPISODES)]
        assert store.count_errors(job_id) == 0


# ------------------------------------------------------------------------------------ corrupt stores, recordings
def test_a_refused_corrupt_store_leaves_nothing_beside_it(tmp_path):
    """D7: the read-only quick check's -wal / -shm are removed again when the file is refused."""
    sound = tmp_path / "sound.sqlite"
    with Store(sound) as store:
        for seed in range(50):
            store.write_results(store.create_job(parse_spec({**GRID, "seed": seed})), [])
    damaged = tmp_path / "damaged.sqlite"
    data = bytearray(sound.read_bytes())
    data[4096 * 2 : 4096 * 4] = b"\xff" * 4096 * 2
    damaged.write_bytes(bytes(data))
    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(b"not a database at all" * 500)
    for path in (damaged, garbage):
        before = path.read_bytes()
        with pytest.raises(StoreError, match="corrupt"):
            Store(path)
        assert path.read_bytes() == before
        assert [p.name for p in tmp_path.iterdir() if p.name.startswith(path.name)] == [path.name]


def test_a_recording_on_a_full_disk_is_507_and_leaves_no_temp_file(tmp_path):
    """D4: the cache write fails for lack of room (the file-size limit of this process, for the one call): the
    error says so (storage_error: 507), and neither the temporary file nor a partial recording stays behind."""
    from lanechange.server.errors import storage_error
    from lanechange.server.views.recording import CacheWriteError, RecordingCache

    cache = RecordingCache(tmp_path / "recordings", max_bytes=1 << 20, max_builds=1)
    cache.root.mkdir()
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, hard))
    try:
        with pytest.raises(CacheWriteError) as info:
            cache._build_and_store("k", lambda: b"r" * 20_000)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert info.value.full and "recordings: cannot write" in str(info.value) and "free on its disk" in str(info.value)
    assert list(cache.root.iterdir()) == []
    err = storage_error(str(info.value), full=info.value.full)
    assert err.status == 507 and err.body()["errors"][0]["field"] == "storage"
    assert cache._build_and_store("k", lambda: b"r" * 20_000) == b"r" * 20_000  # room again: cached
    assert [p.name for p in cache.root.iterdir()] == ["k.rrd"]


def test_store_file_deleted_under_a_running_server(tmp_path):
    """The SQLite file is deleted while the server runs: /health says so at once, every write is refused (503,
    field storage) instead of going into a file nobody can open again, reads never fail with a 500, and a restart
    opens a fresh store at the path."""
    db = tmp_path / "jobs.sqlite"
    with LiveServer(db, env={"LANECHANGE_WARM_UP": "0"}) as server, httpx.Client(base_url=server.url, timeout=30) as c:
        job = c.post("/api/jobs", json={**GRID, "seed": 21}).json()
        assert wait_status(c, job["id"], ("done",))["done"] == 12
        got = c.get(f"/api/jobs/{job['id']}/episodes", params={"limit": 100}).json()["rows"]
        assert sorted((r["cell"], r["episode"]) for r in got) == [(cell, k) for cell in range(2) for k in range(6)]
        db.unlink()
        health = wait_health(c, False)
        assert health["status"] == "ok" and "was deleted while in use" in health["jobs_problem"]
        refused = c.post("/api/jobs", json={**GRID, "seed": 22})
        assert refused.status_code == 503 and refused.json()["errors"][0]["field"] == "storage", refused.text
        assert "was deleted while in use" in refused.json()["detail"]
        for _ in range(5):  # threads with an open connection read the old file; a new one is refused, never a 500
            assert c.get("/api/jobs").status_code in (200, 503)
        assert not db.exists()  # nothing created an empty store in its place
    with LiveServer(db, env={"LANECHANGE_WARM_UP": "0"}) as server, httpx.Client(base_url=server.url, timeout=30) as c:
        assert c.get("/health").json()["jobs_runner"] is True and c.get("/api/jobs").json()["jobs"] == []
