"""`lanechange jobs list|show|cancel|resume|delete`: inspect and control the job store."""

from __future__ import annotations

import argparse
import datetime as dt
import json
from typing import Any

from lanechange.cli.main import CliError
from lanechange.cli.sweep import (
    add_runner_args,
    add_store_arg,
    make_runner,
    open_store,
    print_result,
    raise_store_problem,
    run_to_end,
)


def add_parser(sub: Any) -> None:
    """Register `jobs` and its verbs."""
    p = sub.add_parser("jobs", help="list, show, cancel, resume or delete stored jobs")
    verbs = p.add_subparsers(dest="verb", required=True)

    q = verbs.add_parser("list", help="jobs, newest first")
    add_store_arg(q)
    q.add_argument("--status", default=None, choices=("queued", "running", "done", "failed", "cancelled"))
    q.add_argument("--limit", type=int, default=50)
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=run_list)

    q = verbs.add_parser("show", help="a job: spec, status, progress, cell aggregates, errors")
    q.add_argument("job_id", type=int)
    add_store_arg(q)
    q.add_argument("--json", action="store_true")
    q.add_argument("--errors", action="store_true", help="print the tracebacks of failed episodes")
    q.set_defaults(func=run_show)

    q = verbs.add_parser("cancel", help="cancel a queued or running job (its runner stops within seconds)")
    q.add_argument("job_id", type=int)
    add_store_arg(q)
    q.set_defaults(func=run_cancel)

    q = verbs.add_parser("resume", help="run an interrupted, cancelled or failed job's missing episodes")
    q.add_argument("job_id", type=int, nargs="?", help="default: every interrupted or queued job")
    q.add_argument("--retry-failed", action="store_true", help="also re-run episodes that raised")
    add_runner_args(q)
    q.set_defaults(func=run_resume)

    q = verbs.add_parser("delete", help="delete a job and its episodes")
    q.add_argument("job_id", type=int)
    add_store_arg(q)
    q.set_defaults(func=run_delete)


def _when(t: float | None) -> str:
    return "" if t is None else dt.datetime.fromtimestamp(t).strftime("%Y-%m-%d %H:%M:%S")


def _get(store: Any, job_id: int) -> dict[str, Any]:
    job = store.get_job(job_id)
    if job is None:
        raise CliError(f"no job {job_id} in {store.path}")
    return job


def run_list(args: argparse.Namespace) -> int:
    """Print the jobs table."""
    store = open_store(args)
    jobs = store.list_jobs(status=args.status, limit=args.limit)
    if args.json:
        print(json.dumps(jobs))
        return 0
    print(f"{'id':>5}  {'study':<22} {'status':<9} {'progress':>17}  {'created':<19}  error")
    for j in jobs:
        prog = f"{j['episodes_done'] + j['episodes_failed']}/{j['total']}"
        print(
            f"{j['id']:>5}  {j['study']:<22} {j['status']:<9} {prog:>11} {100 * j['progress']:4.0f}%  "
            f"{_when(j['created_at']):<19}  {j['error'] or ''}"
        )
    return 0


def run_show(args: argparse.Namespace) -> int:
    """Print one job with its cells."""
    from lanechange.jobs.aggregate import aggregate_job, cell_summary
    from lanechange.jobs.provenance import code_fields, code_label
    from lanechange.jobs.report import summary_table

    store = open_store(args)
    job = _get(store, args.job_id)
    cells = aggregate_job(store, job["id"])
    errors = store.errors(job["id"], limit=None if args.errors else 5)
    if args.json:
        print(json.dumps(job | code_fields(job) | {"cells": [cell_summary(c) for c in cells], "errors": errors}))
        return 0
    print(
        f"job {job['id']}: {job['study']}, {job['status']}, {job['episodes_done']}/{job['total']} episodes stored"
        + (f", {job['episodes_failed']} raised" if job["episodes_failed"] else "")
    )
    print(f"  spec: {json.dumps(job['spec'], sort_keys=True)}")
    print(
        f"  created {_when(job['created_at'])}, started {_when(job['started_at'])}, "
        f"finished {_when(job['finished_at'])}, runs {job['runs']}, backend {job['backend'] or '-'}"
    )
    print(f"  code: {code_label(job)}")
    if job["error"]:
        print(f"  error: {job['error']}")
    print(summary_table(cells))
    for e in errors:
        print(f"cell {e['cell']} episode {e['episode']} (seed {e['seed']}): {e['error']}")
        if args.errors:
            print(e["traceback"])
    return 0


def run_cancel(args: argparse.Namespace) -> int:
    """Cancel a job."""
    store = open_store(args)
    job = _get(store, args.job_id)
    if not store.request_cancel(job["id"]):
        raise CliError(f"job {job['id']} is {job['status']}; only queued or running jobs can be cancelled")
    print(f"job {job['id']}: cancelled")
    return 0


def run_resume(args: argparse.Namespace) -> int:
    """Run the job(s) to the end in this process."""
    store = open_store(args)
    if args.job_id is not None:
        job = _get(store, args.job_id)
        if job["status"] == "done" and not (args.retry_failed and job["episodes_failed"]):
            raise CliError(f"job {job['id']} is already done")
        ids = [job["id"]]
    else:
        store.requeue_interrupted()
        ids = [j["id"] for j in reversed(store.list_jobs(status="queued"))]
        if not ids:
            print("nothing to resume")
            return 0
    code = 0
    for job_id in ids:
        if args.retry_failed:
            store.requeue(job_id, retry_failed=True)
        runner = make_runner(args, store)
        job = run_to_end(args, store, runner, job_id)
        code = max(code, print_result(args, store, job))
        raise_store_problem(store, job)  # the store refuses writes: the jobs after this one would fail too
    return code


def run_delete(args: argparse.Namespace) -> int:
    """Delete a job (not while it runs)."""
    store = open_store(args)
    job = _get(store, args.job_id)
    if store.is_live(job):
        raise CliError(f"job {job['id']} is running; cancel it first")
    store.delete_job(job["id"])
    print(f"job {job['id']}: deleted")
    return 0
