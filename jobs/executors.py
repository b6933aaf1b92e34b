"""Executors behind one interface: a local process pool (default) and Ray (an existing cluster or a local one).

An executor runs batches of episodes (``jobs.worker.run_batch``) and hands back finished batches as they complete.
It never touches the store: the runner writes results as they arrive.
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import multiprocessing as mp
import os
import socket
import subprocess
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Iterable
from typing import Any

from lanechange.jobs.worker import EpisodeOutcome, EpisodeTask, init_worker, run_batch

BatchResult = list[EpisodeOutcome] | BaseException
"""A finished batch: its outcomes, or the exception that lost the whole batch (a crashed worker)."""

WORKER_ENV = {
    "NUMBA_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "LANECHANGE_COMPILE_NOTICE": "0",  # core.warmup.NOTICE_ENV: the process that started the run says it once
}


RAY_CONNECT_TIMEOUT_S = 30.0
"""How long a Ray address may take to answer as a Ray cluster before the run gives up (issue 19, D6: ray.init on an
unreachable address retries for minutes; issue 28: on a port that accepts TCP but is not Ray, it hung past 100 s)."""

RAY_HANDSHAKE = {
    # A GCS address: the client Ray's own processes use, and the request Ray sends to see its GCS is alive.
    "gcs": "import sys, ray._raylet as r; c = r.GcsClient(address=sys.argv[1]); c.internal_kv_get(b'lanechange', None)",
    # A Ray Client address (ray://): a whole client session, opened and closed.
    "client": "import sys, ray; ray.init(address='ray://' + sys.argv[1], logging_level='ERROR'); ray.shutdown()",
}
"""The handshake a child process makes with a Ray address (the child is killed at the deadline, so a hang cannot
outlive it, and the caller's process holds no half-made Ray connection)."""


def ray_address_problem(address: str | None, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> str | None:
    """Why the Ray cluster at `address` (``host:port`` or ``ray://host:port``) does not answer as Ray within
    timeout_s, or None when it does (or there is nothing to check: no address, ``auto``, ``local``).  A TCP connect
    first (a refused or silent port fails at once), then a real Ray handshake (RAY_HANDSHAKE) in a child process
    within the time left; called before any job is claimed (cli.sweep.make_runner, RayExecutor.start)."""
    if not address or address in ("auto", "local"):
        return None
    client = address.startswith("ray://")
    hostport = address.removeprefix("ray://").rstrip("/")
    host, sep, port_s = hostport.rpartition(":")
    if not sep or not port_s.isdigit():
        return f"cannot read the Ray address {address!r}; expected host:port or ray://host:port"
    deadline = time.monotonic() + timeout_s
    try:
        with socket.create_connection((host.strip("[]"), int(port_s)), timeout=timeout_s):
            pass
    except OSError as exc:
        reason = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        return f"cannot reach the Ray cluster at {address} within {timeout_s:g} s: {reason}"
    script = RAY_HANDSHAKE["client" if client else "gcs"]
    try:
        done = subprocess.run(
            [sys.executable, "-c", script, hostport],
            capture_output=True,
            text=True,
            timeout=max(0.1, deadline - time.monotonic()),
        )
    except subprocess.TimeoutExpired:
        return f"{address} accepts connections but did not answer as a Ray cluster within {timeout_s:g} s"
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no message"])[-1][:200]
        return f"{address} accepts connections but is not a Ray cluster this Ray can join: {last}"
    return None


def cpu_count() -> int:
    """CPUs this process may use (affinity-aware), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


class Executor(ABC):
    """Runs batches of episodes; submit() returns a handle, wait() returns finished (handle, result) pairs."""

    name: str = "executor"

    @property
    @abstractmethod
    def workers(self) -> int:
        """How many batches can run at once."""

    def start(self) -> None:  # noqa: B027 - optional hook
        """Acquire workers (idempotent); called before the first submit."""

    @abstractmethod
    def submit(self, tasks: list[EpisodeTask]) -> int:
        """Queue a batch; returns its handle."""

    @abstractmethod
    def wait(self, timeout: float) -> list[tuple[int, BatchResult]]:
        """Block up to `timeout` s for at least one batch; return every finished one."""

    @abstractmethod
    def cancel(self, handles: Iterable[int]) -> None:
        """Forget batches: pending ones are not started, running ones' results are dropped."""

    @abstractmethod
    def close(self) -> None:
        """Release workers."""

    def __enter__(self) -> Executor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LocalExecutor(Executor):
    """A process pool on this machine (spawned processes, one numba thread each); workers default to the CPU count."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self._workers = workers or cpu_count()
        self._pool: cf.ProcessPoolExecutor | None = None
        self._futures: dict[cf.Future[list[EpisodeOutcome]], int] = {}
        self._dropped: list[cf.Future[list[EpisodeOutcome]]] = []  # cancelled while running
        self._ids = itertools.count(1)

    @property
    def workers(self) -> int:
        return self._workers

    def start(self) -> None:
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self._workers, mp_context=mp.get_context("spawn"), initializer=init_worker
            )
            list(self._pool.map(_noop, range(self._workers)))  # start the workers now, not on the first batch

    def submit(self, tasks: list[EpisodeTask]) -> int:
        self.start()
        assert self._pool is not None
        handle = next(self._ids)
        try:
            fut = self._pool.submit(run_batch, tasks)
        except cf.process.BrokenProcessPool:
            self._restart()
            assert self._pool is not None
            fut = self._pool.submit(run_batch, tasks)
        self._futures[fut] = handle
        return handle

    def _restart(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = None
        self.start()

    def wait(self, timeout: float) -> list[tuple[int, BatchResult]]:
        if not self._futures:
            return []
        done, _ = cf.wait(list(self._futures), timeout=timeout, return_when=cf.FIRST_COMPLETED)
        out: list[tuple[int, BatchResult]] = []
        broken = False
        for fut in done:
            handle = self._futures.pop(fut)
            try:
                out.append((handle, fut.result()))
            except BaseException as exc:  # noqa: BLE001 - a lost batch is reported, not raised
                broken = broken or isinstance(exc, cf.process.BrokenProcessPool)
                out.append((handle, exc))
        if broken:
            self._pool = None  # the next submit starts a fresh pool
        return out

    def cancel(self, handles: Iterable[int]) -> None:
        wanted = set(handles)
        for fut, handle in list(self._futures.items()):
            if handle in wanted:
                if not fut.cancel():
                    self._dropped.append(fut)
                del self._futures[fut]
        self._dropped = [f for f in self._dropped if not f.done()]

    def close(self) -> None:
        """Shut the pool down; workers still busy with forgotten or unfinished batches are terminated."""
        if self._pool is None:
            return
        for fut in self._futures:
            fut.cancel()
        busy = any(not f.done() for f in [*self._futures, *self._dropped])
        self._futures.clear()
        self._dropped.clear()
        if busy:
            procs = list((getattr(self._pool, "_processes", None) or {}).values())
            self._pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:
                proc.terminate()
            for proc in procs:
                proc.join(5)
        else:
            self._pool.shutdown(wait=True, cancel_futures=True)
        self._pool = None


def _noop(_: Any) -> None:
    return None


class RayExecutor(Executor):
    """Ray tasks, one CPU each: connects to `address` (e.g. ``ray://head:10001`` or ``auto``) or starts a local Ray.

    The cluster's workers must be able to import this package (install it there, or pass a runtime_env)."""

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        workers: int | None = None,
        runtime_env: dict[str, Any] | None = None,
        connect_timeout_s: float = RAY_CONNECT_TIMEOUT_S,
    ) -> None:
        self.address = address
        self.connect_timeout_s = connect_timeout_s
        self._requested = workers
        self._workers = workers or 0
        self._runtime_env = runtime_env
        self._refs: dict[Any, int] = {}
        self._ids = itertools.count(1)
        self._remote: Any = None
        self._owns_ray = False

    @property
    def workers(self) -> int:
        return max(1, self._workers)

    def start(self) -> None:
        if self._remote is not None:
            return
        import ray

        if not ray.is_initialized():
            problem = ray_address_problem(self.address, self.connect_timeout_s)
            if problem is not None:
                raise ConnectionError(problem)
            env = dict(self._runtime_env or {})
            env["env_vars"] = {**WORKER_ENV, **env.get("env_vars", {})}
            kwargs: dict[str, Any] = {"runtime_env": env, "log_to_driver": False, "configure_logging": False}
            if self.address:
                ray.init(address=self.address, **kwargs)
            else:
                ray.init(num_cpus=self._requested or cpu_count(), include_dashboard=False, **kwargs)
            self._owns_ray = True
        if not self._requested:
            self._workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        # Per-task env too, so a Ray that the caller initialised also runs one numba thread per task.
        self._remote = ray.remote(num_cpus=1, runtime_env={"env_vars": dict(WORKER_ENV)})(_ray_batch)

    def submit(self, tasks: list[EpisodeTask]) -> int:
        self.start()
        handle = next(self._ids)
        self._refs[self._remote.remote(tasks)] = handle
        return handle

    def wait(self, timeout: float) -> list[tuple[int, BatchResult]]:
        import ray

        if not self._refs:
            return []
        refs = list(self._refs)
        ready, _ = ray.wait(refs, num_returns=1, timeout=timeout)
        if ready:
            ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
        out: list[tuple[int, BatchResult]] = []
        for ref in ready:
            handle = self._refs.pop(ref)
            try:
                out.append((handle, ray.get(ref)))
            except BaseException as exc:  # noqa: BLE001 - a lost batch is reported, not raised
                out.append((handle, exc))
        return out

    def cancel(self, handles: Iterable[int]) -> None:
        import ray

        wanted = set(handles)
        for ref, handle in list(self._refs.items()):
            if handle in wanted:
                try:
                    ray.cancel(ref)
                except Exception:  # noqa: BLE001 - best effort
                    pass
                del self._refs[ref]

    def close(self) -> None:
        if self._refs:
            self.cancel(list(self._refs.values()))
        self._remote = None
        if self._owns_ray:
            import ray

            ray.shutdown()
            self._owns_ray = False


class InlineExecutor(Executor):
    """Runs each batch in the calling thread inside wait(): no processes; for tests and debugging."""

    name = "inline"

    def __init__(self) -> None:
        self._pending: dict[int, list[EpisodeTask]] = {}
        self._ids = itertools.count(1)

    @property
    def workers(self) -> int:
        return 1

    def submit(self, tasks: list[EpisodeTask]) -> int:
        handle = next(self._ids)
        self._pending[handle] = tasks
        return handle

    def wait(self, timeout: float) -> list[tuple[int, BatchResult]]:
        if not self._pending:
            return []
        handle = next(iter(self._pending))
        return [(handle, run_batch(self._pending.pop(handle)))]

    def cancel(self, handles: Iterable[int]) -> None:
        for h in handles:
            self._pending.pop(h, None)

    def close(self) -> None:
        self._pending.clear()


def _ray_batch(tasks: list[EpisodeTask]) -> list[EpisodeOutcome]:
    import ray

    return run_batch(tasks, node=ray.get_runtime_context().get_node_id())


def make_executor(
    backend: str = "local",
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    ray_timeout_s: float = RAY_CONNECT_TIMEOUT_S,
) -> Executor:
    """Build an executor by name: 'local' (process pool), 'ray', or 'inline' (this thread, for tests)."""
    if backend == "local":
        return LocalExecutor(workers)
    if backend == "ray":
        return RayExecutor(ray_address, workers, connect_timeout_s=ray_timeout_s)
    if backend == "inline":
        return InlineExecutor()
    raise ValueError(f"unknown backend {backend!r}; choose local or ray")
