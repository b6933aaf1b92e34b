"""The one compilation setting of every simulation kernel: cached, GIL released (the service plans in worker threads
while the event loop keeps answering), numpy error model, strict IEEE arithmetic (no fast math: see FASTMATH).

Numba's on-disk cache only notices edits to a kernel's own file, not to the kernels it inlines from other files, so
the cache lives in a folder keyed by a hash of core/'s sources: any edit starts a fresh cache.  core/testing/ (the
oracles and the toy problems, which no production kernel depends on) is left out of the key, and so a kernel compiled
for a type defined there (a toy problem's model, core.testing.toy) is never written to the cache either: it would go
stale unnoticed when core/testing/ changes, and a production process loading the kernel's cache index would import
core/testing/ to unpickle its signature (issue 12 item 5).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path

import numba
from numba import njit
from numba.core.caching import FunctionCache
from numba.core.dispatcher import Dispatcher

_CORE = Path(__file__).resolve().parent


_NOT_KEYED = ("testing",)
"""Sub-packages of core/ whose sources no production kernel depends on."""
_NOT_CACHED_MODULES = tuple(f"{__package__}.{p}" for p in _NOT_KEYED)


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

KERNEL_OPTIONS = dict(nogil=True, error_model="numpy", fastmath=FASTMATH)
"""numba options of every kernel, and of the model overloads compiled into them (lanechange.core.planners.models)."""


def is_test_only(sig: tuple) -> bool:
    """Whether a signature has an argument type defined in core/testing/ (a toy problem's model NamedTuple)."""
    for t in sig:
        cls = getattr(t, "instance_class", None)
        if cls is not None and cls.__module__.startswith(_NOT_CACHED_MODULES):
            return True
    return False


class _ProductionCache(FunctionCache):
    """numba's on-disk cache of one kernel, for the production signatures only (is_test_only: compiled in the
    process, never stored or loaded)."""

    def load_overload(self, sig: tuple, target_context: object) -> object | None:
        return None if is_test_only(sig) else super().load_overload(sig, target_context)

    def save_overload(self, sig: tuple, data: object) -> None:
        if not is_test_only(sig):
            super().save_overload(sig, data)


def _cached(disp: Dispatcher) -> Dispatcher:
    disp._cache = _ProductionCache(disp.py_func)  # the attribute Dispatcher.enable_caching sets
    return disp


def kernel(fn: Callable) -> Dispatcher:
    """Compile fn with KERNEL_OPTIONS, cached on disk (what njit(cache=True) does, with _ProductionCache)."""
    return _cached(njit(**KERNEL_OPTIONS)(fn))


def parallel_kernel(fn: Callable) -> Dispatcher:
    """kernel with numba's parallel=True: fn's prange loops run on numba's threads.  Each has a serial twin compiled
    with `kernel` over the same range body, so a result never depends on the thread count."""
    return _cached(njit(parallel=True, **KERNEL_OPTIONS)(fn))
