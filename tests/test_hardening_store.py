"""Issue 10 defect 7: a corrupt store file or an unwritable location is refused at start, in one line naming the
file, with exit code 2, and a corrupt file is never modified."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import pytest
from server_helpers import REPO

from lanechange.jobs.spec import parse_spec
from lanechange.jobs.store import Store, StoreError, quick_check


def digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def damaged(tmp_path):
    """A real store with 200 jobs whose pages 3 and 4 were overwritten."""
    path = tmp_path / "jobs.sqlite"
    with Store(path) as store:
        for seed in range(200):
            store.create_job(parse_spec({"planners": ["heuristic"], "seed": seed}))
    with open(path, "r+b") as fh:
        fh.seek(4096 * 3)
        fh.write(b"\xff" * 4096 * 2)
    return path


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", "import sys; from cli.main import main; sys.exit(main())", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_corrupt_store_refused_untouched(damaged, tmp_path):
    before = digest(damaged)
    assert quick_check(damaged) is not None
    with pytest.raises(StoreError, match="corrupt"):
        Store(damaged)
    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(b"not a database at all" * 500)
    for path in (damaged, garbage):
        for argv in (("serve", "--port", "1", "--db", str(path)), ("jobs", "list", "--db", str(path))):
            proc = cli(*argv)
            err = proc.stderr.strip()
            assert proc.returncode == 2 and len(err.splitlines()) == 1, err
            assert str(path) in err and "corrupt" in err and "Traceback" not in err, err
    assert digest(damaged) == before
    assert digest(garbage) == hashlib.sha256(b"not a database at all" * 500).hexdigest()
    wal = tmp_path / "jobs.sqlite-wal"  # a read-only connection may create SQLite's side files, never content
    assert not wal.exists() or wal.stat().st_size == 0


def test_unwritable_location_named(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    path = blocker / "jobs.sqlite"  # its directory is a regular file: nothing can be created there
    proc = cli("sweep", "--planners", "heuristic", "--episodes", "1", "--db", str(path))
    err = proc.stderr.strip()
    assert proc.returncode == 2 and len(err.splitlines()) == 1 and str(path) in err, err


def test_sound_store_after_a_crash_opens(tmp_path):
    path = tmp_path / "jobs.sqlite"
    code = (
        "import os; from jobs.store import Store; from jobs.spec import parse_spec; "
        f"Store({str(path)!r}).create_job(parse_spec({{'planners': ['heuristic']}})); os._exit(0)"
    )
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True, timeout=60)
    assert quick_check(path) is None
    with Store(path) as store:
        assert len(store.list_jobs()) == 1
