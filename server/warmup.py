"""Warm the numba kernels: every kernel the service, the planners, the filters and the Gymnasium env use is compiled
(or loaded from numba's on-disk cache) once, in named groups, so no user request waits for compilation and no
planning time counts it (SPEC §8's mean / max planning time per decision are the planner's, not the compiler's).

The groups (issue 18 item 6, issue 21 item 6) are core.warmup's (``simulator``, then one per planner), the same the
library's first-use notice and ``lanechange warmup`` run; each group done is stamped in the cache, so a later
process (the CLI, the env) knows the cache holds it.

``lanechange serve`` runs :class:`WarmUp` in a background thread: the server listens and the UI loads at once;
``GET /api/warmup`` (and ``/health``'s ``warming``) say which group is compiling, how many are done and an ETA;
creating an episode whose planner is not warm yet waits for it (server.warmup_routes: 503 with Retry-After naming
the warm-up past its bound); an episode that exists was created warm, so its steps never wait.
``python -m lanechange.server.warmup`` warms a machine's cache in the foreground (the Docker image's build does,
README "Docker").
"""

from __future__ import annotations

import gc
import logging
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from lanechange.core.episode import groups, warm_planner  # noqa: F401  (re-exported; their home is core)
from lanechange.core.gym_env import warm_env as warm_simulator  # noqa: F401
from lanechange.core.warmup import (  # noqa: F401  (re-exported: the groups' constants live in core.warmup)
    DEFAULT_NOMINAL_S,
    NOMINAL_S,
    SIMULATOR,
    WARM_DEPTH,
    WARM_ITERATIONS,
    WARM_RHOS,
    WARM_STEPS,
    mark_warm,
)

log = logging.getLogger("lanechange.server")

RETRY_AFTER_MIN_S = 1
"""The smallest Retry-After (seconds) of a 503 during the warm-up."""


def freeze_long_lived() -> None:
    """Move every object alive now (modules, kernels, settings) out of the garbage collector's scans: building a big
    tree makes enough lists to trigger full collections, and each scanned the whole heap for 90 ms with the GIL held
    (issue 19, item 2).  Called at start (server.offloop.favour_the_loop) and again when the warm-up has loaded the
    kernels.  It lives here, not in server.offloop, so that this module imports nothing of the project outside core/:
    the Docker image's warm-up layer holds only core/ and this file of server/ (issue 28 item 1)."""
    gc.freeze()


def warm() -> float:
    """Run every group in this thread, stamping each in the cache (core.warmup); returns the seconds it took."""
    t0 = time.perf_counter()
    for name, work in groups():
        work()
        mark_warm(name)
    return time.perf_counter() - t0


@dataclass
class Group:
    """One warm-up group's progress."""

    name: str
    state: str = "pending"  # pending, running, done
    seconds: float | None = None


class WarmUp:
    """The warm-up groups in a daemon thread, with their progress (`status`); `done` is set when all have finished
    (or one failed: the kernels then compile on first use, as they would without a warm-up)."""

    def __init__(self, work: list[tuple[str, Callable[[], None]]] | None = None) -> None:
        self.done = threading.Event()
        self.seconds: float | None = None
        self.error: str | None = None
        self._work = work
        self._groups: list[Group] = [] if work is None else [Group(n) for n, _ in work]
        self._started: float | None = None
        self._lock = threading.Lock()

    @classmethod
    def finished(cls) -> WarmUp:
        """A warm-up that has nothing to do (the server runs with warm-up off)."""
        w = cls([])
        w.done.set()
        return w

    def start(self) -> WarmUp:
        threading.Thread(target=self._run, name="lanechange-warmup", daemon=True).start()
        return self

    def _run(self) -> None:
        t0 = time.perf_counter()
        try:
            work = self._work if self._work is not None else groups()
            with self._lock:
                self._groups = [Group(n) for n, _ in work]
                self._started = t0
            for group, (_, fn) in zip(self._groups, work, strict=True):
                group.state = "running"
                g0 = time.perf_counter()
                fn()
                mark_warm(group.name)
                group.seconds, group.state = time.perf_counter() - g0, "done"
            self.seconds = time.perf_counter() - t0
            log.info("planners warmed up in %.1f s", self.seconds)
            freeze_long_lived()  # the loaded kernels stay out of later full collections
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            log.exception("warming up the planners failed; kernels compile on first use")
        finally:
            self.done.set()

    @property
    def warming(self) -> bool:
        return not self.done.is_set()

    def wait(self) -> None:
        """Block (a worker thread) until the warm-up has finished."""
        self.done.wait()

    def ready(self, planner: str) -> bool:
        """Whether an episode of `planner` can start without compiling: the warm-up is over (or failed), or both the
        simulator group and the planner's own group are done (the heuristic has none: the simulator's covers it)."""
        if self.done.is_set():
            return True
        with self._lock:
            states = {g.name: g.state for g in self._groups}
        return states.get(SIMULATOR) == "done" and states.get(planner, "done") == "done"

    def eta_s(self) -> float | None:
        """Seconds left: the NOMINAL_S of the groups not done, scaled by the measured / nominal time of the groups
        done, less the time already spent in the running one (None before the groups are listed, 0 when over)."""
        if self.done.is_set():
            return 0.0
        with self._lock:
            gs = [Group(g.name, g.state, g.seconds) for g in self._groups]
            started = self._started
        if started is None:
            return None
        nominal = {g.name: NOMINAL_S.get(g.name, DEFAULT_NOMINAL_S) for g in gs}
        done = [g for g in gs if g.state == "done"]
        spent = sum(g.seconds or 0.0 for g in done)
        scale = spent / sum(nominal[g.name] for g in done) if done else 1.0
        pending = sum(nominal[g.name] for g in gs if g.state == "pending") * scale
        running = [g for g in gs if g.state == "running"]
        into = time.perf_counter() - started - spent  # seconds spent in the running group so far
        return pending + sum(max(nominal[g.name] * scale - into, 0.0) for g in running)

    def status(self) -> dict[str, Any]:
        """GET /api/warmup: ready, the group compiling, counts, ETA, the planners ready, each group's state."""
        from lanechange.core.planners import PLANNER_NAMES

        with self._lock:
            gs = [Group(g.name, g.state, g.seconds) for g in self._groups]
        running = next((g.name for g in gs if g.state == "running"), None)
        eta = self.eta_s()
        return {
            "ready": self.done.is_set(),
            "current": running,
            "done": sum(g.state == "done" for g in gs),
            "total": len(gs),
            "eta_s": None if eta is None else round(eta, 1),
            "seconds": None if self.seconds is None else round(self.seconds, 2),
            "error": self.error,
            "planners_ready": [p for p in PLANNER_NAMES if self.ready(p)],
            "groups": [
                {"name": g.name, "state": g.state, "seconds": None if g.seconds is None else round(g.seconds, 2)}
                for g in gs
            ],
        }

    def retry_after_s(self) -> int:
        """Retry-After of a 503 while warming: the ETA, at least RETRY_AFTER_MIN_S."""
        eta = self.eta_s()
        return max(RETRY_AFTER_MIN_S, round(eta) if eta is not None else RETRY_AFTER_MIN_S)


def main() -> int:
    """`python -m lanechange.server.warmup`: warm the on-disk numba cache of this machine and say how long it took."""
    print(f"numba kernels warm ({warm():.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
