"""The job store's SQLite schema: its tables, the version it writes, and the migration of older files.

Tables: ``jobs`` (spec JSON and hash, status, progress counters, timestamps, error, owner and heartbeat, and the
code that ran it: jobs.provenance; added to older files as NULL columns, read as "unknown"), ``cells`` (the grid of
each job), ``episodes`` (one row per finished episode with every SPEC §8 field, primary key (job, cell, episode) so
nothing is stored twice), ``job_labels``, ``errors`` (episodes that raised, with the traceback) and
``schema_version``.  Split from jobs.store (issue 30 item 7).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from lanechange.jobs.records import EPISODE_FIELDS
from lanechange.jobs.sqlite_file import StoreError

SCHEMA_VERSION = 2
STATUSES = ("queued", "running", "done", "failed", "cancelled")
UNFINISHED = ("queued", "running", "failed", "cancelled")

SCHEMA = f"""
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

JOB_COLUMNS = (
    "id, study, spec, spec_hash, status, total, episodes_done, episodes_failed, runs, created_at, started_at, "
    "finished_at, updated_at, error, owner, heartbeat, backend, code_version, kernel_hash"
)


def init_schema(conn: sqlite3.Connection, path: Path) -> None:
    """Create the tables (inside the caller's write transaction), record the version of a new file, and migrate an
    older one; StoreError when the file's schema is newer than this code's."""
    # executescript() would commit on its own; run the statements one by one inside the transaction.
    for stmt in SCHEMA.split(";"):
        if stmt.strip():
            conn.execute(stmt)
    row = conn.execute("SELECT version FROM schema_version").fetchone()
    if row is None:
        conn.execute("INSERT INTO schema_version (version) VALUES (?)", (SCHEMA_VERSION,))
    elif row[0] > SCHEMA_VERSION:
        raise StoreError(f"{path}: schema version {row[0]} is newer than this code's ({SCHEMA_VERSION})")
    elif row[0] == 1:  # version 2 records the search depth; version 1 rows take their job's
        conn.execute("ALTER TABLE episodes ADD COLUMN depth INTEGER NOT NULL DEFAULT 0")
        conn.execute("UPDATE episodes SET depth = (SELECT json_extract(spec, '$.depth') FROM jobs WHERE id = job_id)")
        conn.execute("UPDATE schema_version SET version = ?", (SCHEMA_VERSION,))
    columns = {r[1] for r in conn.execute("PRAGMA table_info(episodes)")}
    if "node" not in columns:  # where an episode ran (additive, nullable: older rows have none)
        conn.execute("ALTER TABLE episodes ADD COLUMN node TEXT")
    job_columns = {r[1] for r in conn.execute("PRAGMA table_info(jobs)")}
    for name in ("code_version", "kernel_hash"):  # provenance (jobs.provenance; NULL reads as "unknown")
        if name not in job_columns:
            conn.execute(f"ALTER TABLE jobs ADD COLUMN {name} TEXT")
