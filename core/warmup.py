"""The warm-up groups of the numba kernels, and the first-use notice of library use (issue 30 item 5).

A group compiles (or loads from numba's on-disk cache, core.jit) every kernel one part of the project uses:
``simulator`` (the world, the heuristic's ``actions.heuristic_action``, the observation, the Gymnasium env's reset,
step and render: core.gym_env.warm_env), then one per planner: a tiny episode at ρ = 0 and ρ = 1 (the joint and the
aggressiveness filter, SPEC §6), keeping its tree and rollouts as the service does (core.episode.warm_planner;
core.episode.groups lists them all with their work).  tests/test_jit_cache.py checks that a fresh process
running every planner, filter and the env after a warm-up compiles nothing.

A group that has run to its end leaves a stamp in the cache folder (``<cache>/warm/<group>``, holding the numba
version), so any later process knows without compiling that the cache holds it.  Library use (the env's first
``reset()``, ``Episode``, the CLI) calls :func:`ensure` first: when a group it needs has no stamp, it says so in one
line on stderr and shows a progress bar with an ETA (tqdm) while the group compiles, as the service's warm-up banner
does (server.warmup runs the same groups in a background thread).  ``lanechange warmup`` builds every group ahead.
Job workers and the service stay silent (``NOTICE_ENV=0``, set for the workers by jobs.executors, and
:func:`set_notices` by the service): the process that started them says it once.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

WARM_ITERATIONS = 4  # a search this small still reaches every kernel
WARM_DEPTH = 3
WARM_STEPS = 2  # episode steps per warm-up episode: the second plans on a belief already updated once
WARM_RHOS = (0.0, 1.0)  # the joint filter (ρ < 1) and the aggressiveness filter (ρ = 1) of SPEC §6
SIMULATOR = "simulator"
"""The group every planner needs first: the world, the heuristic, the observation and the Gymnasium env."""
NOMINAL_S = {SIMULATOR: 60.0, "omniscient": 64.0, "mean-state-mdp": 19.0, "pomcpow": 20.0}
"""Cold-compile seconds of the groups on this project's busy 2-core machine: the simulator's as measured there, the
others in the proportions `bench compile` measured on 2026-12-20 (the first DPW planner, omniscient, compiles the
search the other DPW planners reuse, and mean-state-mdp the filters); a group not named here: DEFAULT_NOMINAL_S.
The ETAs (the service's and the progress bar's) are these seconds less the time spent."""
DEFAULT_NOMINAL_S = 2.0
NO_GROUP = ("heuristic",)
"""Planners with no group of their own (the simulator's covers the heuristic)."""
STAMP_FOLDER = "warm"
NOTICE_ENV = "LANECHANGE_COMPILE_NOTICE"
"""Environment variable: "0" keeps library use silent while kernels compile (job workers, the service)."""
TICK_S = 0.5
"""How often the progress bar moves."""
LOG_INTERVAL_S = 15.0
"""How often the bar is redrawn when stderr is no terminal (a log file gets a line every this many seconds)."""
BAR_HOLD = 0.95
"""The bar waits at this fraction of a group's nominal seconds until the group is done (a slower machine)."""

_notices = True
_done: set[str] = set()  # groups this process has warmed or found stamped
_lock = threading.RLock()
_running = threading.local()  # set while this thread runs a group (its own Episodes must not ask again)


def group_names() -> list[str]:
    """Every group, simulator first, then the planners in the planner table's order."""
    from lanechange.core.planner_names import PLANNER_NAMES

    return [SIMULATOR, *(name for name in PLANNER_NAMES if name not in NO_GROUP)]


Work = Callable[[str], None]
"""What warms a group, given its name (core.episode.warm_group; core.gym_env's for the simulator alone).  The
caller passes it, so this module imports neither the episode nor the env (no import circle)."""


def groups_for(planner: str | None) -> list[str]:
    """The groups an episode of `planner` needs (None, or a name that is no planner's: the simulator alone)."""
    from lanechange.core.planner_names import PLANNER_NAMES

    return [SIMULATOR] + ([planner] if planner in PLANNER_NAMES and planner not in NO_GROUP else [])


def _stamp(name: str) -> Path:
    from lanechange.core.jit import cache_dir

    return cache_dir() / STAMP_FOLDER / name


def _version() -> str:
    import numba

    return f"numba {numba.__version__}"


def is_warm(name: str) -> bool:
    """Whether the on-disk cache holds group `name` (its stamp, written by this numba version)."""
    try:
        return _stamp(name).read_text() == _version()
    except OSError:
        return False


def mark_warm(name: str) -> None:
    """Stamp group `name` as cached (nothing when the cache folder is read-only: it is used as it is)."""
    path = _stamp(name)
    with contextlib.suppress(OSError):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(_version())
    _done.add(name)


def run_group(name: str, work: Work) -> float:
    """Warm group `name` with `work` in this thread and stamp it; returns the seconds it took."""
    t0 = time.perf_counter()
    with _warming():
        work(name)
    mark_warm(name)
    return time.perf_counter() - t0


@contextlib.contextmanager
def _warming() -> Iterator[None]:
    outer = getattr(_running, "on", False)
    _running.on = True
    try:
        yield
    finally:
        _running.on = outer


def set_notices(on: bool) -> None:
    """Turn the first-use notice and progress bar of library use on or off for this process (the service: off)."""
    global _notices
    _notices = on


def _announce() -> bool:
    if not _notices or os.environ.get(NOTICE_ENV, "1") == "0":
        return False
    return multiprocessing.parent_process() is None  # a pool's worker: its parent has said it


def ensure(names: Iterable[str], what: str, work: Work, *, quiet: bool = False) -> None:
    """Make sure the kernels of groups `names` are compiled before `what` uses them: a group neither warmed in this
    process nor stamped in the cache is warmed now, after one line on stderr and under a progress bar with an ETA
    (module docstring); `quiet`: warmed without a word.  Where notices are off nothing is done here: the kernels then
    compile on first use, as numba does."""
    if getattr(_running, "on", False):
        return
    todo = [n for n in names if n not in _done]
    if not todo:
        return
    with _lock:
        todo = [n for n in todo if n not in _done and not is_warm(n)]
        _done.update(n for n in names if n not in todo)
        if not todo:
            return
        if not _announce():
            return
        if quiet:  # warmed all the same (a run's workers then load the kernels instead of each compiling them)
            for name in todo:
                run_group(name, work)
            return
        warm_groups(todo, work, what=what)


def warm_groups(names: list[str], work: Work, what: str | None = None, out: object = None) -> float:
    """Warm `names` with `work` in this thread under a tqdm bar on stderr (seconds, to the nominal total, with the
    ETA), after one line saying what compiles, why and where it is cached; returns the seconds it took."""
    from tqdm import tqdm

    from lanechange.core.jit import cache_dir

    stream = out if out is not None else sys.stderr
    nominal = [NOMINAL_S.get(n, DEFAULT_NOMINAL_S) for n in names]
    why = f" before {what}" if what else ""
    print(
        f"lanechange: compiling the numba kernels{why} once (about {sum(nominal):.0f} s here; cached in "
        f"{cache_dir()}, so later processes load them; `lanechange warmup` does this ahead)",
        file=stream,
        flush=True,
    )
    t0 = time.perf_counter()
    tty = bool(getattr(stream, "isatty", lambda: False)())
    bar = tqdm(
        total=round(sum(nominal)),
        unit="s",
        file=stream,
        desc="compiling",
        mininterval=TICK_S if tty else LOG_INTERVAL_S,
        dynamic_ncols=True,
    )
    stop = threading.Event()
    span = {"done": 0.0, "current": 0.0}  # nominal seconds of the groups done, and of the one compiling

    def tick() -> None:
        """Move the bar with the clock, never past the running group's nominal end (BAR_HOLD of it)."""
        while not stop.wait(TICK_S):
            now = round(min(time.perf_counter() - t0, span["done"] + BAR_HOLD * span["current"]))
            if now > bar.n:
                bar.update(now - bar.n)  # drawn at most every mininterval

    ticker = threading.Thread(target=tick, name="lanechange-compile-bar", daemon=True)
    ticker.start()
    try:
        for name, secs in zip(names, nominal, strict=True):
            span["current"] = secs
            bar.set_postfix_str(name)
            run_group(name, work)
            span["done"] += secs
            span["current"] = 0.0
    finally:
        stop.set()
        ticker.join()
        bar.n = bar.total
        bar.set_postfix_str("done")
        bar.close()
    return time.perf_counter() - t0
