"""`lanechange figure scene|timeseries|result`: print figures (SVG and PNG at 300 dpi) in the paper's look (issue 29
item 4): a step's scene as the inspector draws it, an episode's time-series, or a job's result plots."""

from __future__ import annotations

import argparse
import json
from typing import Any

from lanechange.cli.errors import CliError
from lanechange.cli.sweep import add_store_arg, open_store

KINDS = ("scene", "timeseries", "result")
DEFAULT_RANGE_M = 260.0
MIN_RANGE_M, MAX_RANGE_M = 20.0, 2000.0


def add_parser(sub: Any) -> None:
    """Register `figure`."""
    p = sub.add_parser(
        "figure",
        help="write a scene, time-series or result figure as SVG and PNG (300 dpi)",
        description=(
            "scene: run a seeded episode to --step and draw that step's scene (tree, rollouts, value circles of the "
            "root's actions, beliefs) as the inspector does; timeseries: the same episode's speed, reward, root "
            "value and planning time per step; result: the plots of stored job --job (as `lanechange report`)."
        ),
    )
    p.add_argument("kind", choices=KINDS, help="what to draw")
    p.add_argument("--planner", default="pomcpow", help="planner (scene, timeseries; default pomcpow)")
    p.add_argument("--lam", type=float, default=1.0, help="λ (default 1)")
    p.add_argument("--rho", type=float, default=0.0, help="ρ (default 0)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    p.add_argument("--iterations", type=int, default=300, help="search iterations per decision (default 300)")
    p.add_argument("--depth", type=int, default=40, help="search depth (default 40)")
    p.add_argument("--step", type=int, default=3, help="scene: the step to draw; timeseries: steps to run (default 3)")
    p.add_argument("--range", type=float, default=DEFAULT_RANGE_M, help="scene: metres of road shown (default 260)")
    p.add_argument("--job", type=int, default=None, help="result: the job id")
    add_store_arg(p)
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--json", action="store_true", help="print the files written as JSON")
    p.set_defaults(func=run)


def _episode_rows(args: argparse.Namespace) -> tuple[Any, Any, list[dict[str, Any]]]:
    """Run the episode to --step (or its end), keeping the last step's full scene; (episode, history, rows)."""
    from lanechange.cli.episode import validate, viewed_config
    from lanechange.core.episode import Episode
    from lanechange.server.history import EpisodeHistory

    validate(args)
    if args.step < 0:
        raise CliError(f"--step must be >= 0, got {args.step}")
    config = viewed_config(args)
    ep = Episode(config)
    history = EpisodeHistory(full_steps=1)
    history.record(ep)
    while ep.steps < args.step and not ep.done:
        history.record(ep, ep.step())
    return ep, history, history.summaries()


def run(args: argparse.Namespace) -> int:
    """Write the figure(s)."""
    from lanechange.extras import require

    require("serve", "lanechange figure")  # the views' drawing (server.views, matplotlib): the serve extra has both
    from lanechange.jobs.plots import save_figure
    from lanechange.server.views.figures import PNG_DPI, scene_figure, timeseries_figure

    name = f"{args.planner}, λ = {args.lam:g}, ρ = {args.rho:g}, seed {args.seed}, {args.iterations} iterations"
    figures: list[tuple[str, Any]] = []
    if args.kind == "result":
        from lanechange.jobs.aggregate import aggregate_job
        from lanechange.jobs.plots import figures_for_job

        if args.job is None:
            raise CliError("figure result: give --job ID")
        store = open_store(args)
        if store.get_job(args.job) is None:
            raise CliError(f"--job: no job {args.job} in {store.path}")
        figures = [(f"job{args.job}_{f.stem}", f.figure) for f in figures_for_job(aggregate_job(store, args.job))]
        if not figures:
            raise CliError(f"--job: job {args.job} has no episodes stored, or no grid a figure fits")
    else:
        if not MIN_RANGE_M <= args.range <= MAX_RANGE_M:
            raise CliError(f"--range must be in {MIN_RANGE_M:g}..{MAX_RANGE_M:g} m, got {args.range:g}")
        ep, history, rows = _episode_rows(args)
        k = len(rows) - 1
        stem = f"{args.planner}_seed{args.seed}"
        if args.kind == "scene":
            scene = history.scene(k, ep.world.settings)
            figures = [(f"{stem}_step{k}_scene", scene_figure(scene, args.range, name))]
        else:
            figures = [(f"{stem}_timeseries", timeseries_figure(rows, name))]
    try:
        written = [
            {"name": stem, "svg": str(paths[0]), "png": str(paths[1]), "dpi": PNG_DPI}
            for stem, fig in figures
            for paths in [save_figure(fig, args.out, stem, dpi=PNG_DPI)]
        ]
    except OSError as exc:
        raise CliError(f"cannot write the figure: {exc}") from None
    if args.json:
        print(json.dumps({"kind": args.kind, "figures": written}))
    else:
        for w in written:
            print(f"wrote {w['svg']} and {w['png']} ({w['dpi']} dpi)")
    return 0
