"""Warm the numba kernels: one tiny episode step per planner compiles (or loads from numba's on-disk cache) every
kernel the planners, filters and simulator use, so no user request waits for compilation and no planning time
counts it (SPEC §8's mean / max planning time per decision are the planner's, not the compiler's).

``make install`` runs ``python -m lanechange.server.warmup`` once per machine (the cache is per CPU, LIBRARY-NOTES);
``lanechange serve`` runs :class:`WarmUp` in a background thread at start-up, ``GET /health`` reports ``warming``
until it is done, and an episode step waits for it (``WarmUp.wait``) instead of compiling inside its plan time.
"""

from __future__ import annotations

import logging
import sys
import threading
import time

log = logging.getLogger("lanechange.server")

WARM_ITERATIONS = 4  # a search this small still reaches every kernel
WARM_DEPTH = 3


def warm(planners: tuple[str, ...] | None = None) -> float:
    """Run one step of a tiny episode with each planner (all by default); returns the seconds it took."""
    from lanechange.core.episode import Episode, EpisodeConfig
    from lanechange.core.planners import PLANNER_NAMES

    t0 = time.perf_counter()
    for name in planners or tuple(PLANNER_NAMES):
        cfg = EpisodeConfig(
            planner=name, iterations=WARM_ITERATIONS, depth=WARM_DEPTH, collect_tree=True, collect_rollouts=True
        )
        Episode(cfg).step()
    return time.perf_counter() - t0


class WarmUp:
    """:func:`warm` in a daemon thread; `done` is set when it has finished (or failed: the kernels then compile on
    first use, as they would without it)."""

    def __init__(self) -> None:
        self.done = threading.Event()
        self.seconds: float | None = None
        self.error: str | None = None

    @classmethod
    def finished(cls) -> WarmUp:
        """A warm-up that has nothing to do (the server runs with warm-up off)."""
        w = cls()
        w.done.set()
        return w

    def start(self) -> WarmUp:
        threading.Thread(target=self._run, name="lanechange-warmup", daemon=True).start()
        return self

    def _run(self) -> None:
        try:
            self.seconds = warm()
            log.info("planners warmed up in %.1f s", self.seconds)
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            log.exception("warming up the planners failed")
        finally:
            self.done.set()

    @property
    def warming(self) -> bool:
        return not self.done.is_set()

    def wait(self) -> None:
        """Block (a worker thread) until the warm-up has finished."""
        self.done.wait()


def main() -> int:
    """`python -m lanechange.server.warmup`: warm the on-disk numba cache of this machine and say how long it took."""
    print(f"numba kernels warm ({warm():.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
