"""The job store's job table: creating a job with its cells, its status and progress, cancelling and re-queueing,
the runner's claim, heartbeat and finish, labels.  A mixin of ``jobs.store.Store`` over its SQLite file
(jobs.sqlite_file); split from jobs.store (issue 30 item 7)."""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Sequence
from typing import Any

from lanechange.jobs.owners import live
from lanechange.jobs.provenance import Provenance, appended
from lanechange.jobs.provenance import current as current_code
from lanechange.jobs.schema import JOB_COLUMNS, STATUSES
from lanechange.jobs.spec import JobSpec
from lanechange.jobs.sqlite_file import SQLiteFile


def _job_row(row: sqlite3.Row) -> dict[str, Any]:
    job = dict(row)
    job["spec"] = json.loads(job["spec"])
    done = job["episodes_done"] + job["episodes_failed"]
    job["progress"] = done / job["total"] if job["total"] else 1.0
    return job


class JobTable(SQLiteFile):
    """The jobs, cells and job_labels tables (jobs.schema)."""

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
        row = self._conn().execute(f"SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?", (job_id,)).fetchone()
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
        sql = f"SELECT {JOB_COLUMNS} FROM jobs"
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
        sql = f"SELECT {JOB_COLUMNS} FROM jobs WHERE spec_hash = ? AND {status_clause} ORDER BY id DESC LIMIT 1"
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
            if row["status"] == "running" and live(row["owner"], row["heartbeat"]):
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

    def is_live(self, job: dict[str, Any]) -> bool:
        """Whether a job dict (from get_job) is running under a runner that is still alive."""
        return job["status"] == "running" and live(job["owner"], job["heartbeat"])

    def requeue_interrupted(self) -> list[int]:
        """Re-queue running jobs whose runner died (dead pid on this host, or a stale heartbeat)."""
        out = []
        for job in self.list_jobs(status="running"):
            if not live(job["owner"], job["heartbeat"]) and self.requeue(job["id"]):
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
                if row["owner"] != owner and live(row["owner"], row["heartbeat"]):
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
