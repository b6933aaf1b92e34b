"""`lanechange sweep`: run a study (or a custom grid) on the durable job queue, with a progress bar and ETA.

Re-running an interrupted sweep with the same arguments resumes the same job and runs only the missing episodes.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from typing import Any

from lanechange.cli.errors import StoreFailure
from lanechange.cli.main import CliError
from lanechange.cli.search_flags import add_unvisited_arg
from lanechange.jobs.executors import RAY_CONNECT_TIMEOUT_S

SPEC_FLAGS = (
    "study",
    "planners",
    "lams",
    "rhos",
    "plan_rhos",
    "expansions",
    "episodes",
    "seed",
    "iterations",
    "depth",
    "unvisited",
)


def store_path(raw: str) -> str:
    """--db's type: a non-empty path (an empty one would name the working directory)."""
    if not raw.strip():
        raise argparse.ArgumentTypeError("the store path is empty; give a file such as data/jobs.sqlite")
    return raw


def add_store_arg(p: argparse.ArgumentParser) -> None:
    """--db PATH."""
    p.add_argument(
        "--db", type=store_path, default=None, help="job store (SQLite); default $LANECHANGE_DB or data/jobs.sqlite"
    )


def add_runner_args(p: argparse.ArgumentParser) -> None:
    """--workers, --force-workers, --backend, --ray-address, --ray-timeout, --db, --json, --quiet,
    --allow-other-code (jobs.provenance)."""
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: CPU count, at most it)")
    p.add_argument("--force-workers", action="store_true", help="allow --workers above the CPU count")
    p.add_argument("--backend", choices=("local", "ray"), default="local", help="executor (default local)")
    p.add_argument("--ray-address", default=None, help="Ray cluster address (default: start a local Ray)")
    p.add_argument(
        "--ray-timeout",
        type=float,
        default=RAY_CONNECT_TIMEOUT_S,
        help=f"seconds the Ray address may take to answer (default {RAY_CONNECT_TIMEOUT_S:g})",
    )
    add_store_arg(p)
    p.add_argument("--json", action="store_true", help="print one JSON object at the end")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--allow-other-code",
        action="store_true",
        help="resume or reuse a job that another package version or kernel source ran (mixes code versions)",
    )


def add_parser(sub: Any) -> None:
    """Register `sweep`."""
    p = sub.add_parser("sweep", help="run a study or a custom grid of episodes (SPEC §8)", description=__doc__)
    p.add_argument(
        "--study",
        default="custom",
        choices=("pareto", "correlation", "correlation-robustness", "domain-robustness", "custom"),
        help="preset grid; flags below override its fields",
    )
    p.add_argument("--planners", default=None, help="comma-separated planner names, or 'all' (the six paper ones)")
    p.add_argument("--lams", default=None, help="comma-separated λ values")
    p.add_argument("--rhos", default=None, help="comma-separated world ρ values")
    p.add_argument("--plan-rhos", dest="plan_rhos", default=None, help="comma-separated planning ρ (default: = ρ)")
    p.add_argument("--expansions", default=None, help="comma-separated world expansion factors f")
    p.add_argument("--episodes", type=int, default=None, help="episodes per cell (default 100)")
    p.add_argument("--seed", type=int, default=None, help="base seed: episode k uses seed + k (default 0)")
    p.add_argument("--iterations", type=int, default=None, help="search iterations per decision (default 1000)")
    p.add_argument("--depth", type=int, default=None, help="search depth (default 40)")
    add_unvisited_arg(p, None)
    add_runner_args(p)
    p.set_defaults(func=run)


def spec_from_args(args: argparse.Namespace) -> Any:
    """Validate the spec flags; raise CliError naming the bad field."""
    from pydantic import ValidationError

    from lanechange.jobs.spec import parse_spec, spec_error_message

    data = {k: getattr(args, k, None) for k in SPEC_FLAGS}
    for name, value in data.items():  # comma lists: an empty item is a typo, never silently dropped
        if isinstance(value, str) and "," in value:
            items = value.split(",")
            empty = next((i for i, item in enumerate(items, 1) if not item.strip()), None)
            if empty is not None:
                raise CliError(f"--{name.replace('_', '-')}: item {empty} of {value!r} is empty")
    try:
        return parse_spec({k: v for k, v in data.items() if v is not None})
    except ValidationError as exc:
        raise CliError(spec_error_message(exc)) from None


def open_store(args: argparse.Namespace) -> Any:
    """The Store at --db."""
    from lanechange.jobs.store import Store, StoreError

    try:
        return Store(args.db)
    except (StoreError, OSError) as exc:
        raise CliError(f"cannot open store: {exc}") from None


def make_runner(args: argparse.Namespace, store: Any) -> Any:
    """A JobRunner for the executor flags."""
    from lanechange.jobs.executors import cpu_count, make_executor, ray_address_problem
    from lanechange.jobs.runner import JobRunner

    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers must be >= 1, got {args.workers}")
    cpus = cpu_count()
    if args.workers is not None and args.workers > cpus and args.backend == "local" and not args.force_workers:
        raise CliError(f"--workers {args.workers} is more than the {cpus} CPUs here; add --force-workers to insist")
    if args.backend == "ray":
        from lanechange.extras import require

        require("ray", "--backend ray")  # one line naming the extra (lanechange.extras)
        if not args.ray_timeout > 0:
            raise CliError(f"--ray-timeout must be > 0, got {args.ray_timeout}")
        problem = ray_address_problem(args.ray_address, args.ray_timeout)
        if problem is not None:  # before anything runs: the job, if it exists, stays as it was (resumable)
            raise CliError(problem)
    executor = make_executor(
        args.backend, workers=args.workers, ray_address=args.ray_address, ray_timeout_s=args.ray_timeout
    )
    return JobRunner(store, executor)


class ProgressBar:
    """A tqdm bar (stderr) fed by JobProgress snapshots."""

    def __init__(self, total: int, initial: int, desc: str, disable: bool) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=total,
            initial=initial,
            desc=desc,
            unit="ep",
            disable=disable,
            file=sys.stderr,
            dynamic_ncols=True,
            smoothing=0.05,
        )
        self.seen = initial

    def update(self, done: int, failed: int = 0) -> None:
        """Move to done + failed episodes."""
        n = done + failed
        if n > self.seen:
            self.bar.update(n - self.seen)
            self.seen = n
        if failed:
            self.bar.set_postfix(errors=failed, refresh=False)

    def close(self) -> None:
        """Finish the bar."""
        self.bar.close()


def submit(args: argparse.Namespace, runner: Any, spec: Any) -> int:
    """runner.submit with --allow-other-code; a job that other code ran is a one-line CliError naming both codes."""
    from lanechange.jobs.provenance import OtherCodeError

    try:
        return int(runner.submit(spec, allow_other_code=args.allow_other_code))
    except OtherCodeError as exc:
        runner.close()
        raise CliError(str(exc)) from None


def run_to_end(
    args: argparse.Namespace, store: Any, runner: Any, job_id: int, label: str | None = None
) -> dict[str, Any]:
    """Run (or, if another live runner has it, follow) a job until it ends, with a progress bar (`label` names it)."""
    from lanechange.core.episode import warm_group
    from lanechange.core.planner_names import PLANNER_NAMES
    from lanechange.core.warmup import ensure, groups_for
    from lanechange.jobs.provenance import OtherCodeError
    from lanechange.jobs.runner import TERMINAL, JobBusyError

    job = store.get_job(job_id)
    if job["status"] != "done":  # the kernels compile here once, then every worker loads them (core.warmup)
        planners = [p for p in job["spec"].get("planners", ()) if p in PLANNER_NAMES]
        names = dict.fromkeys(g for p in planners or [None] for g in groups_for(p))
        ensure(names, f"job {job_id}", warm_group, quiet=args.quiet)
    desc = f"job {job_id}" if label is None else f"job {job_id} ({label})"
    bar = ProgressBar(job["total"], job["episodes_done"] + job["episodes_failed"], desc, args.quiet)
    try:
        try:
            job = runner.run_job(
                job_id, on_progress=lambda p: bar.update(p.done, p.failed), allow_other_code=args.allow_other_code
            )
        except OtherCodeError as exc:
            raise CliError(str(exc)) from None
        except JobBusyError:
            print(f"job {job_id} is running in another process; following it", file=sys.stderr)
            while True:
                job = store.get_job(job_id)
                bar.update(job["episodes_done"], job["episodes_failed"])
                if job["status"] in TERMINAL:
                    break
                time.sleep(0.5)
            job["ran"] = 0
    finally:
        bar.close()
        runner.close()
    job["nodes"] = dict(runner.episodes_per_node)
    job["store_problem"] = runner.problem if job["status"] != "done" else None
    return job


def errors_command(args: argparse.Namespace, job_id: int) -> str:
    """The command that prints a job's failed episodes with their tracebacks (with this run's --db, if given)."""
    db = f" --db {shlex.quote(str(args.db))}" if args.db is not None else ""
    return f"lanechange jobs show {job_id} --errors{db}"


def exit_code(args: argparse.Namespace, job: dict[str, Any]) -> int:
    """0 iff the job is done with no raised episode; else 1, the last line (stderr with --json, whose stdout is
    the one JSON object) naming the command that shows the errors (issue 18 item 5)."""
    if job["status"] == "done" and not job["episodes_failed"]:
        return 0
    if job["episodes_failed"]:
        n = job["episodes_failed"]
        print(
            f"{n} episode{'s' if n != 1 else ''} raised: `{errors_command(args, job['id'])}` shows the errors",
            file=sys.stderr if args.json else sys.stdout,
        )
    return 1


def raise_store_problem(store: Any, job: dict[str, Any]) -> None:
    """After the result is printed: StoreFailure (one line, exit 1) when the run ended because the store refused a
    write, saying what is stored and that re-running resumes (issue 19, D3)."""
    problem = job.get("store_problem")
    if problem is None:
        return
    status = store.status(job["id"])
    left = "re-run the same command to resume it" if status != "running" else "the next run re-queues it"
    raise StoreFailure(
        f"{problem}; job {job['id']} is {status} with {store.count_episodes(job['id'])}/{job['total']} episodes "
        f"stored; {left}"
    )


def result_object(store: Any, job: dict[str, Any]) -> dict[str, Any]:
    """The --json object: job_id, status, episodes (rows stored), failed, ran, total, nodes (episodes this run
    finished per node: Ray node ids, or the host name) and the cells' aggregates."""
    from lanechange.jobs.aggregate import aggregate_job, cell_summary
    from lanechange.jobs.provenance import code_fields

    return {
        "job_id": job["id"],
        **code_fields(job),
        "status": job["status"],
        "episodes": store.count_episodes(job["id"]),
        "failed": job["episodes_failed"],
        "ran": job.get("ran", 0),
        "total": job["total"],
        "error": job["error"],
        "nodes": job.get("nodes", {}),
        "cells": [cell_summary(c) for c in aggregate_job(store, job["id"])],
    }


def print_result(args: argparse.Namespace, store: Any, job: dict[str, Any]) -> int:
    """Print the job's outcome (JSON or a table); the exit code of `exit_code`."""
    obj = result_object(store, job)
    if args.json:
        print(json.dumps(obj))
    else:
        from lanechange.jobs.aggregate import aggregate_job
        from lanechange.jobs.provenance import code_label
        from lanechange.jobs.report import summary_table

        print(summary_table(aggregate_job(store, job["id"])))
        tail = f", {obj['failed']} raised" if obj["failed"] else ""
        print(f"job {job['id']}: {job['status']} ({obj['episodes']}/{obj['total']} episodes{tail}), {code_label(job)}")
        if job["error"]:
            print(f"  {job['error']}")
    return exit_code(args, job)


def run(args: argparse.Namespace) -> int:
    """Submit (or resume) the sweep's job and run it to the end."""
    spec = spec_from_args(args)
    store = open_store(args)
    runner = make_runner(args, store)
    job_id = submit(args, runner, spec)
    job = run_to_end(args, store, runner, job_id)
    code = print_result(args, store, job)
    raise_store_problem(store, job)
    return code
