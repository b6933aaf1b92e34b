"""`lanechange warmup`: build the numba cache ahead (every warm-up group of core.warmup: the simulator, then each
planner), with the progress bar and ETA library use shows, so no later process compiles (issue 30 item 5).

``--cache DIR`` builds it in DIR (what LANECHANGE_NUMBA_CACHE names; e.g. a folder to mount read-only in
deployment, where it is then used as it is: core.jit).  The kernels' cache folder is fixed when their modules are
imported, which the CLI's parser already did, so a DIR other than this process's cache root runs the warm-up in a
child process with LANECHANGE_NUMBA_CACHE=DIR.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the `warmup` subcommand."""
    p = sub.add_parser(
        "warmup",
        help="compile the numba kernels into the cache ahead",
        description="Compile (or load) every kernel the simulator, the env and each planner use into the numba "
        "cache, so later processes load them instead of compiling. Groups already in the cache take no time.",
    )
    p.add_argument(
        "--cache",
        default=None,
        metavar="DIR",
        help="cache root to build (default: LANECHANGE_NUMBA_CACHE, else .numba-cache beside the package)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object: the cache folder, groups, seconds")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lanechange.cli.errors import CliError
    from lanechange.core import jit

    if args.cache is not None:
        root = Path(args.cache).resolve()
        if not jit._writable(root):
            raise CliError(f"--cache: cannot write the folder {root}")
        if jit.cache_dir().parent != root:
            env = {**os.environ, jit.CACHE_ENV: str(root)}
            argv = [sys.executable, "-m", "lanechange.cli.main", "warmup", *(["--json"] if args.json else [])]
            return subprocess.run(argv, env=env, check=False).returncode
    from lanechange.core.episode import warm_group
    from lanechange.core.warmup import group_names, is_warm, warm_groups

    names = group_names()
    todo = [n for n in names if not is_warm(n)]
    seconds = warm_groups(todo, warm_group) if todo else 0.0
    folder = jit.cache_dir()
    if args.json:
        print(json.dumps({"cache": str(folder), "groups": names, "compiled": todo, "seconds": round(seconds, 2)}))
    else:
        state = f"{len(todo)} of {len(names)} groups compiled in {seconds:.1f} s" if todo else "already warm"
        print(f"numba kernels warm in {folder} ({state})", file=sys.stderr)
    return 0
