"""`lanechange fidelity`: run a named set of the paper's points on the job queue and compare each with the paper.

Per point (planner, λ, ρ = 1) and metric (success, hard brakes per km as the mean of per-episode rates) it prints
this project's value, the paper's, both standard errors, z = difference / combined standard error and a verdict
(|z| <= 3), then the overall verdict.  Exit code 0 when every point passes, 1 when any fails, 2 on bad input.
Re-running resumes: finished episodes are kept in the job store, and `--points scenario2` reuses what `quick` ran.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from lanechange.cli.errors import CliError
from lanechange.cli.sweep import add_runner_args, make_runner, open_store, run_to_end


def add_parser(sub: Any) -> None:
    """Register `fidelity`."""
    from lanechange.jobs.fidelity import DEFAULT_EPISODES, DEFAULT_SEED, POINT_SETS

    p = sub.add_parser("fidelity", help="check the planners against the paper's numbers", description=__doc__)
    p.add_argument(
        "--points",
        default="scenario2",
        choices=tuple(POINT_SETS),
        help="scenario2: λ in {0.5, 1, 2, 4, 8}; quick: λ in {1, 4} (all six planners, ρ = 1; default scenario2)",
    )
    p.add_argument(
        "--episodes", type=int, default=DEFAULT_EPISODES, help=f"episodes per point (default {DEFAULT_EPISODES})"
    )
    p.add_argument("--iterations", type=int, default=1000, help="search iterations per decision (default 1000)")
    p.add_argument("--depth", type=int, default=40, help="search depth (default 40)")
    p.add_argument(
        "--seed", type=int, default=DEFAULT_SEED, help=f"base seed: episode k uses seed + k (default {DEFAULT_SEED})"
    )
    add_runner_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run (or resume) one job per λ of the point set, then print the comparison."""
    from pydantic import ValidationError

    from lanechange.jobs.aggregate import aggregate_job
    from lanechange.jobs.fidelity import compare_cell, format_table, point_specs, verdict
    from lanechange.jobs.spec import spec_error_message

    try:
        specs = point_specs(
            args.points, episodes=args.episodes, iterations=args.iterations, depth=args.depth, seed=args.seed
        )
    except ValidationError as exc:
        raise CliError(spec_error_message(exc)) from None
    store = open_store(args)
    jobs = []
    for spec in specs:
        done = store.find_done(spec.spec_hash())  # a point already measured is read back, never run again
        if done is not None:
            jobs.append(done)
            continue
        runner = make_runner(args, store)
        job_id = runner.submit(spec)
        jobs.append(run_to_end(args, store, runner, job_id, f"λ = {spec.lams[0]:g}"))
    rows = [row for job in jobs for cell in aggregate_job(store, job["id"]) for row in compare_cell(cell)]
    overall = verdict(rows)
    incomplete = [job["id"] for job in jobs if job["status"] != "done"]
    if args.json:
        out = {
            "points": args.points,
            "episodes": args.episodes,
            "iterations": args.iterations,
            "depth": args.depth,
            "seed": args.seed,
            "jobs": [job["id"] for job in jobs],
            "incomplete_jobs": incomplete,
            "rows": [r.to_dict() for r in rows],
            **overall,
        }
        print(json.dumps(out))
    else:
        print(format_table(rows))
        word = "PASS" if overall["passed"] else "FAIL"
        good = overall["n_points"] - overall["n_failed"]
        print(f"fidelity {args.points}: {word} ({good}/{overall['n_points']} points pass)")
        if incomplete:
            print(f"jobs not finished: {', '.join(map(str, incomplete))} (re-run to resume)")
    return 0 if overall["passed"] and not incomplete else 1
