"""The job runner: turns a stored job into batches of missing episodes, runs them on an executor, stores results.

Embedding (the HTTP service)::

    store = Store("data/jobs.sqlite")
    runner = JobRunner(store, LocalExecutor())   # or RayExecutor(address), or backend="ray"
    runner.subscribe(lambda p: print(p.job_id, p.done, p.total))
    runner.start()                               # background thread; re-queues interrupted jobs
    job_id = runner.submit({"study": "pareto", "episodes": 100})
    runner.cancel(job_id)
    runner.stop()                                # a running job goes back to "queued" and resumes on next start

Foreground (the CLI)::

    runner.run_job(job_id, on_progress=callback)  # blocks until done/failed/cancelled

Length (about 600 lines, over the project's 500): JobRunner is one state machine (claim, batches, heartbeats,
cancellation, store failures) whose methods share its locks and counters; what runs in a worker (jobs.worker) and
the executors (jobs.executors) already live apart.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from typing import Any

from lanechange.jobs.executors import Executor, make_executor
from lanechange.jobs.policy import is_policy
from lanechange.jobs.provenance import check_same_code, runs_here
from lanechange.jobs.provenance import current as current_code
from lanechange.jobs.spec import Cell, JobSpec, known_planners, parse_spec
from lanechange.jobs.store import Store, StoreError, StoreWriteError, new_owner
from lanechange.jobs.worker import EpisodeOutcome, EpisodeTask

log = logging.getLogger(__name__)

TERMINAL = ("done", "failed", "cancelled")
FINISH_ATTEMPTS = 3
"""How often a run's final status is tried after a failed write before the job is left to the interrupted-job
recovery (Store.requeue_interrupted: a dead owner or a stale heartbeat)."""


class JobBusyError(RuntimeError):
    """The job is running under another live runner."""


@dataclass
class JobProgress:
    """A snapshot sent to progress listeners after every stored batch and on every status change."""

    job_id: int
    status: str
    done: int  # episodes stored
    failed: int  # episodes that raised (recorded with their traceback)
    total: int
    ran: int  # episodes finished by this run (stored or failed)
    elapsed_s: float  # since this run started
    rate: float  # episodes per second in this run
    eta_s: float | None
    error: str | None = None  # the job's error once it ended

    @property
    def fraction(self) -> float:
        """(done + failed) / total."""
        return (self.done + self.failed) / self.total if self.total else 1.0

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-ready)."""
        d = asdict(self)
        d["fraction"] = self.fraction
        return d


ProgressCallback = Callable[[JobProgress], None]


@dataclass
class _Tally:
    """What one run has finished so far (kept outside _drive, so a run that ends in an exception still counts)."""

    ran: int = 0


@dataclass
class _Pending:
    task: EpisodeTask
    planner: str
    attempts: int = 0


class JobRunner:
    """Runs stored jobs on an executor; embeddable (start/stop a background thread) or used in the foreground."""

    def __init__(
        self,
        store: Store,
        executor: Executor | None = None,
        *,
        backend: str = "local",
        workers: int | None = None,
        ray_address: str | None = None,
        task_seconds: float = 1.0,
        min_task_seconds: float = 0.05,
        max_batch: int = 500,
        inflight_per_worker: int = 2,
        poll_s: float = 0.2,
        heartbeat_s: float = 5.0,
    ) -> None:
        """`executor` defaults to make_executor(backend, workers=..., ray_address=...), created on first use.
        Batches aim at `task_seconds` of work each (episode times are measured per planner), at most `max_batch`
        episodes, shrinking to `min_task_seconds` near the end of a job so that every worker finishes together."""
        self.store = store
        self._executor = executor
        self._executor_args = {"backend": backend, "workers": workers, "ray_address": ray_address}
        self.task_seconds = task_seconds
        self.min_task_seconds = min_task_seconds
        self.max_batch = max_batch
        self.inflight_per_worker = inflight_per_worker
        self.poll_s = poll_s
        self.heartbeat_s = heartbeat_s
        self.owner = new_owner()
        self._listeners: list[ProgressCallback] = []
        self._cancel_events: dict[int, threading.Event] = {}
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._run_lock = threading.Lock()
        self._est: dict[str, float] = {}  # seconds per episode, per planner
        self.current_job: int | None = None
        self.store_seconds = 0.0  # time spent writing results (for the overhead bench)
        self.episode_seconds = 0.0  # worker wall time spent in episodes
        self.episode_cpu_seconds = 0.0  # worker CPU time spent in episodes
        self.episodes_per_node: Counter[str] = Counter()  # stored episodes by the node that ran them
        self.problem: str | None = None  # why the runner cannot run now (a store it cannot write), else None
        self._unrecorded: dict[int, tuple[str, str | None]] = {}  # run ends the store refused; written by _probe
        self._last_probe = 0.0

    # -- executor ----------------------------------------------------------------------------------------------
    @property
    def executor(self) -> Executor:
        """The executor (created on first use)."""
        if self._executor is None:
            self._executor = make_executor(**self._executor_args)  # type: ignore[arg-type]
        return self._executor

    # -- listeners ---------------------------------------------------------------------------------------------
    def subscribe(self, callback: ProgressCallback) -> Callable[[], None]:
        """Call `callback(JobProgress)` after every stored batch and status change; returns an unsubscribe."""
        self._listeners.append(callback)
        return lambda: self._listeners.remove(callback) if callback in self._listeners else None

    def _emit(self, progress: JobProgress, extra: ProgressCallback | None) -> None:
        for cb in [*self._listeners, *([extra] if extra else [])]:
            try:
                cb(progress)
            except Exception:  # noqa: BLE001 - a listener never breaks a job
                log.exception("progress listener failed")

    # -- public API --------------------------------------------------------------------------------------------
    def submit(self, spec: JobSpec | dict[str, Any], *, resume: bool = True, allow_other_code: bool = False) -> int:
        """Validate and queue a job; an identical spec with an unfinished job resumes that job (same id).

        Resuming a job that other code ran raises jobs.provenance.OtherCodeError unless `allow_other_code` (which
        records this code on the job)."""
        if not isinstance(spec, JobSpec):
            spec = parse_spec(spec)
        self._write_unrecorded()  # a job whose end was not written yet is not left `running` by a resubmission
        if resume:
            job = self.store.find_unfinished(spec.spec_hash())
            if job is not None:
                self._allow(job, allow_other_code)
                if job["status"] in ("cancelled", "failed"):
                    self.store.requeue(job["id"])
                elif job["status"] == "running":
                    self.store.requeue_interrupted()
                self._wake.set()
                return int(job["id"])
        job_id = self.store.create_job(spec)
        self._wake.set()
        return job_id

    def cancel(self, job_id: int) -> bool:
        """Cancel a queued or running job (in this or another process); the run stops within about poll_s."""
        ok = self.store.request_cancel(job_id)
        ev = self._cancel_events.get(job_id)
        if ev is not None:
            ev.set()
        return ok

    def _allow(self, job: dict[str, Any], allow_other_code: bool) -> None:
        """Refuse (OtherCodeError) to continue a job that other code ran, unless allowed; an allowed one records
        this code, so the runner that takes it from the queue runs it (jobs.provenance.runs_here)."""
        now = current_code()
        check_same_code(job, allow=allow_other_code, now=now)
        self.store.record_code(int(job["id"]), now)

    def resume(self, job_id: int, *, retry_failed: bool = False, allow_other_code: bool = False) -> bool:
        """Re-queue an interrupted, cancelled or failed job (optionally re-running its failed episodes); a job that
        other code ran raises OtherCodeError unless `allow_other_code`."""
        job = self.store.get_job(job_id)
        if job is not None:
            self._allow(job, allow_other_code)
        ok = self.store.requeue(job_id, retry_failed=retry_failed)
        self._wake.set()
        return ok

    def progress(self, job_id: int) -> dict[str, Any] | None:
        """The stored job (status, episodes_done, episodes_failed, total, progress, ...) or None."""
        return self.store.get_job(job_id)

    def wait(self, job_id: int, timeout: float | None = None, poll_s: float = 0.1) -> str | None:
        """Block until the job is done/failed/cancelled (or timeout); returns its status."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            status = self.store.status(job_id)
            if status is None or status in TERMINAL:
                return status
            if deadline is not None and time.monotonic() >= deadline:
                return status
            time.sleep(poll_s)

    def start(self) -> None:
        """Re-queue interrupted jobs and run queued jobs, oldest first, in a background thread."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._stop.clear()
        self.store.requeue_interrupted()
        self._thread = threading.Thread(target=self._loop, name="lanechange-job-runner", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 30.0) -> None:
        """Stop the background thread; a running job is put back in the queue; the executor is closed."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        self.close()

    def close(self) -> None:
        """Release the executor's workers."""
        if self._executor is not None:
            self._executor.close()

    @property
    def running(self) -> bool:
        """Whether the background thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def health(self) -> tuple[bool, str | None]:
        """(can run jobs now, why not): the thread is alive and the store took the last write (issue 19, D1)."""
        if not self.running:
            return False, "the job runner thread is not running"
        return self.problem is None, self.problem

    def _store_failed(self, exc: StoreError) -> None:
        """Remember why the store cannot be written (reported by health() until a write or a probe succeeds)."""
        self.problem = str(exc)
        self._last_probe = time.monotonic()

    def _probe(self) -> None:
        """While a problem is recorded: a write probe every heartbeat_s; it clears the problem once the store takes
        writes again (the disk was freed), so /health recovers without a job; then the ends of runs that could not
        be written are written."""
        if self.problem is None or time.monotonic() - self._last_probe < self.heartbeat_s:
            return
        self._last_probe = time.monotonic()
        try:
            self.store.probe_write()
            self._write_unrecorded()
        except StoreError as exc:
            self.problem = str(exc)
            return
        log.info("the job store takes writes again")
        self.problem = None

    def _write_unrecorded(self) -> None:
        """Write the ends of runs that the store refused before (StoreWriteError if it still does)."""
        for job_id, (status, error) in list(self._unrecorded.items()):
            self.store.finish(job_id, self.owner, status, error)
            del self._unrecorded[job_id]

    def unrecorded(self, job_id: int) -> tuple[str, str | None] | None:
        """(status, error) of a run of this job that ended but could not be written to the store yet, else None."""
        return self._unrecorded.get(job_id)

    # -- background loop ---------------------------------------------------------------------------------------
    def _loop(self) -> None:
        last_requeue = time.monotonic()
        while not self._stop.is_set():
            try:
                self.store.check_file()  # a deleted store file shows in health() at once, not at the next job
                self._probe()
                if time.monotonic() - last_requeue > 10.0:
                    last_requeue = time.monotonic()
                    self.store.requeue_interrupted()
                # A queued job whose latest code is other code waits for a resume that allows it (jobs.provenance).
                queued = [job for job in self.store.list_jobs(status="queued") if runs_here(job)]
            except StoreError as exc:  # the loop survives a store it cannot use for now (a full disk)
                self._store_failed(exc)
                self._wake.wait(self.heartbeat_s)
                self._wake.clear()
                continue
            if not queued:
                self._wake.wait(1.0)
                self._wake.clear()
                continue
            job_id = int(queued[-1]["id"])  # list_jobs is newest first
            try:
                self.run_job(job_id, stop_event=self._stop)
            except JobBusyError:
                time.sleep(self.poll_s)
            except StoreError as exc:  # claim() could not write: the job is still queued; retry after a pause
                self._store_failed(exc)
                log.error("job %s: %s", job_id, exc)
                self._wake.wait(self.heartbeat_s)
                self._wake.clear()
            except Exception:  # noqa: BLE001 - the loop survives a broken job
                log.exception("job %s failed", job_id)

    # -- running one job ---------------------------------------------------------------------------------------
    def run_job(
        self,
        job_id: int,
        *,
        on_progress: ProgressCallback | None = None,
        stop_event: threading.Event | None = None,
        allow_other_code: bool = False,
    ) -> dict[str, Any]:
        """Run the job's missing episodes in this thread until done, failed, cancelled or stopped; returns the job.

        Raises JobBusyError if another live runner owns it, KeyError if it does not exist and OtherCodeError if its
        latest code is not this one (jobs.provenance.runs_here) unless `allow_other_code`."""
        with self._run_lock:
            return self._run_job(job_id, on_progress, stop_event, allow_other_code)

    def _run_job(
        self,
        job_id: int,
        on_progress: ProgressCallback | None,
        stop_event: threading.Event | None,
        allow_other_code: bool,
    ) -> dict[str, Any]:
        job = self.store.get_job(job_id)
        if job is None:
            raise KeyError(f"no job {job_id}")
        if job["status"] == "done":
            return job
        if not runs_here(job):
            self._allow(job, allow_other_code)
        if job["status"] in ("failed", "cancelled"):
            self.store.requeue(job_id)
        executor = self.executor
        run = self.store.claim(job_id, self.owner, backend=executor.name)
        if run is None:
            raise JobBusyError(f"job {job_id} is running under {self.store.get_job(job_id)['owner']}")  # type: ignore[index]
        self.problem = None  # the claim was written: the store takes writes
        self._unrecorded.pop(job_id, None)
        self.current_job = job_id
        cancel_ev = self._cancel_events.setdefault(job_id, threading.Event())
        cancel_ev.clear()
        t0 = time.monotonic()
        tally = _Tally()
        try:
            spec = self.store.job_spec(job_id)
            names = known_planners()
            unknown = [p for p in spec.planners if p not in names and not is_policy(p)]  # jobs.policy cells
            if unknown:
                raise ValueError(f"unknown planner {unknown[0]!r}; this build has {', '.join(names)}")
            executor.start()
            self._drive(job_id, run, spec, executor, t0, on_progress, cancel_ev, stop_event, tally)
            final = self.store.status(job_id)
            if final == "running":
                if stop_event is not None and stop_event.is_set():
                    self.store.finish(job_id, self.owner, "queued")
                else:
                    job = self.store.get_job(job_id)
                    assert job is not None
                    all_failed = job["episodes_done"] == 0 and job["episodes_failed"] > 0
                    status = "failed" if all_failed else "done"
                    err = f"all {job['episodes_failed']} episodes raised" if all_failed else None
                    if job["episodes_failed"] and not all_failed:
                        err = f"{job['episodes_failed']} episode(s) raised; see errors"
                    mismatch = self._count_mismatch(job)
                    if mismatch is not None:
                        status, err = "failed", mismatch
                        log.error("job %s: %s", job_id, mismatch)
                    self.store.finish(job_id, self.owner, status, err)
        except StoreError as exc:  # a write failed (full disk, read-only store): one line, no traceback
            self._store_failed(exc)
            log.error("job %s failed: %s", job_id, exc)
            self._finish_after_failure(job_id, "failed", str(exc))
        except Exception as exc:
            log.exception("job %s failed", job_id)
            self._finish_after_failure(job_id, "failed", f"{type(exc).__name__}: {exc}")
        except BaseException:  # KeyboardInterrupt, SystemExit: interrupted, not failed; resumable at once
            self._finish_after_failure(job_id, "queued", None)
            raise
        finally:
            self.current_job = None
            self._cancel_events.pop(job_id, None)
        job = self.store.get_job(job_id)
        assert job is not None
        if job_id in self._unrecorded:  # the run ended; the store still says running (a full disk)
            job["status"], job["error"] = self._unrecorded[job_id]
        self._emit(self._snapshot(job, tally.ran, t0), on_progress)
        job["ran"] = tally.ran
        return job

    def _finish_after_failure(self, job_id: int, status: str, error: str | None) -> None:
        """Record a run's end after an exception.  The executor is closed first (the next run starts clean workers;
        no batch of this run can reach another job), then the status is written, retried FINISH_ATTEMPTS times on a
        store that refuses writes.  If every attempt fails the job stays `running` under this owner until the
        store takes writes again (_probe) or, if this process ends first, the interrupted-job recovery re-queues it (a
        dead owner).  Until then unrecorded() and the progress snapshots carry the run's real end."""
        try:
            self.close()
        except Exception:  # noqa: BLE001 - a broken executor must not keep the status from being written
            log.exception("closing the executor failed")
        for attempt in range(FINISH_ATTEMPTS):
            try:
                self.store.finish(job_id, self.owner, status, error)
                return
            except StoreWriteError as exc:
                self._store_failed(exc)
                if attempt + 1 < FINISH_ATTEMPTS:
                    time.sleep(self.poll_s)
        self._unrecorded[job_id] = (status, error)
        log.error("job %s: could not record its end (%s); written once the store takes writes again", job_id, status)

    def _count_mismatch(self, job: dict[str, Any]) -> str | None:
        """The finish check: a finished job's done + failed must equal its total and its stored rows (episodes and
        errors tables); a message saying what differs, or None.  Catches any path that loses a row silently."""
        rows, errors = self.store.count_episodes(job["id"]), self.store.count_errors(job["id"])
        done, failed, total = job["episodes_done"], job["episodes_failed"], job["total"]
        if (done, failed) == (rows, errors) and done + failed == total:
            return None
        return (
            f"count check failed: done {done} + failed {failed} of total {total}, but the store holds {rows} "
            f"episode rows and {errors} error rows"
        )

    def _snapshot(self, job: dict[str, Any], ran: int, t0: float) -> JobProgress:
        elapsed = time.monotonic() - t0
        rate = ran / elapsed if elapsed > 0 else 0.0
        remaining = job["total"] - job["episodes_done"] - job["episodes_failed"]
        eta = remaining / rate if rate > 0 else None
        return JobProgress(
            job["id"],
            job["status"],
            job["episodes_done"],
            job["episodes_failed"],
            job["total"],
            ran,
            elapsed,
            rate,
            eta,
            job.get("error"),
        )

    def _todo(self, job_id: int, spec: JobSpec) -> tuple[int, Iterator[_Pending]]:
        """How many episodes are missing, and those episodes episode-major (episode k of every cell before k + 1)
        so that partial results cover every cell evenly."""
        cells: list[Cell] = spec.cells()
        mask = self.store.finished_mask(job_id, len(cells), spec.episodes)

        def gen() -> Iterator[_Pending]:
            for k in range(spec.episodes):
                for cell in cells:
                    if not mask[cell.index, k]:
                        cfg = spec.episode_config(cell, k)
                        yield _Pending(EpisodeTask(job_id, cell.index, k, asdict(cfg)), cell.planner)

        return int(mask.size - mask.sum()), gen()

    def _target_seconds(self, remaining: int, workers: int) -> float:
        """Guided self-scheduling: task_seconds of work per batch, less near the end so workers finish together."""
        if not self._est:
            return self.task_seconds
        mean = sum(self._est.values()) / len(self._est)
        return min(self.task_seconds, max(self.min_task_seconds, remaining * mean / (3.0 * workers)))

    def _next_batch(self, retry: deque[_Pending], todo: Iterator[_Pending], target: float) -> list[_Pending]:
        if retry:
            return [retry.popleft()]
        batch: list[_Pending] = []
        budget = 0.0
        for item in todo:
            batch.append(item)
            est = self._est.get(item.planner)
            budget += target if est is None else est
            if budget >= target or len(batch) >= self.max_batch:
                break
        return batch

    def _drive(
        self,
        job_id: int,
        run: int,
        spec: JobSpec,
        executor: Executor,
        t0: float,
        on_progress: ProgressCallback | None,
        cancel_ev: threading.Event,
        stop_event: threading.Event | None,
        tally: _Tally,
    ) -> None:
        """Keep the executor busy with the job's missing episodes and store each finished batch, until the job is
        complete, cancelled or stopped.  Batches still in flight when it returns or raises are cancelled, so no
        result of this run can reach a later one (issue 19, D1)."""
        inflight: dict[int, list[_Pending]] = {}
        try:
            self._drive_batches(job_id, run, spec, executor, t0, on_progress, cancel_ev, stop_event, tally, inflight)
        finally:
            if inflight:
                executor.cancel(list(inflight))

    def _drive_batches(
        self,
        job_id: int,
        run: int,
        spec: JobSpec,
        executor: Executor,
        t0: float,
        on_progress: ProgressCallback | None,
        cancel_ev: threading.Event,
        stop_event: threading.Event | None,
        tally: _Tally,
        inflight: dict[int, list[_Pending]],
    ) -> None:
        remaining, todo = self._todo(job_id, spec)
        retry: deque[_Pending] = deque()
        capacity = max(1, executor.workers * self.inflight_per_worker)
        exhausted = False
        last_beat = time.monotonic()
        job = self.store.get_job(job_id)
        assert job is not None
        self._emit(self._snapshot(job, 0, t0), on_progress)
        while True:
            if cancel_ev.is_set() or (stop_event is not None and stop_event.is_set()):
                break
            while len(inflight) < capacity and (retry or not exhausted):
                batch = self._next_batch(retry, todo, self._target_seconds(remaining, executor.workers))
                if not batch:
                    exhausted = True
                    break
                remaining -= sum(1 for p in batch if p.attempts == 0)
                inflight[executor.submit([p.task for p in batch])] = batch
            if not inflight:
                break
            finished = executor.wait(self.poll_s)
            for handle, result in finished:
                batch = inflight.pop(handle)
                tally.ran += self._handle(job_id, run, batch, result, retry)
            now = time.monotonic()
            if now - last_beat >= self.heartbeat_s or finished:
                if now - last_beat >= self.heartbeat_s:
                    status = self.store.heartbeat(job_id, self.owner)
                    last_beat = now
                else:
                    status = self.store.status(job_id)
                if status != "running":
                    cancel_ev.set()
                if finished:
                    job = self.store.get_job(job_id)
                    if job is not None:
                        self._emit(self._snapshot(job, tally.ran, t0), on_progress)
            elif self.store.status(job_id) != "running":
                cancel_ev.set()

    def _handle(self, job_id: int, run: int, batch: list[_Pending], result: Any, retry: deque[_Pending]) -> int:
        if isinstance(result, BaseException):
            # The whole batch was lost (a worker crashed): retry its episodes one by one, then record them.
            errors = []
            for p in batch:
                p.attempts += 1
                if p.attempts <= 2:
                    retry.append(p)
                else:
                    msg = f"{type(result).__name__}: {result}"
                    errors.append((p.task.cell, p.task.episode, int(p.task.config["seed"]), msg, msg))
            if errors:
                self._write(job_id, run, [], errors)
            return len(errors)
        rows, errors = [], []
        nodes: Counter[str] = Counter()
        outcome: EpisodeOutcome
        for outcome in result:
            nodes[outcome.node] += 1
            self.episode_seconds += outcome.elapsed_s
            self.episode_cpu_seconds += outcome.cpu_s
            if outcome.record is not None:
                rows.append((outcome.cell, outcome.episode, outcome.record, outcome.elapsed_s, outcome.node))
                planner = outcome.record["planner"]
                prev = self._est.get(planner)
                self._est[planner] = outcome.elapsed_s if prev is None else 0.8 * prev + 0.2 * outcome.elapsed_s
            else:
                errors.append(
                    (outcome.cell, outcome.episode, outcome.seed, outcome.error or "", outcome.traceback or "")
                )
        self._write(job_id, run, rows, errors)
        self.episodes_per_node.update(nodes)  # only once stored: a batch lost to a failed write is not counted
        return len(rows) + len(errors)

    def _write(self, job_id: int, run: int, rows: list[Any], errors: list[Any]) -> None:
        t = time.perf_counter()
        self.store.write_results(job_id, rows, errors, run=run, owner=self.owner)
        self.store_seconds += time.perf_counter() - t
