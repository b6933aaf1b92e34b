"""`lanechange bench sim|phases|plan|jobs|compile|compare`: the project's benchmarks (simulator: issue 2 item 8; the
rollout step by phase: issue 20 item 2; planners; job runner and cost per episode: issue 20 item 3; numba
compilation: issue 20 item 1; this code against earlier commits, the trees taking turns: issue 31 item 4).

`sim` measures the simulator (bench/sim.py); `phases`, `plan`, `jobs`, `compile` and `compare` run bench/phases.py,
bench/plan.py, bench/jobs.py, bench/compile.py and bench/compare.py when those modules are installed.  With --json
each prints one JSON object.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from lanechange.cli.main import CliError

WHICH = ("sim", "phases", "plan", "jobs", "compile", "compare")
COMPARE_ONLY = ("against", "what", "rounds", "trees")
"""The flags of `bench compare` alone."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register `bench` (issue 2 item 8)."""
    p = sub.add_parser(
        "bench", help="run a benchmark: sim, phases, plan, jobs, compile or compare", description=__doc__
    )
    p.add_argument("which", metavar="{sim,phases,plan,jobs,compile,compare}", help="which benchmark")
    p.add_argument("--json", action="store_true", help="print only the JSON object")
    p.add_argument("--peer", metavar="PYTHON", help="sim: also run bench/peer_highway_env.py with PYTHON")
    p.add_argument("--quick", action="store_true", help="sim, phases: short measurement (a smoke test, noisy numbers)")
    p.add_argument(
        "--seeds", type=int, default=None, help="plan, compare: initial scenes (compare: and episodes) a round"
    )
    p.add_argument("--against", default=None, help="compare: comma-separated commits to compare this code with")
    p.add_argument(
        "--what", default=None, help="compare: comma-separated rollout, decisions, cost, compile (default: all)"
    )
    p.add_argument("--rounds", type=int, default=None, help="compare: rounds (rollout: pools of 40 scenes), default 3")
    p.add_argument("--trees", default=None, help="compare: folder for the commits' copies (kept and reused)")
    p.add_argument("--episodes", type=int, default=None, help="jobs: episodes per throughput run")
    p.add_argument(
        "--groups", default=None, help="compile: comma-separated warm-up groups to time (default: all, e.g. simulator)"
    )
    p.add_argument("--sweep-episodes", dest="sweep_episodes", type=int, default=None, help="jobs: memory-run episodes")
    p.add_argument(
        "--planner-episodes",
        dest="planner_episodes",
        type=int,
        default=None,
        help="jobs: episodes per paper planner for the core-seconds per episode (default 20; 0: skip)",
    )

    def error(message: str) -> None:
        print(f"lanechange bench: error: {message}", file=sys.stderr)
        raise SystemExit(2)

    p.error = error  # type: ignore[method-assign]
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Entry point of `lanechange bench` (issue 2 item 8)."""
    if args.which not in WHICH:
        raise CliError(f"unknown benchmark {args.which!r} (choose from {', '.join(WHICH)})")
    if args.peer is not None and args.which != "sim":
        raise CliError("--peer applies to `bench sim` only")
    if args.groups is not None and args.which != "compile":
        raise CliError("--groups applies to `bench compile` only")
    for flag in COMPARE_ONLY:
        if getattr(args, flag, None) is not None and args.which != "compare":
            raise CliError(f"--{flag} applies to `bench compare` only")
    name = f"lanechange.bench.{args.which}"
    try:
        mod = importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name != name:
            raise
        raise CliError(f"the {args.which} benchmark ({name}) is not installed in this checkout") from None
    return int(mod.run(args) or 0)
