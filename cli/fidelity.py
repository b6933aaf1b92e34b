"""`lanechange fidelity`: run the cells of a set of published points on the job queue and compare each with them.

The points are the paper's Scenario 2 (`--points scenario2`, the default, or its λ ∈ {1, 4} part, `quick`) or any
reference file (`--reference FILE`, JSON or CSV, one row per point: jobs.reference).  Per point and metric it prints
this project's value, the reference's, both standard errors, for hard brakes per km our bootstrap interval, z =
difference / combined standard error and a verdict (|z| <= 3; for hard brakes per km, a heavy-tailed mean, z uses
the bootstrap's side that faces the paper, floored at the paper's spread at our n: jobs.fidelity), then the
overall verdict.  `--episodes-for PLANNER:N` runs N episodes on that planner's points (in jobs of their own,
jobs.reference.job_specs).  Exit code 0 when every point passes, 1 when any fails, 2 on bad input (a bad reference
file or --episodes-for: one line naming the row and the field).  Re-running resumes: finished episodes are kept in
the job store, and a point set or file reuses the jobs of any other that shares its cells.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from lanechange.cli.errors import CliError
from lanechange.cli.search_flags import add_unvisited_arg
from lanechange.cli.sweep import add_runner_args, make_runner, open_store, run_to_end, submit


def add_parser(sub: Any) -> None:
    """Register `fidelity`."""
    from lanechange.jobs.fidelity import DEFAULT_EPISODES, DEFAULT_SEED
    from lanechange.jobs.reference import POINT_SETS

    p = sub.add_parser("fidelity", help="check the planners against the paper's numbers", description=__doc__)
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--points",
        default=None,
        choices=tuple(POINT_SETS),
        help="the packaged paper points: scenario2, λ in {0.5, 1, 2, 4, 8}; quick, λ in {1, 4} (all six planners, "
        "ρ = 1; default scenario2)",
    )
    src.add_argument(
        "--reference",
        metavar="FILE",
        default=None,
        help="a reference file instead (.json or .csv, one row per point: planner, lam, rho, [plan_rho, expansion, "
        "terminate_unsafe,] metric, value, se and/or n)",
    )
    p.add_argument(
        "--episodes", type=int, default=DEFAULT_EPISODES, help=f"episodes per point (default {DEFAULT_EPISODES})"
    )
    p.add_argument(
        "--episodes-for",
        metavar="PLANNER:N",
        action="append",
        default=[],
        help="N episodes per point for PLANNER instead (repeatable, or comma-separated: omniscient:1500,"
        "naive-mdp:1500); its points get their own jobs, the other planners' jobs stay those of --episodes",
    )
    p.add_argument("--iterations", type=int, default=1000, help="search iterations per decision (default 1000)")
    p.add_argument("--depth", type=int, default=40, help="search depth (default 40)")
    p.add_argument(
        "--seed", type=int, default=DEFAULT_SEED, help=f"base seed: episode k uses seed + k (default {DEFAULT_SEED})"
    )
    add_unvisited_arg(p, None)
    add_runner_args(p)
    p.set_defaults(func=run)


DEFAULT_POINTS = "scenario2"


def load_points(args: argparse.Namespace) -> Any:
    """The Reference of --reference FILE or --points NAME (CliError, one line, for a bad file)."""
    from lanechange.jobs.reference import ReferenceError, point_set, read_reference

    if args.reference is None:
        return point_set(args.points or DEFAULT_POINTS)
    try:
        return read_reference(args.reference)
    except ReferenceError as exc:
        raise CliError(f"--reference: {exc}") from None


def job_label(spec: Any) -> str:
    """The progress bar's name of a point job: its λ, and ρ / ρ_plan / f where they leave Scenario 2's."""
    label = f"λ = {spec.lams[0]:g}"
    if spec.rhos != [1.0] or spec.plan_rhos is not None or spec.expansions != [1.0]:
        plan = spec.rhos if spec.plan_rhos is None else spec.plan_rhos
        label += f", ρ = {spec.rhos[0]:g}, ρ_plan = {plan[0]:g}, f = {spec.expansions[0]:g}"
    return label


def run(args: argparse.Namespace) -> int:
    """Run (or resume) one job per (λ, ρ, ρ_plan, f) of the points, then print the comparison."""
    from pydantic import ValidationError

    from lanechange.jobs.aggregate import aggregate_job
    from lanechange.jobs.fidelity import compare, format_table, verdict
    from lanechange.jobs.provenance import OtherCodeError, check_same_code, code_fields, code_label
    from lanechange.jobs.reference import job_specs, measures, parse_episodes_for
    from lanechange.jobs.spec import spec_error_message

    reference = load_points(args)
    try:
        episodes_for = parse_episodes_for(args.episodes_for, reference)
    except ValueError as exc:
        raise CliError(f"--episodes-for: {exc}") from None
    try:
        specs = job_specs(
            reference,
            episodes=args.episodes,
            iterations=args.iterations,
            depth=args.depth,
            seed=args.seed,
            unvisited=args.unvisited,
            episodes_for=episodes_for,
        )
    except ValidationError as exc:
        raise CliError(spec_error_message(exc)) from None
    store = open_store(args)
    # A cell already measured is read back, never run again; every job to reuse or resume is checked for its code
    # before anything runs, so a refusal never comes after part of the points ran.
    found = {spec.spec_hash(): store.find_done(spec.spec_hash()) for spec in specs}
    for spec in specs:
        job = found[spec.spec_hash()] or store.find_unfinished(spec.spec_hash())
        try:
            if job is not None:
                check_same_code(job, allow=args.allow_other_code)
        except OtherCodeError as exc:
            raise CliError(str(exc)) from None
    jobs = []
    for spec in specs:
        done = found[spec.spec_hash()]
        if done is not None:
            jobs.append(done)
            continue
        runner = make_runner(args, store)
        job_id = submit(args, runner, spec)
        jobs.append(run_to_end(args, store, runner, job_id, job_label(spec)))
    # A planner with its own N is read from its own job only (the job of --episodes may hold it too).
    cells = [
        cell
        for spec, job in zip(specs, jobs, strict=True)
        for cell in aggregate_job(store, job["id"])
        if measures(spec, cell.planner, episodes=args.episodes, episodes_for=episodes_for)
    ]
    rows = compare(cells, reference)
    overall = verdict(rows)
    incomplete = [job["id"] for job in jobs if job["status"] != "done"]
    if args.json:
        out = {
            "points": None if args.reference else args.points or DEFAULT_POINTS,
            "reference": args.reference,
            "source": reference.source,
            "episodes": args.episodes,
            "episodes_for": episodes_for,
            "iterations": args.iterations,
            "depth": args.depth,
            "seed": args.seed,
            "unvisited": specs[0].unvisited,
            "jobs": [job["id"] for job in jobs],
            "code": {str(job["id"]): code_fields(job) for job in jobs},
            "incomplete_jobs": incomplete,
            "rows": [r.to_dict() for r in rows],
            **overall,
        }
        print(json.dumps(out))
    else:
        print(format_table(rows))
        word = "PASS" if overall["passed"] else "FAIL"
        good = overall["n_points"] - overall["n_failed"]
        print(f"fidelity {reference.name}: {word} ({good}/{overall['n_points']} points pass)")
        for label in dict.fromkeys(code_label(job) for job in jobs):
            print(f"code: {label} (jobs {', '.join(str(j['id']) for j in jobs if code_label(j) == label)})")
        if incomplete:
            print(f"jobs not finished: {', '.join(map(str, incomplete))} (re-run to resume)")
    return 0 if overall["passed"] and not incomplete else 1
