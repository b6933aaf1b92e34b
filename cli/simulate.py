"""`lanechange simulate`: fixed-policy episodes of the simulator with the independent safety counters (issue 2 item 7).

Episode k uses seed S + k: its scene stream builds the initial scene (SPEC §4), its world stream drives the episode
(core.rng.EpisodeStreams), and core.rollout.run_policy_episode runs it compiled, counting crashes with an
independent geometric overlap check of every pair of cars after every step and lateral reversals mid-change.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from lanechange.cli.errors import check_flags
from lanechange.cli.main import CliError
from lanechange.core import params as P
from lanechange.core.rng import EpisodeStreams
from lanechange.core.rollout import (
    N_REC,
    POLICIES,
    R_CRASH,
    R_DIST,
    R_MINV,
    R_NHARD,
    R_RETURN,
    R_REVERSAL,
    R_STEPS,
    R_SUCCESS,
    R_TERM,
    R_UNSAFE,
    run_policy_episode,
)
from lanechange.core.scene import initial_state
from lanechange.core.settings import ModelSettings


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register `simulate` (issue 2 item 7)."""
    p = sub.add_parser(
        "simulate",
        help="run fixed-policy episodes and report success, safety and crash counts",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--policy", required=True, metavar="heuristic|keep-lane", help="the ego's policy")
    p.add_argument("--rho", type=float, required=True, metavar="R", help="behaviour correlation in [0, 1] (SPEC §3)")
    p.add_argument("--expansion", type=float, default=1.0, metavar="F", help="domain expansion factor > 0")
    p.add_argument("--lam", type=float, default=1.0, metavar="L", help="unsafe-event penalty λ of the reward")
    p.add_argument("--terminate-unsafe", action="store_true", help="end episodes at a hard brake or too-slow car")
    p.add_argument("--episodes", type=int, required=True, metavar="N", help="number of episodes (>= 1)")
    p.add_argument("--seed", type=int, required=True, metavar="S", help="episode k uses seed S + k")
    p.add_argument("--json", action="store_true", help="print one JSON object, no progress bar")
    p.set_defaults(func=run)


def settings_from(args: argparse.Namespace) -> ModelSettings:
    """Validate the arguments (one-line CliError on a bad value) and build the settings (SPEC §1–5, issue 2 item 7)."""
    if args.policy not in POLICIES:
        raise CliError(f"unknown policy {args.policy!r} (choose from {', '.join(POLICIES)})")
    check_flags(args, ("rho", "expansion", "lam", "seed"))  # the one range definition (core.bounds)
    if args.episodes < 1:
        raise CliError(f"--episodes must be >= 1, got {args.episodes}")
    return ModelSettings(rho=args.rho, expansion=args.expansion, lam=args.lam, terminate_unsafe=args.terminate_unsafe)


def simulate(settings: ModelSettings, policy: str, episodes: int, seed: int, progress: bool = False) -> dict[str, Any]:
    """Run the episodes and aggregate them into the `simulate` JSON object (issue 2 item 7)."""
    pv = settings.vector()
    code = POLICIES[policy]
    recs = np.empty((episodes, N_REC))
    t0 = time.perf_counter()
    rows = range(episodes)
    if progress:
        from tqdm import tqdm

        rows = tqdm(rows, desc=f"simulate {policy} rho={settings.rho:g}", unit="ep", file=sys.stderr)
    for k in rows:
        streams = EpisodeStreams.from_seed(seed + k)
        st = initial_state(settings, streams.scene)
        run_policy_episode(st.data, st.meta, pv, streams.world, code, recs[k])
    seconds = time.perf_counter() - t0
    km = recs[:, R_DIST].sum() / 1000.0
    # The paper's hard brakes per km: the mean of the episodes' rates 1000 * brakes / distance (0 for no distance).
    dist = recs[:, R_DIST]
    rates = np.where(dist > 0, 1000.0 * recs[:, R_NHARD] / np.where(dist > 0, dist, 1.0), 0.0)
    terms = {name: int(np.sum(recs[:, R_TERM] == code_)) for code_, name in enumerate(P.TERMINAL_NAMES) if name}
    return {
        "episodes": episodes,
        "success_fraction": float(recs[:, R_SUCCESS].mean()),
        "unsafe_fraction": float(recs[:, R_UNSAFE].mean()),
        "hard_brakes_per_km": float(rates.mean()),
        "hard_brakes_per_km_total": float(recs[:, R_NHARD].sum() / km) if km > 0 else 0.0,
        "mean_steps": float(recs[:, R_STEPS].mean()),
        "crashes": int(recs[:, R_CRASH].sum()),
        "lane_change_reversals": int(recs[:, R_REVERSAL].sum()),
        "seconds": seconds,
        "policy": policy,
        "rho": settings.rho,
        "expansion": settings.expansion,
        "lam": settings.lam,
        "terminate_unsafe": settings.terminate_unsafe,
        "seed": seed,
        "terminals": terms,
        "mean_distance": float(recs[:, R_DIST].mean()),
        "mean_return": float(recs[:, R_RETURN].mean()),
        "min_speed": float(recs[:, R_MINV].min()),
    }


def run(args: argparse.Namespace) -> int:
    """Entry point of `lanechange simulate` (issue 2 item 7)."""
    from lanechange.core.episode import warm_group
    from lanechange.core.warmup import ensure, groups_for

    settings = settings_from(args)
    ensure(groups_for(None), "lanechange simulate", warm_group)  # one line and a bar on stderr when the cache is cold
    res = simulate(settings, args.policy, args.episodes, args.seed, progress=not args.json)
    if args.json:
        print(json.dumps(res))
        return 0
    print(
        f"{res['episodes']} episodes, policy {res['policy']}, rho {res['rho']:g}, expansion {res['expansion']:g}, "
        f"seeds {args.seed}..{args.seed + args.episodes - 1}\n"
        f"  success {res['success_fraction']:.3f}, unsafe {res['unsafe_fraction']:.3f}, "
        f"hard brakes/km {res['hard_brakes_per_km']:.3f} (mean of episodes; total ratio "
        f"{res['hard_brakes_per_km_total']:.3f}), mean steps {res['mean_steps']:.1f}\n"
        f"  terminals {res['terminals']}\n"
        f"  crashes {res['crashes']}, lane-change reversals {res['lane_change_reversals']}, "
        f"{res['seconds']:.2f} s"
    )
    return 0
