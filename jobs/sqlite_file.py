"""One SQLite file as the job store uses it: a connection per thread (WAL, IMMEDIATE write transactions, so several
runner processes and readers share one file), the checks made before anything is written (a writable location, a
sound file), and the errors of a write that failed for lack of room or access, naming the free space (issue 19).
Split from jobs.store (issue 30 item 7): ``jobs.store.Store`` is this layer with the job and result tables on top.
"""

from __future__ import annotations

import os
import sqlite3
import threading
from collections.abc import Callable
from pathlib import Path

from lanechange.disk import format_bytes, free_bytes

PROBE_BYTES = 256 * 1024
"""What SQLiteFile.probe_write writes: about one large batch of results, so a probe that passes means a batch fits."""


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


class SQLiteFile:
    """Connections to one SQLite file, safe to share between threads (one connection per thread)."""

    def __init__(self, path: Path, *, timeout_s: float) -> None:
        self.path = path
        self.timeout_s = timeout_s
        self._local = threading.local()
        self._conns: list[sqlite3.Connection] = []
        self._lock = threading.Lock()
        self._identity: tuple[int, int] | None = None
        if str(self.path) != ":memory:":
            self._preflight()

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
        """This thread's connection, opened on first use."""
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

    def _write(self) -> Tx:
        """A write transaction on this thread's connection (Tx)."""
        self.check_file()
        return Tx(self._conn(), self._write_failed)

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


class Tx:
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
