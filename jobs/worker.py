"""What runs inside an executor's worker: a batch of episodes, each result or exception returned, never raised."""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any

# Nothing heavy is imported at module level: a fresh worker process must run limit_threads() before numba loads.

FAULT_SEEDS_ENV = "LANECHANGE_FAULT_SEEDS"
"""Test-only fault injection: comma-separated seeds whose episodes raise inside the worker."""


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to run: where its result goes (job, cell, episode index) and its closed-loop configuration."""

    job_id: int
    cell: int
    episode: int
    config: dict[str, Any]


@dataclass
class EpisodeOutcome:
    """A finished episode: the SPEC §8 record, or the error and its traceback."""

    job_id: int
    cell: int
    episode: int
    seed: int
    elapsed_s: float
    record: dict[str, Any] | None = None
    error: str | None = None
    traceback: str | None = None
    cpu_s: float = 0.0  # CPU time of this process for the episode (elapsed_s minus time descheduled)
    node: str = ""  # where it ran: the Ray node id under Ray, else the host name


def limit_threads() -> None:
    """Pin numba (and BLAS) to one thread in this process, so W workers use W cores."""
    for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    if "numba" in sys.modules:
        try:
            import numba

            numba.set_num_threads(1)
        except (ImportError, ValueError, RuntimeError):
            pass


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(1.0)
        if os.getppid() != parent:
            os._exit(0)


def init_worker() -> None:
    """Process-pool initializer: one thread, and exit when the parent dies (e.g. after SIGKILL)."""
    limit_threads()
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()


def worker_info() -> dict[str, Any]:
    """This process's pid and numba thread count (loads numba; for diagnostics and tests)."""
    import numba

    return {"pid": os.getpid(), "numba_threads": int(numba.get_num_threads())}


def _fault_seeds() -> set[int]:
    raw = os.environ.get(FAULT_SEEDS_ENV, "")
    return {int(s) for s in raw.split(",") if s.strip()}


def run_task(task: EpisodeTask) -> EpisodeOutcome:
    """Run one episode; an exception becomes an outcome with its traceback."""
    from lanechange.core.episode import EpisodeConfig, run_episode
    from lanechange.jobs.policy import is_policy, run_policy_config
    from lanechange.jobs.store import validate_record

    seed = int(task.config.get("seed", 0))
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        if seed in _fault_seeds():
            raise RuntimeError(f"injected fault for seed {seed} ({FAULT_SEEDS_ENV})")
        if is_policy(str(task.config.get("planner", ""))):  # a Gymnasium policy cell
            record = run_policy_config(task.config)
        else:
            record = run_episode(EpisodeConfig(**task.config))
        validate_record(record)  # a NaN field is this episode's error, with its traceback, never a dropped row
        out = EpisodeOutcome(task.job_id, task.cell, task.episode, seed, 0.0, record=record)
    except Exception as exc:  # noqa: BLE001 - every failure is recorded, the job goes on
        out = EpisodeOutcome(
            task.job_id,
            task.cell,
            task.episode,
            seed,
            0.0,
            error=f"{type(exc).__name__}: {exc}",
            traceback=traceback.format_exc(),
        )
    out.elapsed_s, out.cpu_s = time.perf_counter() - t0, time.process_time() - c0
    return out


def run_batch(tasks: list[EpisodeTask], node: str | None = None) -> list[EpisodeOutcome]:
    """Run a batch of episodes in order; each outcome names the node it ran on (default: this host)."""
    where = node or socket.gethostname()
    out = [run_task(t) for t in tasks]
    for o in out:
        o.node = where
    return out
