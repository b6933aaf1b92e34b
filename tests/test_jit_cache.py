"""The numba cache folder follows core's sources and old folders are pruned."""

from __future__ import annotations

import os
import time
from pathlib import Path

from core import jit


def test_cache_dir_is_keyed_by_core_sources(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv("LANECHANGE_NUMBA_CACHE", str(tmp_path))
    d = jit.cache_dir()
    assert d.parent == tmp_path and len(d.name) == 16
    assert d.name == jit._source_hash()


def test_prune_stale_keeps_current_and_recent(tmp_path: Path) -> None:
    current, recent, old = (tmp_path / n for n in ("cur", "recent", "old"))
    for p in (current, recent, old):
        p.mkdir()
    past = time.time() - 3 * 86400
    os.utime(old, (past, past))
    os.utime(current, (past, past))
    jit.prune_stale(current)
    assert current.exists() and recent.exists() and not old.exists()


def test_cache_key_leaves_out_the_oracles(monkeypatch, tmp_path: Path) -> None:
    """Editing a test-only source (core/testing/) keeps the kernels' cache; editing a kernel source does not."""
    core = tmp_path / "core"
    (core / "testing").mkdir(parents=True)
    (core / "step.py").write_text("x = 1\n")
    (core / "testing" / "reference.py").write_text("y = 1\n")
    monkeypatch.setattr(jit, "_CORE", core)
    before = jit._source_hash()
    (core / "testing" / "reference.py").write_text("y = 2\n")
    assert jit._source_hash() == before
    (core / "step.py").write_text("x = 2\n")
    assert jit._source_hash() != before
