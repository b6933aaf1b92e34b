"""The one compilation setting of every simulation kernel: cached, GIL released (the service plans in worker threads
while the event loop keeps answering), numpy error model, strict IEEE arithmetic (no fast math: see FASTMATH).

Numba's on-disk cache only notices edits to a kernel's own file, not to the kernels it inlines from other files, so
the cache lives in a folder keyed by a hash of core/'s sources: any edit starts a fresh cache.  core/testing/ (the
pure-Python oracles, no kernels) is left out of the key.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba
from numba import njit

_CORE = Path(__file__).resolve().parent


_NOT_KEYED = ("testing",)
"""Sub-packages of core/ whose sources no kernel depends on."""


def _source_hash() -> str:
    """Hash of every Python source under core/ except the oracles of core/testing/."""
    h = hashlib.sha256()
    for p in sorted(_CORE.rglob("*.py")):
        if p.relative_to(_CORE).parts[0] in _NOT_KEYED:
            continue
        h.update(p.relative_to(_CORE).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Numba cache folder for the current sources (LANECHANGE_NUMBA_CACHE overrides the root)."""
    root = os.environ.get("LANECHANGE_NUMBA_CACHE")
    base = Path(root) if root else _CORE.parent / ".numba-cache"
    return base / _source_hash()


def prune_stale(current: Path, keep_s: float = 86400.0) -> None:
    """Delete sibling caches of older sources untouched for keep_s seconds (each is ~10 MB)."""
    import shutil
    import time

    try:
        siblings = [p for p in current.parent.iterdir() if p.is_dir() and p != current]
    except OSError:
        return
    for p in siblings:
        try:
            if time.time() - p.stat().st_mtime > keep_s:
                shutil.rmtree(p, ignore_errors=True)
        except OSError:
            continue


_DIR = cache_dir()
prune_stale(_DIR)
numba.config.CACHE_DIR = str(_DIR)

# No fast math at all: with 'reassoc'/'contract'/'afn' a kernel loaded from numba's on-disk cache computed other bits
# than the same kernel compiled in the running process (measured: the same QMDP episode, seed 40002, took 34 steps
# compiled and 24 loaded), so an episode's outcome depended on which worker compiled first. An episode must be a
# function of its seed alone (SPEC §8, common random numbers).
FASTMATH = False

kernel = njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
