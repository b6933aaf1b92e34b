"""`lanechange episode`: run one closed-loop episode of a planner and print its SPEC §8 record."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from lanechange.cli.search_flags import add_unvisited_arg
from lanechange.core.bounds import UNVISITED_INF


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("episode", help="run one closed-loop planning episode")
    p.add_argument("--planner", default="pomcpow", help="planner name (see GET /api/planners)")
    p.add_argument("--lam", type=float, default=1.0, help="safety weight λ (>= 0)")
    p.add_argument("--rho", type=float, default=0.0, help="world parameter correlation ρ in [0, 1]")
    p.add_argument("--plan-rho", type=float, default=None, help="ρ the planner assumes (default: --rho)")
    p.add_argument("--expansion", type=float, default=1.0, help="world domain expansion factor f > 0")
    p.add_argument("--plan-expansion", type=float, default=1.0, help="planner's domain expansion factor")
    p.add_argument("--terminate-unsafe", action="store_true", help="end on a hard brake or a too-slow car")
    p.add_argument("--iterations", type=int, default=1000, help="search iterations per decision")
    p.add_argument("--depth", type=int, default=40, help="search depth (tree plus rollout)")
    p.add_argument("--seed", type=int, default=0)
    add_unvisited_arg(p, UNVISITED_INF)
    p.add_argument("--json", action="store_true", help="print the record as one JSON object")
    p.set_defaults(func=run)


def validate(args: argparse.Namespace) -> None:
    """One-line errors for bad episode values (exit code 2): the planner and every bounded field the command has
    (the one range definition, core.bounds)."""
    from lanechange.cli.errors import check_flags, flag_error
    from lanechange.core.bounds import EPISODE_BOUNDS, ConfigError, check_planner

    try:
        check_planner(args.planner)
    except ConfigError as exc:
        raise flag_error(exc) from None
    check_flags(args, tuple(EPISODE_BOUNDS))


def viewed_config(args: argparse.Namespace) -> Any:
    """The EpisodeConfig of a command that shows its episode (`record`, `figure`): its planner, λ, ρ, seed and search
    budget, with the tree and its rollouts kept for the views."""
    from lanechange.core.episode import EpisodeConfig

    return EpisodeConfig(
        planner=args.planner,
        lam=args.lam,
        rho=args.rho,
        seed=args.seed,
        iterations=args.iterations,
        depth=args.depth,
        collect_tree=True,
        collect_rollouts=True,
    )


def run(args: argparse.Namespace) -> int:
    validate(args)
    from lanechange.core.episode import Episode, EpisodeConfig

    cfg = EpisodeConfig(
        planner=args.planner,
        lam=args.lam,
        rho=args.rho,
        plan_rho=args.plan_rho,
        expansion=args.expansion,
        plan_expansion=args.plan_expansion,
        terminate_unsafe=args.terminate_unsafe,
        seed=args.seed,
        iterations=args.iterations,
        depth=args.depth,
        unvisited=args.unvisited,
    )
    ep = Episode(cfg)
    if args.json:
        rec = ep.run()
        print(json.dumps(rec))
        return 0
    from tqdm import tqdm

    with tqdm(total=ep.world.settings.max_steps, desc=f"{args.planner} seed {args.seed}", unit="step") as bar:
        while not ep.done:
            r = ep.step()
            bar.update(1)
            bar.set_postfix(action=r.to_dict()["action_name"], plan_ms=f"{r.plan_ms:.0f}")
    rec = ep.record()
    for k, v in rec.items():
        print(f"{k:>15}: {v}", file=sys.stdout)
    return 0
