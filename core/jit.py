"""The one compilation setting of every simulation kernel: cached, GIL released (the service plans in worker threads
while the event loop keeps answering), numpy error model, strict IEEE arithmetic (no fast math: see FASTMATH).

Numba's on-disk cache only notices edits to a kernel's own file, not to the kernels it inlines from other files, so
the cache lives in a folder keyed by a hash of core/'s sources: any edit starts a fresh cache.  core/testing/ (the
oracles and the toy problems, which no production kernel depends on) is left out of the key, and so a kernel compiled
for a type defined there (a toy problem's model, core.testing.toy) is never written to the cache either: it would go
stale unnoticed when core/testing/ changes, and a production process loading the kernel's cache index would import
core/testing/ to unpickle its signature (issue 12 item 5).

The folder is chosen in our kernels' own cache (_ProjectLocator), never through numba's process-wide settings: a
user's NUMBA_CACHE_DIR and their own ``@njit(cache=True)`` kernels are left alone (issue 18 item 4).  Its root is
LANECHANGE_NUMBA_CACHE, else ``.numba-cache`` beside the package's folders; when that cannot be written (e.g. a
read-only site-packages), the user's cache folder (platformdirs), said in one log line.  Inside the root the layout
is ``<source hash>/<folder under core>/``, independent of where the package is installed, so a checkout, a wheel
installed elsewhere and a Docker layer with the same core/ sources share one cache.
"""

from __future__ import annotations

import errno
import functools
import hashlib
import logging
import os
from collections.abc import Callable
from pathlib import Path

from llvmlite import binding as llvm
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.core.caching import (
    CompileResultCacheImpl,
    FunctionCache,
    _CacheLocator,
    _SourceFileBackedLocatorMixin,
)
from numba.core.ccallback import CFunc
from numba.core.dispatcher import Dispatcher
from numba.core.errors import TypingError
from numba.extending import intrinsic
from platformdirs import user_cache_dir

log = logging.getLogger(__name__)

_CORE = Path(__file__).resolve().parent
CACHE_ENV = "LANECHANGE_NUMBA_CACHE"
"""Environment variable: the root folder of the project's numba cache (README "Numba cache")."""
CACHE_FOLDER = ".numba-cache"
"""The cache root's name beside the package's folders (a checkout's root, or site-packages/lanechange/)."""
APP_NAME = "lanechange"
"""platformdirs' application name of the user-cache fallback."""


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


def _writable(folder: Path) -> bool:
    """Whether folder exists or can be made, and a file can be written in it (what numba's locators check)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError:
        return False
    return True


def choose_root(preferred: Path, fallback: Path) -> Path:
    """preferred when writable, else fallback, with one log line saying where the cache went and why."""
    if _writable(preferred):
        return preferred
    log.warning("numba cache: %s is not writable; caching the kernels in %s instead", preferred, fallback)
    return fallback


def cache_dir() -> Path:
    """Numba cache folder for the current sources: ``<root>/<source hash>`` (root: see the module docstring)."""
    return _cache_dir(os.environ.get(CACHE_ENV) or None)


@functools.cache
def _cache_dir(env_root: str | None) -> Path:
    """cache_dir for one LANECHANGE_NUMBA_CACHE value, chosen (logged, stale siblings pruned) once per process.

    A root that cannot be written but already holds this source hash's folder (a deployer warmed it, then mounted
    it read-only) is used as it is: its kernels load, nothing is written or pruned there, no warning (issue 30 item
    5); a kernel it lacks compiles in the process (_ProductionCache.save_overload)."""
    preferred = Path(env_root) if env_root is not None else _CORE.parent / CACHE_FOLDER
    warm = preferred / _source_hash()
    if warm.is_dir() and not _writable(preferred):
        log.debug("numba cache: %s is read-only; loading its kernels as they are", warm)
        return warm
    root = choose_root(preferred, Path(user_cache_dir(APP_NAME)) / "numba")
    current = root / _source_hash()
    prune_stale(current)
    return current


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


# No fast math at all: with 'reassoc'/'contract'/'afn' a kernel loaded from numba's on-disk cache computed other bits
# than the same kernel compiled in the running process (measured: the same QMDP episode, seed 40002, took 34 steps
# compiled and 24 loaded), so an episode's outcome depended on which worker compiled first. An episode must be a
# function of its seed alone (SPEC §8, common random numbers).
FASTMATH = False

KERNEL_OPTIONS = dict(nogil=True, error_model="numpy", fastmath=FASTMATH, no_cfunc_wrapper=True)
"""numba options of every kernel, and of the model overloads compiled into them (lanechange.core.planners.models).
No C-callable wrapper: it serves only first-class function arguments, which no kernel takes, and it was a tenth of
the code every cold start optimised (issue 20 item 1)."""


def is_test_only(sig: tuple) -> bool:
    """Whether a signature has an argument type defined in core/testing/ (a toy problem's model NamedTuple)."""
    for t in sig:
        cls = getattr(t, "instance_class", None)
        if cls is not None and cls.__module__.startswith(_NOT_CACHED_MODULES):
            return True
    return False


class _ProjectLocator(_SourceFileBackedLocatorMixin, _CacheLocator):
    """Where one kernel's cache files go: cache_dir() / the kernel's folder under core/ (numba checks each index
    against a hash of the kernel's own source file, the mixin's source stamp)."""

    def __init__(self, py_func: Callable, py_file: str) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        folder = Path(py_file).resolve().parent
        sub = folder.relative_to(_CORE) if folder.is_relative_to(_CORE) else Path(folder.name)
        self._cache_path = str(cache_dir() / sub)

    def get_cache_path(self) -> str:
        return self._cache_path

    def ensure_cache_path(self) -> None:
        """numba's check (the folder made, a file writable in it), which a read-only warm cache (chosen as it is by
        _cache_dir) fails: there the kernels load without it, and a save is skipped (_save_unless_read_only)."""
        try:
            super().ensure_cache_path()
        except OSError as exc:
            if exc.errno not in _READ_ONLY_ERRNOS or not cache_dir().is_dir():
                raise


class _ProjectCacheImpl(CompileResultCacheImpl):
    """numba's serialisation of a compiled kernel, located by _ProjectLocator only."""

    _locator_classes = [_ProjectLocator]

    def rebuild(self, target_context: object, payload: tuple) -> object:
        """The cached kernel, after registering each separate kernel its machine code calls by symbol."""
        code = b"".join(_bytes_in(payload[0]))  # the library's object code
        for sep in SEPARATE:
            if sep.symbol.encode() in code:
                sep.register()
        return super().rebuild(target_context, payload)


def _bytes_in(data: object) -> list[bytes]:
    """Every bytes object in a nested tuple / list (numba's serialised library)."""
    if isinstance(data, bytes):
        return [data]
    if isinstance(data, (tuple, list)):
        return [b for item in data for b in _bytes_in(item)]
    return []


class _ProductionCache(FunctionCache):
    """numba's on-disk cache of one kernel in the project's folder, for the production signatures only
    (is_test_only: compiled in the process, never stored or loaded)."""

    _impl_class = _ProjectCacheImpl

    def load_overload(self, sig: tuple, target_context: object) -> object | None:
        return None if is_test_only(sig) else super().load_overload(sig, target_context)

    def save_overload(self, sig: tuple, data: object) -> None:
        if not is_test_only(sig):
            _save_unless_read_only(super().save_overload, sig, data)


KERNELS: list[Dispatcher] = []
"""Every kernel made by `kernel` / `parallel_kernel`, in definition order (the warm-up's coverage test reads their
numba cache statistics)."""


def _unliteral_call_template(disp: Dispatcher) -> Callable:
    """disp.get_call_template with literal argument types widened (``Literal[int](0)`` -> ``int64``).

    A kernel called from another kernel is compiled for its arguments' numba types, and a constant argument is typed
    as a literal: ``step_core(..., 0, True, ...)`` in the warm-up and ``step_core(..., lat, False, ...)`` in the
    rollouts were two whole compilations of the world step, and ``theta_component(z, pv, S0)`` one per constant k.
    Widening first gives one specialisation per kernel and argument layout (issue 20 item 2); the arithmetic is the
    same (strict IEEE, FASTMATH), so every result stays bit-identical (tests/test_golden_episodes.py).
    """
    template = disp.get_call_template

    def get_call_template(args: tuple, kws: dict) -> tuple:
        return template(tuple(types.unliteral(a) for a in args), {k: types.unliteral(v) for k, v in kws.items()})

    return get_call_template


def _cached(disp: Dispatcher) -> Dispatcher:
    disp._cache = _ProductionCache(disp.py_func)  # the attribute Dispatcher.enable_caching sets
    disp.get_call_template = _unliteral_call_template(disp)  # an instance attribute: types.Dispatcher calls it
    KERNELS.append(disp)
    return disp


def kernel(fn: Callable) -> Dispatcher:
    """Compile fn with KERNEL_OPTIONS, cached on disk (what njit(cache=True) does, with _ProductionCache)."""
    return _cached(njit(**KERNEL_OPTIONS)(fn))


def internal_kernel(fn: Callable) -> Dispatcher:
    """kernel for a function that only other kernels call: no CPython wrapper is compiled for it (numba's
    no_cpython_wrapper), which was a quarter of the code a cold start optimised (issue 20 item 1).  Called from
    Python it raises numba's TypeError."""
    return _cached(njit(no_cpython_wrapper=True, **KERNEL_OPTIONS)(fn))


def inline_kernel(fn: Callable) -> Dispatcher:
    """fn compiled into each kernel that calls it (numba's inline="always", at numba's IR level), never on its own:
    for small helpers of the rollouts' innermost step, where a call passes every array as a numba structure (with
    its reference counts) and LLVM would not inline the callee (issue 20 item 2).  Not cached on its own and not
    callable from Python."""
    return njit(inline="always", **KERNEL_OPTIONS)(fn)


def parallel_kernel(fn: Callable) -> Dispatcher:
    """kernel with numba's parallel=True: fn's prange loops run on numba's threads.  Each has a serial twin compiled
    with `kernel` over the same range body, so a result never depends on the thread count."""
    return _cached(njit(parallel=True, **KERNEL_OPTIONS)(fn))


class _SeparateCache(FunctionCache):
    """numba's on-disk cache of a separate kernel's C function, in the project's folder."""

    _impl_class = _ProjectCacheImpl

    def save_overload(self, sig: tuple, data: object) -> None:
        _save_unless_read_only(super().save_overload, sig, data)


_READ_ONLY_ERRNOS = (errno.EROFS, errno.EACCES, errno.EPERM)


def _save_unless_read_only(save: Callable[[tuple, object], None], sig: tuple, data: object) -> None:
    """numba's save, skipped when the cache folder is read-only (a warm cache used as it is: the kernel it lacked
    stays compiled in this process only)."""
    try:
        save(sig, data)
    except OSError as exc:
        if exc.errno not in _READ_ONLY_ERRNOS:
            raise
        log.debug("numba cache: read-only, %s not saved (%s)", sig, exc)


C_OPTIONS = dict(nopython=True, error_model=KERNEL_OPTIONS["error_model"], fastmath=FASTMATH)
"""numba options of a separate kernel's C function: those of every kernel (a C function holds no GIL anyway)."""
C_STATUS = types.int64
"""The return type of a separate kernel's C function that returns nothing (it returns 0: the kernels raise
nothing)."""


def c_parameters(arg_types: tuple) -> list[types.Type]:
    """The C parameters that stand for kernel arguments of these numba types: an array is its data pointer and
    then its dimensions, an integer or a boolean an int64, a float a float64."""
    out: list[types.Type] = []
    for t in arg_types:
        if isinstance(t, types.Array):
            out.append(types.CPointer(t.dtype))
            out.extend([types.intp] * t.ndim)
        elif isinstance(t, types.Float):
            out.append(types.float64)
        else:
            out.append(types.int64)
    return out


_UNREGISTERED, _REGISTERING, _REGISTERED = range(3)
SEPARATE: list[SeparateKernel] = []
"""Every separate kernel, in definition order."""


class SeparateKernel:
    """A kernel compiled once, alone, as the C function `symbol`; other kernels call it by that name (`call`)
    instead of linking a copy of its code into theirs (issue 20 item 1).

    numba links every callee's code into each caller and optimises and generates machine code for the whole again,
    so a kernel called from a dozen others (the world step) was compiled a dozen times over.  A call by symbol costs
    an ordinary function call.  `c_body` takes `c_parameters(arg_types)` (core.step's wrappers rebuild the arrays
    with numba.carray) and returns a `restype` (an int64 or a float64), or 0 for types.none.  The C function is
    compiled on first use (typing a caller, or loading a cached one), never at import, and registered with LLVM's
    symbol table, where the callers' cached machine code finds it.
    """

    def __init__(self, symbol: str, arg_types: tuple, c_body: Callable, restype: types.Type = types.none) -> None:
        self.symbol = symbol
        self.arg_types = tuple(arg_types)
        self.restype = restype
        self._c_args = c_parameters(self.arg_types)
        self._c_ret = C_STATUS if restype == types.none else restype
        self._cfunc = CFunc(c_body, (self._c_args, self._c_ret), {}, C_OPTIONS)
        self._cfunc._cache = _SeparateCache(c_body)  # the attribute CFunc.enable_caching sets
        self._state = _UNREGISTERED
        self.call = self._intrinsic()
        SEPARATE.append(self)

    def register(self) -> None:
        """Compile (or load) the C function and put its address under `symbol` in LLVM's symbol table."""
        if self._state != _UNREGISTERED:
            return  # done, or under way: compiling the C function loads the kernels it calls, which asks again
        self._state = _REGISTERING
        try:
            self._cfunc.compile()
        except BaseException:
            self._state = _UNREGISTERED
            raise
        llvm.add_symbol(self.symbol, self._cfunc.address)
        self._state = _REGISTERED

    @property
    def origin(self) -> str:
        """ "unused" (not registered in this process), "loaded" (from the on-disk cache) or "compiled"."""
        if self._state != _REGISTERED:
            return "unused"
        return "loaded" if self._cfunc.cache_hits else "compiled"

    def _intrinsic(self) -> Callable:
        sep = self

        @intrinsic
        def call(typingctx: object, *args: types.Type) -> tuple:
            args = tuple(types.unliteral(a) for a in args)
            if args != sep.arg_types:
                raise TypingError(f"{sep.symbol}: arguments {args} are not {sep.arg_types} (C-contiguous arrays)")

            def codegen(context: object, builder: ir.IRBuilder, signature: object, values: tuple) -> object:
                sep.register()
                flat = []
                (star,) = signature.args  # numba passes *args as one tuple
                for t, v in zip(star.types, cgutils.unpack_tuple(builder, values[0], len(star.types)), strict=True):
                    if isinstance(t, types.Array):
                        ary = context.make_array(t)(context, builder, v)
                        flat.append(ary.data)
                        flat.extend(cgutils.unpack_tuple(builder, ary.shape, t.ndim))
                    elif isinstance(t, types.Float):
                        flat.append(context.cast(builder, v, t, types.float64))
                    else:
                        flat.append(context.cast(builder, v, t, types.int64))
                fnty = ir.FunctionType(
                    context.get_value_type(sep._c_ret), [context.get_value_type(t) for t in sep._c_args]
                )
                result = builder.call(cgutils.get_or_insert_function(builder.module, fnty, sep.symbol), flat)
                return context.get_dummy_value() if sep.restype == types.none else result

            return sep.restype(types.StarArgTuple.from_types(args)), codegen

        return call
