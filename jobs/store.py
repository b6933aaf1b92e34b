"""Durable job store: one SQLite file (WAL), a small repository layer, schema versioned, created on first use.

``Store`` is the file's connection layer (jobs.sqlite_file: a connection per thread, short IMMEDIATE write
transactions, so several runner processes and readers can share one file; the write errors naming the free space)
with the job table (jobs.store_jobs) and the results (jobs.store_results) on top; the schema and its migrations are
jobs.schema, the record check jobs.records, the runners' owner tokens jobs.owners, the disk-space helpers
lanechange.disk (issue 30 item 7 split the one 900-line module by what it holds).  Every name callers took from here
is still importable from here.
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

from lanechange.disk import format_bytes, free_bytes
from lanechange.jobs.owners import STALE_HEARTBEAT_S, new_owner, owner_alive
from lanechange.jobs.records import EPISODE_FIELDS, RECORD_KEYS, RecordError, validate_record
from lanechange.jobs.schema import SCHEMA_VERSION, STATUSES, UNFINISHED, init_schema
from lanechange.jobs.sqlite_file import (
    PROBE_BYTES,
    SIDE_FILES,
    StoreError,
    StoreWriteError,
    quick_check,
)
from lanechange.jobs.store_jobs import JobTable
from lanechange.jobs.store_results import ResultTable

__all__ = [
    "EPISODE_FIELDS",
    "PROBE_BYTES",
    "RECORD_KEYS",
    "SCHEMA_VERSION",
    "SIDE_FILES",
    "STALE_HEARTBEAT_S",
    "STATUSES",
    "UNFINISHED",
    "RecordError",
    "Store",
    "StoreError",
    "StoreWriteError",
    "default_db_path",
    "format_bytes",
    "free_bytes",
    "new_owner",
    "owner_alive",
    "quick_check",
    "validate_record",
]


def default_db_path() -> Path:
    """LANECHANGE_DB, else data/jobs.sqlite under the working directory."""
    return Path(os.environ.get("LANECHANGE_DB", "data/jobs.sqlite"))


class Store(JobTable, ResultTable):
    """Repository over one SQLite file; safe to share between threads (one connection per thread)."""

    def __init__(self, path: str | os.PathLike[str] | None = None, *, timeout_s: float = 60.0) -> None:
        super().__init__(Path(path) if path is not None else default_db_path(), timeout_s=timeout_s)
        try:
            with self._write() as conn:
                init_schema(conn, self.path)
        except StoreWriteError:
            self.close()
            raise
        except sqlite3.DatabaseError as exc:  # e.g. "database is locked" for longer than timeout_s
            self.close()
            raise StoreError(f"{self.path}: cannot initialise the store: {exc}") from None
        self._identity = self._file_identity()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def schema_version(self) -> int:
        """The schema version recorded in the file."""
        return int(self._conn().execute("SELECT version FROM schema_version").fetchone()[0])
