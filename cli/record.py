"""`lanechange record`: run one episode and save it as a rerun recording (.rrd), optionally streaming it live."""

from __future__ import annotations

import argparse
import sys
import time


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the `record` subcommand."""
    p = sub.add_parser(
        "record",
        help="record an episode as a rerun .rrd",
        description=(
            "Run one seeded episode with the search tree and rollouts kept and write a rerun recording: timelines "
            "`step` and `sim_time`, the road, cars, tree trajectories in the ego-speed frame, action-node values, "
            "belief particles, scalars and the action log, with a default blueprint. Open it with `rerun FILE.rrd` "
            "or the web viewer at /rerun/ of `lanechange serve`."
        ),
    )
    p.add_argument("--planner", default="pomcpow", help="planner name (see GET /api/planners; default pomcpow)")
    p.add_argument("--lam", type=float, default=1.0, help="λ, the penalty of an unsafe transition (default 1)")
    p.add_argument("--rho", type=float, default=0.0, help="ρ of the behaviour distribution (default 0)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    p.add_argument("--iterations", type=int, default=1000, help="search iterations per decision (default 1000)")
    p.add_argument("--depth", type=int, default=40, help="search depth (default 40)")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many steps (default: to the end)")
    p.add_argument("--max-segments", type=int, default=20_000, help="tree line segments kept per step")
    p.add_argument("--out", required=True, help="output .rrd file")
    p.add_argument(
        "--grpc-port",
        type=int,
        default=None,
        help="also stream live through rerun's gRPC server on this port (a viewer that joins late gets the history)",
    )
    p.add_argument("--grpc-host", default="127.0.0.1", help="bind address of the gRPC server (default 127.0.0.1)")
    p.add_argument(
        "--keep-serving",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="with --grpc-port: keep the gRPC server up this long after the episode ends (default 0)",
    )
    p.add_argument("--quiet", action="store_true", help="no per-step output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lanechange.extras import require

    require("record", "lanechange record")
    from lanechange.cli.episode import validate, viewed_config
    from lanechange.cli.main import CliError
    from lanechange.core.episode import Episode
    from lanechange.server.views.recording import EpisodeRecorder, record_episode

    validate(args)
    if args.max_steps is not None and args.max_steps < 0:
        raise CliError(f"--max-steps must be >= 0, got {args.max_steps}")
    if args.grpc_port is not None and not 0 < args.grpc_port < 65536:
        raise CliError(f"--grpc-port must be in 1..65535, got {args.grpc_port}")
    if not args.out.endswith(".rrd"):
        raise CliError(f"--out must name a .rrd file, got {args.out!r}")

    config = viewed_config(args)
    episode = Episode(config)
    try:
        recorder = EpisodeRecorder(
            args.out,
            grpc_port=args.grpc_port,
            grpc_host=args.grpc_host,
            name=f"{args.planner}, λ={args.lam:g}, ρ={args.rho:g}, seed {args.seed}, {args.iterations} iterations",
        )
    except (OSError, RuntimeError, ValueError) as exc:
        raise CliError(f"cannot open the recording sinks: {exc}") from exc
    if recorder.grpc_uri and not args.quiet:
        print(f"streaming live: rerun --connect {recorder.grpc_uri}", file=sys.stderr)

    def on_step(rec, scene) -> None:
        if not args.quiet:
            print(
                f"step {scene.step:3d} {scene.action_name:<14} reward {rec.reward:+.2f} plan {rec.plan_ms:7.1f} ms "
                f"{scene.n_nodes:6d} nodes"
                + ("  UNSAFE" if rec.unsafe else "")
                + (f"  -> {rec.terminal}" if rec.terminal else ""),
                file=sys.stderr,
            )

    t0 = time.perf_counter()
    try:
        frames = record_episode(episode, recorder, max_steps=args.max_steps, on_step=on_step)
        if recorder.grpc_uri and args.keep_serving > 0:
            recorder.flush()
            time.sleep(args.keep_serving)
    finally:
        recorder.close()
    print(
        f"wrote {args.out}: {frames} frames ({episode.steps} steps, terminal {episode.terminal or 'none'}) "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    return 0
