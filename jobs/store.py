"""Durable job store: one SQLite file (WAL), a small repository layer, schema versioned, created on first use.

Tables: ``jobs`` (spec JSON and hash, status, progress counters, timestamps, error, owner and heartbeat, and the
code that ran it: jobs.provenance; added to older files as NULL columns, read as "unknown"),
``cells`` (the grid of each job), ``episodes`` (one row per finished episode with every SPEC §8 field, primary key
(job, cell, episode) so nothing is stored twice), ``errors`` (episodes that raised, with the traceback) and
``schema_version``.  Every process and every thread gets its own connection; writes are short IMMEDIATE
transactions, so several runner processes and readers can share one file.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import sqlite3
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lanechange.core.record import EPISODE_RECORD, RECORD_KEYS
from lanechange.jobs.provenance import Provenance, appended
from lanechange.jobs.provenance import current as current_code
from lanechange.jobs.spec import JobSpec

SCHEMA_VERSION = 2
STATUSES = ("queued", "running", "done", "failed", "cancelled")
UNFINISHED = ("queued", "running", "failed", "cancelled")
STALE_HEARTBEAT_S = 120.0
"""A running job whose owner has not written for this long is considered interrupted."""
PROBE_BYTES = 256 * 1024
"""What Store.probe_write writes: about one large batch of results, so a probe that passes means a batch fits."""

_SQL_TYPES = {str: "TEXT NOT NULL", float: "REAL NOT NULL", int: "INTEGER NOT NULL", bool: "INTEGER NOT NULL"}
# The SPEC §8 per-episode record (core.record, its one definition), in storage order, with SQLite types.
EPISODE_FIELDS: tuple[tuple[str, str], ...] = tuple((f.name, _SQL_TYPES[f.type]) for f in EPISODE_RECORD)
_BOOL_KEYS = tuple(f.name for f in EPISODE_RECORD if f.type is bool)


class RecordError(ValueError):
    """An episode record that cannot be stored as it is (a missing, non-finite or mistyped field)."""


def validate_record(rec: dict[str, Any]) -> None:
    """Check a record against EPISODE_FIELDS before it is written: every field present, REAL fields finite numbers,
    INTEGER fields whole numbers, TEXT fields strings.  SQLite would store a NaN as NULL and the NOT NULL column
    would refuse the row, so a bad record must fail here, loudly, as an episode error (issue 10, defect 2)."""
    for name, kind in EPISODE_FIELDS:
        if name not in rec or rec[name] is None:
            raise RecordError(f"record field {name!r} is missing")
        v = rec[name]
        if isinstance(v, np.generic):
            v = v.item()
        sql_type = kind.split()[0]
        if sql_type == "TEXT":
            ok = isinstance(v, str)
        elif sql_type == "INTEGER":
            ok = isinstance(v, bool | int) or (isinstance(v, float) and math.isfinite(v) and v.is_integer())
        else:
            ok = isinstance(v, bool | int) or (isinstance(v, float) and math.isfinite(v))
        if not ok:
            raise RecordError(
                f"record field {name!r} = {v!r} is not a {'finite ' if sql_type == 'REAL' else ''}{sql_type} value"
            )


_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS jobs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    study TEXT NOT NULL,
    spec TEXT NOT NULL,
    spec_hash TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ({", ".join(repr(s) for s in STATUSES)})),
    total INTEGER NOT NULL,
    episodes_done INTEGER NOT NULL DEFAULT 0,
    episodes_failed INTEGER NOT NULL DEFAULT 0,
    runs INTEGER NOT NULL DEFAULT 0,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    updated_at REAL NOT NULL,
    error TEXT,
    owner TEXT,
    heartbeat REAL,
    backend TEXT,
    code_version TEXT,
    kernel_hash TEXT
);
CREATE INDEX IF NOT EXISTS jobs_spec_hash ON jobs (spec_hash);
CREATE INDEX IF NOT EXISTS jobs_status ON jobs (status);
CREATE TABLE IF NOT EXISTS cells (
    job_id INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    cell INTEGER NOT NULL,
    planner TEXT NOT NULL,
    lam REAL NOT NULL,
    rho_sim REAL NOT NULL,
    rho_plan REAL NOT NULL,
    expansion REAL NOT NULL,
    terminate_unsafe INTEGER NOT NULL,
    PRIMARY KEY (job_id, cell)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS episodes (
    job_id INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    cell INTEGER NOT NULL,
    episode INTEGER NOT NULL,
    {", ".join(f"{name} {kind}" for name, kind in EPISODE_FIELDS)},
    elapsed_s REAL,
    run INTEGER,
    node TEXT,
    created_at REAL NOT NULL,
    PRIMARY KEY (job_id, cell, episode)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS job_labels (
    job_id INTEGER PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    label TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS errors (
    job_id INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    cell INTEGER NOT NULL,
    episode INTEGER NOT NULL,
    seed INTEGER NOT NULL,
    error TEXT NOT NULL,
    traceback TEXT NOT NULL,
    run INTEGER,
    created_at REAL NOT NULL,
    PRIMARY KEY (job_id, cell, episode)
) WITHOUT ROWID;
"""

_JOB_COLUMNS = (
    "id, study, spec, spec_hash, status, total, episodes_done, episodes_failed, runs, created_at, started_at, "
    "finished_at, updated_at, error, owner, heartbeat, backend, code_version, kernel_hash"
)


class StoreError(RuntimeError):
    """The store file cannot be used (e.g. written by a newer schema)."""


class StoreWriteError(StoreError):
    """A write the store could not make: the disk is full, the file or its directory became read-only or vanished,
    an I/O error (issue 19, D1/D3).  The message names the store and the free space on its filesystem; the
    transaction was rolled back, so nothing of it is stored.  `full`: the disk is out of space (HTTP 507, else 503)."""

    def __init__(self, message: str, *, full: bool) -> None:
        super().__init__(message)
        self.full = full


# SQLite result codes of a write that failed for lack of room or access, not of the data (sqlite3 error names).
_WRITE_FAILURES = ("SQLITE_FULL", "SQLITE_IOERR", "SQLITE_READONLY", "SQLITE_CANTOPEN", "SQLITE_CORRUPT")
SIDE_FILES = ("-wal", "-shm", "-journal")
"""SQLite's files beside a store."""


def free_bytes(path: str | os.PathLike[str]) -> int | None:
    """Free bytes on the filesystem that holds `path` (its directory when it does not exist), None if unknown."""
    target = Path(path)
    for candidate in (target, *target.parents):
        try:
            return shutil.disk_usage(candidate).free
        except OSError:
            continue
    return None


def format_bytes(n: int | None) -> str:
    """1536 -> '1.5 KiB' (None -> 'unknown')."""
    if n is None:
        return "unknown"
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    raise AssertionError("unreachable")


def quick_check(path: str | os.PathLike[str]) -> str | None:
    """SQLite's ``PRAGMA quick_check`` on a read-only connection: None when the file is sound, else the problem.

    A read-only connection may create the -wal / -shm side files; when the file is refused they are removed again if
    this check created them, so a corrupt store is left exactly as it was found (issue 19, D7)."""
    path = Path(path)
    existed = {suffix for suffix in SIDE_FILES if Path(f"{path}{suffix}").exists()}
    problem = _quick_check(path)
    if problem is not None:
        for suffix in SIDE_FILES:
            side = Path(f"{path}{suffix}")
            if suffix not in existed and side.exists():
                side.unlink(missing_ok=True)
    return problem


def _quick_check(path: Path) -> str | None:
    uri = f"{path.resolve().as_uri()}?mode=ro"
    try:
        conn = sqlite3.connect(uri, uri=True, timeout=10.0)
    except sqlite3.Error as exc:
        return str(exc)
    try:
        rows = conn.execute("PRAGMA quick_check").fetchall()
    except sqlite3.DatabaseError as exc:  # "file is not a database", "database disk image is malformed"
        return str(exc)
    finally:
        conn.close()
    result = "; ".join(str(r[0]) for r in rows[:3])
    return None if result == "ok" else result


def default_db_path() -> Path:
    """LANECHANGE_DB, else data/jobs.sqlite under the working directory."""
    return Path(os.environ.get("LANECHANGE_DB", "data/jobs.sqlite"))


def new_owner() -> str:
    """An owner token for a runner: host, pid and a random suffix."""
    return f"{socket.gethostname()}|{os.getpid()}|{uuid.uuid4().hex[:8]}"


def owner_alive(owner: str | None) -> bool:
    """Whether the runner that wrote `owner` may still be alive (always True for another host)."""
    if not owner:
        return False
    try:
        host, pid_s, _ = owner.split("|", 2)
        pid = int(pid_s)
    except ValueError:
        return False
    if host != socket.gethostname():
        return True
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return _not_zombie(pid)


def _not_zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _job_row(row: sqlite3.Row) -> dict[str, Any]:
    job = dict(row)
    job["spec"] = json.loads(job["spec"])
    done = job["episodes_done"] + job["episodes_failed"]
    job["progress"] = done / job["total"] if job["total"] else 1.0
    return job


class Store:
    """Repository over one SQLite file; safe to share between threads (one connection per thread)."""

    def __init__(self, path: str | os.PathLike[str] | None = None, *, timeout_s: float = 60.0) -> None:
        self.path = Path(path) if path is not None else default_db_path()
        self.timeout_s = timeout_s
        self._local = threading.local()
        self._conns: list[sqlite3.Connection] = []
        self._lock = threading.Lock()
        if str(self.path) != ":memory:":
            self._preflight()
        try:
            self._init_schema()
        except StoreWriteError:
            self.close()
            raise
        except sqlite3.DatabaseError as exc:  # e.g. "database is locked" for longer than timeout_s
            self.close()
            raise StoreError(f"{self.path}: cannot initialise the store: {exc}") from None
        self._identity = self._file_identity()

    def _file_identity(self) -> tuple[int, int] | None:
        """(device, inode) of the store file now; None when it is gone (or the store is in memory)."""
        if str(self.path) == ":memory:":
            return None
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            return None
        return st.st_dev, st.st_ino

    def check_file(self) -> None:
        """StoreWriteError when the file this store opened was deleted or replaced since (issue 19, item 7): the
        connections still open write into a file nobody can open again, and a new one would start an empty store,
        so every write and every new connection is refused with this until the service opens the store again."""
        opened = getattr(self, "_identity", None)
        if opened is None:
            return
        now = self._file_identity()
        if now != opened:
            what = "deleted" if now is None else "replaced"
            raise StoreWriteError(
                f"{self.path}: the store file was {what} while in use; nothing more is written to it "
                "(restart the service to open the store at this path again)",
                full=False,
            )

    def _preflight(self) -> None:
        """Before anything is written: the location must be writable and an existing file must pass SQLite's
        quick check (read-only, so a corrupt file is never modified).  StoreError naming the file otherwise."""
        path = self.path
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(f"{path}: cannot create the directory {path.parent}: {exc.strerror or exc}") from None
        if not path.exists():
            if not os.access(path.parent, os.W_OK | os.X_OK):
                raise StoreError(f"{path}: cannot create the store: the directory {path.parent} is not writable")
            return
        if not path.is_file():
            raise StoreError(f"{path}: not a regular file")
        if not os.access(path, os.R_OK | os.W_OK) or not os.access(path.parent, os.W_OK | os.X_OK):
            raise StoreError(f"{path}: the store (or its directory, for the WAL files) is not writable")
        problem = quick_check(path)
        if problem is not None:
            raise StoreError(f"{path}: the store is corrupt ({problem}); it was left untouched")

    # -- connections -------------------------------------------------------------------------------------------
    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            self.check_file()  # never create an empty store where the opened one was deleted
            conn = sqlite3.connect(self.path, timeout=self.timeout_s, isolation_level=None, check_same_thread=False)
            conn.row_factory = sqlite3.Row
            conn.execute(f"PRAGMA busy_timeout = {int(self.timeout_s * 1000)}")
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute("PRAGMA synchronous = NORMAL")
            conn.execute("PRAGMA foreign_keys = ON")
            self._local.conn = conn
            with self._lock:
                self._conns.append(conn)
        return conn

    def _write(self) -> _Tx:
        self.check_file()
        return _Tx(self._conn(), self._write_failed)

    def _write_failed(self, exc: sqlite3.Error) -> StoreWriteError | None:
        """A failed write as a StoreWriteError naming the store and its free space, or None when the failure is about
        the data (a constraint) or a lock; this thread's connection is dropped, so the next write opens a fresh one
        (a connection that met an I/O error may stay unusable)."""
        name = getattr(exc, "sqlite_errorname", "") or ""
        if not name.startswith(_WRITE_FAILURES):
            return None
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            self._local.conn = None
            with self._lock:
                if conn in self._conns:
                    self._conns.remove(conn)
            try:
                conn.close()
            except sqlite3.Error:
                pass
        free = free_bytes(self.path)
        return StoreWriteError(
            f"{self.path}: cannot write the store: {exc} ({format_bytes(free)} free on its disk)",
            full=name == "SQLITE_FULL" or free == 0,
        )

    def probe_write(self) -> None:
        """Write and delete PROBE_BYTES in two committed transactions: raises StoreWriteError when the store cannot
        take a batch of results now (a full disk, a read-only file), else returns.  The runner's health check."""
        with self._write() as conn:
            conn.execute("CREATE TABLE IF NOT EXISTS write_probe (data BLOB NOT NULL)")
            conn.execute("INSERT INTO write_probe (data) VALUES (zeroblob(?))", (PROBE_BYTES,))
        with self._write() as conn:
            conn.execute("DELETE FROM write_probe")

    def close(self) -> None:
        """Close every connection this object opened."""
        with self._lock:
            for conn in self._conns:
                try:
                    conn.close()
                except sqlite3.ProgrammingError:
                    pass
            self._conns.clear()
        self._local = threading.local()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _init_schema(self) -> None:
        with self._write() as conn:
            # executescript() would commit on its own; run the statements one by one inside the transaction.
            for stmt in _SCHEMA.split(";"):
                if stmt.strip():
                    conn.execute(stmt)
            row = conn.execute("SELECT version FROM schema_version").fetchone()
            if row is None:
                conn.execute("INSERT INTO schema_version (version) VALUES (?)", (SCHEMA_VERSION,))
            elif row[0] > SCHEMA_VERSION:
                raise StoreError(f"{self.path}: schema version {row[0]} is newer than this code's ({SCHEMA_VERSION})")
            elif row[0] == 1:  # version 2 records the search depth; version 1 rows take their job's
                conn.execute("ALTER TABLE episodes ADD COLUMN depth INTEGER NOT NULL DEFAULT 0")
                conn.execute(
                    "UPDATE episodes SET depth = (SELECT json_extract(spec, '$.depth') FROM jobs WHERE id = job_id)"
                )
                conn.execute("UPDATE schema_version SET version = ?", (SCHEMA_VERSION,))
            columns = {r[1] for r in conn.execute("PRAGMA table_info(episodes)")}
            if "node" not in columns:  # where an episode ran (additive, nullable: older rows have none)
                conn.execute("ALTER TABLE episodes ADD COLUMN node TEXT")
            job_columns = {r[1] for r in conn.execute("PRAGMA table_info(jobs)")}
            for name in ("code_version", "kernel_hash"):  # provenance (jobs.provenance; NULL reads as "unknown")
                if name not in job_columns:
                    conn.execute(f"ALTER TABLE jobs ADD COLUMN {name} TEXT")

    def schema_version(self) -> int:
        """The schema version recorded in the file."""
        return int(self._conn().execute("SELECT version FROM schema_version").fetchone()[0])

    # -- jobs --------------------------------------------------------------------------------------------------
    def create_job(self, spec: JobSpec, *, status: str = "queued", code: Provenance | None = None) -> int:
        """Insert a job and its cells, with the code that makes it (default: this process's, jobs.provenance);
        returns the new job id."""
        now = time.time()
        cells = spec.cells()
        code = code or current_code()
        with self._write() as conn:
            cur = conn.execute(
                "INSERT INTO jobs (study, spec, spec_hash, status, total, created_at, updated_at, code_version, "
                "kernel_hash) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    spec.study,
                    spec.canonical_json(),
                    spec.spec_hash(),
                    status,
                    spec.total_episodes,
                    now,
                    now,
                    code.version,
                    code.kernels,
                ),
            )
            job_id = int(cur.lastrowid)
            conn.executemany(
                "INSERT INTO cells (job_id, cell, planner, lam, rho_sim, rho_plan, expansion, terminate_unsafe) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                [
                    (job_id, c.index, c.planner, c.lam, c.rho_sim, c.rho_plan, c.expansion, int(c.terminate_unsafe))
                    for c in cells
                ],
            )
        return job_id

    def record_code(self, job_id: int, code: Provenance) -> None:
        """Add `code` as the latest code that ran a job (jobs.provenance.appended; nothing when it already is)."""
        with self._write() as conn:
            row = conn.execute("SELECT id, code_version, kernel_hash FROM jobs WHERE id = ?", (job_id,)).fetchone()
            cols = None if row is None else appended(dict(row), code)
            if cols is not None:
                conn.execute("UPDATE jobs SET code_version = ?, kernel_hash = ? WHERE id = ?", (*cols, job_id))

    def get_job(self, job_id: int) -> dict[str, Any] | None:
        """One job as a dict (spec parsed, progress in [0, 1]), or None."""
        row = self._conn().execute(f"SELECT {_JOB_COLUMNS} FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return _job_row(row) if row is not None else None

    def job_spec(self, job_id: int) -> JobSpec:
        """The stored spec of a job (validated without re-checking planner names)."""
        row = self._conn().execute("SELECT spec FROM jobs WHERE id = ?", (job_id,)).fetchone()
        if row is None:
            raise KeyError(job_id)
        data = json.loads(row[0])
        return JobSpec.model_validate(data, context={"known_planners": data["planners"], "max_episodes": 1 << 62})

    def list_jobs(self, status: str | Sequence[str] | None = None, limit: int | None = None) -> list[dict[str, Any]]:
        """Jobs, newest first, optionally filtered by status."""
        sql = f"SELECT {_JOB_COLUMNS} FROM jobs"
        params: list[Any] = []
        if status is not None:
            statuses = [status] if isinstance(status, str) else list(status)
            sql += f" WHERE status IN ({', '.join('?' * len(statuses))})"
            params += statuses
        sql += " ORDER BY id DESC"
        if limit is not None:
            sql += " LIMIT ?"
            params.append(int(limit))
        return [_job_row(r) for r in self._conn().execute(sql, params)]

    def find_done(self, spec_hash: str) -> dict[str, Any] | None:
        """The newest finished (done) job with this spec hash, or None."""
        return self._newest_job(spec_hash, "status = 'done'")

    def find_unfinished(self, spec_hash: str) -> dict[str, Any] | None:
        """The newest job with this spec hash that is not done, or None."""
        return self._newest_job(spec_hash, "status != 'done'")

    def _newest_job(self, spec_hash: str, status_clause: str) -> dict[str, Any] | None:
        sql = f"SELECT {_JOB_COLUMNS} FROM jobs WHERE spec_hash = ? AND {status_clause} ORDER BY id DESC LIMIT 1"
        row = self._conn().execute(sql, (spec_hash,)).fetchone()
        return _job_row(row) if row is not None else None

    def set_status(
        self, job_id: int, status: str, *, error: str | None = None, only_from: Sequence[str] | None = None
    ) -> bool:
        """Set a job's status (optionally only from given statuses); returns whether it changed."""
        if status not in STATUSES:
            raise ValueError(f"unknown status {status!r}")
        now = time.time()
        sql = "UPDATE jobs SET status = ?, updated_at = ?, error = ?"
        params: list[Any] = [status, now, error]
        if status in ("done", "failed", "cancelled"):
            sql += ", finished_at = ?"
            params.append(now)
        if status != "running":
            sql += ", owner = NULL"
        sql += " WHERE id = ?"
        params.append(job_id)
        if only_from is not None:
            sql += f" AND status IN ({', '.join('?' * len(only_from))})"
            params += list(only_from)
        with self._write() as conn:
            return conn.execute(sql, params).rowcount > 0

    def request_cancel(self, job_id: int) -> bool:
        """Mark a queued or running job cancelled; its runner notices within a poll interval."""
        return self.set_status(job_id, "cancelled", only_from=("queued", "running"))

    def requeue(self, job_id: int, *, retry_failed: bool = False) -> bool:
        """Put an unfinished job (not running under a live owner) back in the queue; optionally clear its errors."""
        with self._write() as conn:
            row = conn.execute("SELECT status, owner, heartbeat FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if row is None or row["status"] == "done" and not retry_failed:
                return False
            if row["status"] == "running" and self._live(row["owner"], row["heartbeat"]):
                return False
            if retry_failed:
                n = conn.execute("DELETE FROM errors WHERE job_id = ?", (job_id,)).rowcount
                conn.execute("UPDATE jobs SET episodes_failed = episodes_failed - ? WHERE id = ?", (n, job_id))
                if n == 0 and row["status"] == "done":
                    return False
            conn.execute(
                "UPDATE jobs SET status = 'queued', owner = NULL, error = NULL, finished_at = NULL, updated_at = ? "
                "WHERE id = ?",
                (time.time(), job_id),
            )
        return True

    @staticmethod
    def _live(owner: str | None, heartbeat: float | None) -> bool:
        if not owner_alive(owner):
            return False
        return heartbeat is not None and time.time() - heartbeat < STALE_HEARTBEAT_S

    def is_live(self, job: dict[str, Any]) -> bool:
        """Whether a job dict (from get_job) is running under a runner that is still alive."""
        return job["status"] == "running" and self._live(job["owner"], job["heartbeat"])

    def requeue_interrupted(self) -> list[int]:
        """Re-queue running jobs whose runner died (dead pid on this host, or a stale heartbeat)."""
        out = []
        for job in self.list_jobs(status="running"):
            if not self._live(job["owner"], job["heartbeat"]) and self.requeue(job["id"]):
                out.append(job["id"])
        return out

    def claim(self, job_id: int, owner: str, *, backend: str | None = None) -> int | None:
        """Atomically take a queued (or interrupted) job for `owner`; returns the run number, or None."""
        now = time.time()
        with self._write() as conn:
            row = conn.execute("SELECT status, owner, heartbeat, runs FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if row is None:
                return None
            if row["status"] == "running":
                if row["owner"] != owner and self._live(row["owner"], row["heartbeat"]):
                    return None
            elif row["status"] != "queued":
                return None
            run = int(row["runs"]) + 1
            conn.execute(
                "UPDATE jobs SET status = 'running', owner = ?, heartbeat = ?, runs = ?, backend = ?, error = NULL, "
                "started_at = COALESCE(started_at, ?), finished_at = NULL, updated_at = ? WHERE id = ?",
                (owner, now, run, backend, now, now, job_id),
            )
        return run

    def heartbeat(self, job_id: int, owner: str) -> str | None:
        """Refresh the owner's heartbeat; returns the job's status, "lost" if another runner took it over, or None
        if the job is gone."""
        with self._write() as conn:
            conn.execute("UPDATE jobs SET heartbeat = ? WHERE id = ? AND owner = ?", (time.time(), job_id, owner))
            row = conn.execute("SELECT status, owner FROM jobs WHERE id = ?", (job_id,)).fetchone()
        if row is None:
            return None
        if row["status"] == "running" and row["owner"] != owner:
            return "lost"
        return str(row["status"])

    def status(self, job_id: int) -> str | None:
        """A job's status, or None."""
        row = self._conn().execute("SELECT status FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return None if row is None else str(row[0])

    def finish(self, job_id: int, owner: str, status: str, error: str | None = None) -> bool:
        """End the owner's run: set done/failed/cancelled/queued unless someone else changed it meanwhile."""
        now = time.time()
        fin = now if status in ("done", "failed", "cancelled") else None
        with self._write() as conn:
            cur = conn.execute(
                "UPDATE jobs SET status = ?, error = ?, owner = NULL, finished_at = ?, updated_at = ? "
                "WHERE id = ? AND owner = ? AND status = 'running'",
                (status, error, fin, now, job_id, owner),
            )
            return cur.rowcount > 0

    def delete_job(self, job_id: int) -> bool:
        """Delete a job with its cells, episodes and errors."""
        with self._write() as conn:
            for table in ("episodes", "errors", "cells", "job_labels"):
                conn.execute(f"DELETE FROM {table} WHERE job_id = ?", (job_id,))
            return conn.execute("DELETE FROM jobs WHERE id = ?", (job_id,)).rowcount > 0

    def set_label(self, job_id: int, label: str) -> None:
        """A researcher's name for a job (an empty label removes it); labels never change the spec or its hash."""
        with self._write() as conn:
            if label:
                conn.execute(
                    "INSERT INTO job_labels (job_id, label) VALUES (?, ?) "
                    "ON CONFLICT (job_id) DO UPDATE SET label = excluded.label",
                    (job_id, label),
                )
            else:
                conn.execute("DELETE FROM job_labels WHERE job_id = ?", (job_id,))

    def labels(self, job_ids: Sequence[int]) -> dict[int, str]:
        """The labels of these jobs (those that have one)."""
        ids = [int(i) for i in job_ids]
        if not ids:
            return {}
        rows = self._conn().execute(
            f"SELECT job_id, label FROM job_labels WHERE job_id IN ({', '.join('?' * len(ids))})", ids
        )
        return {int(r[0]): str(r[1]) for r in rows}

    # -- results -----------------------------------------------------------------------------------------------
    def write_results(
        self,
        job_id: int,
        rows: Sequence[tuple[Any, ...]],
        errors: Sequence[tuple[int, int, int, str, str]] = (),
        *,
        run: int | None = None,
        owner: str | None = None,
    ) -> tuple[int, int]:
        """Store finished episodes (cell, episode, record, elapsed_s[, node]) and errors (cell, episode, seed, error,
        traceback) in one transaction; duplicates are ignored.  Returns (episodes inserted, errors inserted).

        Every record is validated first (RecordError naming the episode and the field; nothing of the batch is
        written), and only a duplicate key is ignored: any other constraint violation raises."""
        for cell, ep, rec, *_ in rows:
            try:
                validate_record(rec)
            except RecordError as exc:
                raise RecordError(f"job {job_id}, cell {cell}, episode {ep}: {exc}") from None
        now = time.time()
        names = ", ".join(RECORD_KEYS)
        marks = ", ".join("?" * (len(RECORD_KEYS) + 7))
        ep_params = [
            (job_id, cell, ep, *(_value(rec, k) for k in RECORD_KEYS), elapsed, run, (node or [None])[0], now)
            for cell, ep, rec, elapsed, *node in rows
        ]
        err_params = [(job_id, cell, ep, seed, msg, tb, run, now) for cell, ep, seed, msg, tb in errors]
        with self._write() as conn:
            before = conn.total_changes
            if ep_params:
                conn.executemany(
                    f"INSERT INTO episodes (job_id, cell, episode, {names}, elapsed_s, run, node, created_at) "
                    f"VALUES ({marks}) ON CONFLICT (job_id, cell, episode) DO NOTHING",
                    ep_params,
                )
            n_ep = conn.total_changes - before
            before = conn.total_changes
            if err_params:
                # An episode that was stored cannot also be an error.
                conn.executemany(
                    "INSERT INTO errors (job_id, cell, episode, seed, error, traceback, run, created_at) "
                    "SELECT ?, ?, ?, ?, ?, ?, ?, ? WHERE NOT EXISTS "
                    "(SELECT 1 FROM episodes WHERE job_id = ?1 AND cell = ?2 AND episode = ?3) "
                    "ON CONFLICT (job_id, cell, episode) DO NOTHING",
                    err_params,
                )
            n_err = conn.total_changes - before
            sql = (
                "UPDATE jobs SET episodes_done = episodes_done + ?, episodes_failed = episodes_failed + ?, "
                "updated_at = ?"
            )
            params: list[Any] = [n_ep, n_err, now]
            if owner is not None:
                sql += ", heartbeat = CASE WHEN owner = ? THEN ? ELSE heartbeat END"
                params += [owner, now]
            conn.execute(sql + " WHERE id = ?", [*params, job_id])
        return n_ep, n_err

    def finished_mask(self, job_id: int, n_cells: int, episodes: int) -> np.ndarray:
        """Boolean (n_cells, episodes): episodes already stored or recorded as errors."""
        mask = np.zeros((n_cells, episodes), dtype=bool)
        conn = self._conn()
        for table in ("episodes", "errors"):
            cur = conn.execute(f"SELECT cell, episode FROM {table} WHERE job_id = ?", (job_id,))
            while chunk := cur.fetchmany(10_000):
                idx = np.asarray(chunk, dtype=np.int64).reshape(-1, 2)
                ok = (idx[:, 0] < n_cells) & (idx[:, 1] < episodes)
                mask[idx[ok, 0], idx[ok, 1]] = True
        return mask

    def cells(self, job_id: int) -> list[dict[str, Any]]:
        """The grid of a job: cell index, planner, lam, rho_sim, rho_plan, expansion, terminate_unsafe."""
        rows = self._conn().execute(
            "SELECT cell, planner, lam, rho_sim, rho_plan, expansion, terminate_unsafe FROM cells WHERE job_id = ? "
            "ORDER BY cell",
            (job_id,),
        )
        out = []
        for r in rows:
            d = dict(r)
            d["terminate_unsafe"] = bool(d["terminate_unsafe"])
            out.append(d)
        return out

    def episodes(
        self,
        job_id: int,
        cell: int | None = None,
        *,
        where: dict[str, Any] | None = None,
        sort: str | None = None,
        descending: bool = False,
        offset: int = 0,
        limit: int | None = None,
    ) -> Iterator[dict[str, Any]]:
        """Stored episode records (SPEC §8 fields plus job_id, cell, episode, elapsed_s, run), in key order.

        `where` keeps rows whose record fields equal the given values (e.g. ``{"unsafe": True, "terminal": "lane"}``);
        `sort` orders by one record field (ties in key order); `offset` / `limit` page the result in SQL."""
        clause, params = self._episode_where(job_id, cell, where)
        order = "cell, episode"
        if sort is not None:
            if sort not in (*RECORD_KEYS, "cell", "episode", "elapsed_s"):
                raise ValueError(f"sort: unknown episode field {sort!r}")
            order = f"{sort} {'DESC' if descending else 'ASC'}, cell, episode"
        sql = f"SELECT job_id, cell, episode, {', '.join(RECORD_KEYS)}, elapsed_s, run FROM episodes WHERE {clause}"
        sql += f" ORDER BY {order} LIMIT ? OFFSET ?"
        cur = self._conn().execute(sql, [*params, -1 if limit is None else int(limit), int(offset)])
        while chunk := cur.fetchmany(1000):
            for r in chunk:
                d = dict(r)
                for k in _BOOL_KEYS:
                    d[k] = bool(d[k])
                yield d

    def count_episodes(self, job_id: int, cell: int | None = None, *, where: dict[str, Any] | None = None) -> int:
        """Number of stored episode rows of a job (of one cell, matching `where` as in :meth:`episodes`)."""
        clause, params = self._episode_where(job_id, cell, where)
        return int(self._conn().execute(f"SELECT COUNT(*) FROM episodes WHERE {clause}", params).fetchone()[0])

    @staticmethod
    def _episode_where(job_id: int, cell: int | None, where: dict[str, Any] | None) -> tuple[str, list[Any]]:
        """The WHERE clause and parameters of an episode query (field names checked against the record)."""
        parts, params = ["job_id = ?"], [job_id]
        if cell is not None:
            parts.append("cell = ?")
            params.append(cell)
        for key, value in (where or {}).items():
            if key not in (*RECORD_KEYS, "episode"):
                raise ValueError(f"{key}: unknown episode field")
            parts.append(f"{key} = ?")
            params.append(int(value) if key in _BOOL_KEYS else value)
        return " AND ".join(parts), params

    def episodes_per_node(self, job_id: int) -> dict[str, int]:
        """Stored episodes of a job by the node that ran them (Ray node id or host name; "" when not recorded)."""
        rows = self._conn().execute(
            "SELECT COALESCE(node, ''), COUNT(*) FROM episodes WHERE job_id = ? GROUP BY node", (job_id,)
        )
        return {str(node): int(n) for node, n in rows}

    def count_errors(self, job_id: int) -> int:
        """Number of stored error rows of a job."""
        return int(self._conn().execute("SELECT COUNT(*) FROM errors WHERE job_id = ?", (job_id,)).fetchone()[0])

    def errors(self, job_id: int, limit: int | None = None) -> list[dict[str, Any]]:
        """Episodes that raised: cell, episode, seed, error, traceback."""
        sql = "SELECT cell, episode, seed, error, traceback, run FROM errors WHERE job_id = ? ORDER BY cell, episode"
        params: list[Any] = [job_id]
        if limit is not None:
            sql += " LIMIT ?"
            params.append(limit)
        return [dict(r) for r in self._conn().execute(sql, params)]

    def cell_rates(self, job_id: int) -> dict[int, np.ndarray]:
        """Per cell of a job, its episodes' hard brakes per km, 1000 * hard_brakes / distance (0 for an episode with
        distance <= 0, as in cell_sums), in episode order: what the bootstrap and the histograms resample."""
        cur = self._conn().execute(
            "SELECT cell, CASE WHEN distance > 0 THEN 1000.0 * hard_brakes / distance ELSE 0 END FROM episodes "
            "WHERE job_id = ? ORDER BY cell, episode",
            (job_id,),
        )
        rows = np.asarray(cur.fetchall(), dtype=np.float64).reshape(-1, 2)
        if rows.size == 0:
            return {}
        cells, starts = np.unique(rows[:, 0].astype(np.int64), return_index=True)
        return {int(c): part for c, part in zip(cells, np.split(rows[:, 1], starts[1:]), strict=True)}

    def cell_sums(self, job_id: int) -> list[dict[str, Any]]:
        """Per-cell sums that the aggregates are computed from (one SQL pass; memory does not grow with rows).

        ``hbr`` / ``hbr2`` are the sums of the episodes' rates 1000 * hard_brakes / distance and of their squares
        (0 for an episode with distance <= 0): the paper's per-episode-mean hard brakes per km."""
        rows = self._conn().execute(
            """
            SELECT c.cell, c.planner, c.lam, c.rho_sim, c.rho_plan, c.expansion, c.terminate_unsafe,
                   COUNT(e.episode) AS n,
                   COALESCE(SUM(e.success), 0) AS success,
                   COALESCE(SUM(e.unsafe), 0) AS unsafe,
                   COALESCE(SUM(e.success * (1 - e.unsafe)), 0) AS safe_success,
                   COALESCE(SUM(e.hard_brakes), 0) AS hb,
                   COALESCE(SUM(e.hard_brakes * e.hard_brakes), 0) AS hb2,
                   COALESCE(SUM(e.distance / 1000.0), 0) AS km,
                   COALESCE(SUM((e.distance / 1000.0) * (e.distance / 1000.0)), 0) AS km2,
                   COALESCE(SUM(e.hard_brakes * e.distance / 1000.0), 0) AS hb_km,
                   COALESCE(SUM(CASE WHEN e.distance > 0 THEN 1000.0 * e.hard_brakes / e.distance ELSE 0 END), 0)
                       AS hbr,
                   COALESCE(SUM(CASE WHEN e.distance > 0
                                     THEN (1000.0 * e.hard_brakes / e.distance) * (1000.0 * e.hard_brakes / e.distance)
                                     ELSE 0 END), 0) AS hbr2,
                   COALESCE(SUM(e.steps), 0) AS steps,
                   COALESCE(SUM(e.mean_plan_ms * e.steps), 0) AS plan_ms_total,
                   MAX(e.max_plan_ms) AS max_plan_ms,
                   (SELECT COUNT(*) FROM errors x WHERE x.job_id = c.job_id AND x.cell = c.cell) AS errors
            FROM cells c LEFT JOIN episodes e ON e.job_id = c.job_id AND e.cell = c.cell
            WHERE c.job_id = ?
            GROUP BY c.cell ORDER BY c.cell
            """,
            (job_id,),
        )
        out = []
        for r in rows:
            d = dict(r)
            d["terminate_unsafe"] = bool(d["terminate_unsafe"])
            out.append(d)
        return out


def _value(rec: dict[str, Any], key: str) -> Any:
    v = rec[key]
    if key in _BOOL_KEYS:
        return int(bool(v))
    if isinstance(v, np.generic):
        return v.item()
    return v


class _Tx:
    """BEGIN IMMEDIATE ... COMMIT (ROLLBACK on error) on an autocommit connection; a write that fails for lack of
    room or access (BEGIN, a statement or the COMMIT) raises what `on_failure` makes of it, else the SQLite error."""

    def __init__(self, conn: sqlite3.Connection, on_failure: Callable[[sqlite3.Error], Exception | None]) -> None:
        self.conn = conn
        self.on_failure = on_failure

    def __enter__(self) -> sqlite3.Connection:
        try:
            self.conn.execute("BEGIN IMMEDIATE")
        except sqlite3.Error as exc:
            self._raise(exc)
        return self.conn

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            try:
                self.conn.execute("COMMIT")
                return
            except sqlite3.Error as commit_exc:
                self._rollback()
                self._raise(commit_exc)
        self._rollback()
        if isinstance(exc, sqlite3.Error):
            self._raise(exc)

    def _rollback(self) -> None:
        """ROLLBACK if a transaction is still open (SQLite rolls back by itself after some errors, e.g. a full disk);
        a failing ROLLBACK never hides the error that caused it."""
        if self.conn.in_transaction:
            try:
                self.conn.execute("ROLLBACK")
            except sqlite3.Error:
                pass

    def _raise(self, exc: sqlite3.Error) -> None:
        mapped = self.on_failure(exc)
        if mapped is None:
            raise exc
        raise mapped from exc
