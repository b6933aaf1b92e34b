"""`lanechange evaluate`: run Gymnasium policies (``obs, info -> action``) through the job queue on the paper's seeds.

Each ``--policy package.module:callable`` is one planner of a custom grid (its cell name ``policy:package.module:
callable``, jobs.policy); episode k of every cell uses seed ``seed + k``, the seeds every planner's sweep uses, so
the stored per-episode records, the aggregates, ``lanechange report`` plots and tables put the policy beside the six
planners (``lanechange report --job SWEEP --job EVAL``).  The paper's planners are policies too
(``lanechange.core.gym_policies:pomcpow`` ...; ``--iterations``/``--depth`` set their budget).  Re-running the same
command resumes the same job.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from lanechange.cli.main import CliError
from lanechange.cli.sweep import add_runner_args, exit_code, make_runner, open_store, result_object, run_to_end, submit

METRICS = (  # (label, CellStats value, CellStats standard error or radius)
    ("success", "success_fraction", "success_fraction_se"),
    ("unsafe", "unsafe_fraction", "unsafe_fraction_se"),
    ("brk/km", "hard_brakes_per_km", "hard_brakes_per_km_se"),
    ("safe&succ", "safe_success_fraction", "hoeffding_68"),
)


def add_parser(sub: Any) -> None:
    """Register `evaluate`."""
    p = sub.add_parser(
        "evaluate",
        help="run Gymnasium policies (obs, info -> action) on the job queue like a sweep",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--policy",
        action="append",
        required=True,
        metavar="MODULE:CALLABLE",
        help="a policy obs, info -> action (repeatable); e.g. lanechange.core.gym_policies:heuristic",
    )
    p.add_argument("--lams", default="1", help="comma-separated λ values (default 1)")
    p.add_argument("--rhos", default="0,0.75,1", help="comma-separated world ρ values (default 0,0.75,1)")
    p.add_argument("--expansions", default=None, help="comma-separated world expansion factors f (default 1)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per cell (default 100)")
    p.add_argument("--seed", type=int, default=None, help="base seed: episode k uses seed + k (default 0)")
    p.add_argument("--iterations", type=int, default=None, help="search budget of planner policies (default 1000)")
    p.add_argument("--depth", type=int, default=None, help="search depth of planner policies (default 40)")
    p.add_argument("--out", default=None, help="also write the report (plots, cells.csv/json, summary.md) here")
    add_runner_args(p)
    p.set_defaults(func=run)


def spec_from_args(args: argparse.Namespace) -> Any:
    """Check each policy loads (one-line CliError otherwise) and validate the grid (naming the bad field)."""
    from pydantic import ValidationError

    from lanechange.jobs.policy import PolicyError, load_policy, policy_name
    from lanechange.jobs.spec import parse_spec, spec_error_message

    names = []
    for ref in args.policy:
        try:
            load_policy(ref)
        except PolicyError as exc:
            raise CliError(f"--policy: {exc}") from None
        names.append(policy_name(ref))
    data = {
        "study": "custom",
        "planners": names,
        "lams": args.lams,
        "rhos": args.rhos,
        "expansions": args.expansions,
        "episodes": args.episodes,
        "seed": args.seed,
        "iterations": args.iterations,
        "depth": args.depth,
    }
    try:
        return parse_spec({k: v for k, v in data.items() if v is not None}, context={"allow_policies": True})
    except ValidationError as exc:
        raise CliError(spec_error_message(exc)) from None


def table(cells: list[Any]) -> str:
    """The fidelity-style table: one row per cell and metric, value ± standard error (± Hoeffding for safe&succ)."""
    head = f"{'policy':<40} {'λ':>4} {'ρ':>5} {'f':>4} {'metric':<10} {'n':>5} {'value':>7} {'± se':>6}"
    lines = [head, "-" * len(head)]
    for c in cells:
        for label, key, err in METRICS:
            value, se = getattr(c, key), getattr(c, err)
            shown = "–" if value is None else f"{value:.3f}"
            shown_se = "–" if se is None else f"{se:.3f}"
            lines.append(
                f"{c.planner.removeprefix('policy:'):<40} {c.lam:>4g} {c.rho_sim:>5g} {c.expansion:>4g} "
                f"{label:<10} {c.n:>5} {shown:>7} {shown_se:>6}"
            )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Submit (or resume) the evaluation job, run it to the end, print the table (or --json) and the report."""
    from lanechange.jobs.aggregate import aggregate_job

    spec = spec_from_args(args)
    if args.out is not None:
        from lanechange.extras import require

        require("plots", "evaluate --out (the report's figures)")  # before the run, not after it
    store = open_store(args)
    runner = make_runner(args, store)
    job_id = submit(args, runner, spec)
    job = run_to_end(args, store, runner, job_id, label="evaluate")
    obj = result_object(store, job)
    if args.out is not None:
        from lanechange.jobs.report import write_report

        try:
            obj["report"] = write_report(store, [job_id], args.out)
        except OSError as exc:
            raise CliError(f"cannot write the report: {exc}") from None
    if args.json:
        print(json.dumps(obj))
    else:
        print(table(aggregate_job(store, job_id)))
        tail = f", {obj['failed']} raised" if obj["failed"] else ""
        print(f"job {job_id}: {job['status']} ({obj['episodes']}/{obj['total']} episodes{tail})")
        if job["error"]:
            print(f"  {job['error']}", file=sys.stderr)
        if args.out is not None:
            print(f"report: {obj['report']['summary']}")
    return exit_code(args, job)
