"""`lanechange bench compile [--json] [--groups NAME,...]`: what numba compilation costs (issue 20 item 1).

Two fresh processes, one after the other, on one LANECHANGE_NUMBA_CACHE folder made empty for the run
(core/jit.py's cache root; the user's own cache is never touched):

1. ``cold``: the cache is empty, so each warm-up group of server/warmup.py (the one home of "which kernels a group
   compiles": the simulator with the Gymnasium env, then one per planner with its filters) compiles its kernels;
2. ``warm``: the same groups load them from the cache the cold process wrote.

Each process times every group in wall seconds (time.perf_counter) and CPU seconds of the process, all its threads
(time.process_time), so a loaded machine shows up as wall > CPU instead of as slower code.  The groups share
kernels: a group compiles only what the groups before it did not (the first DPW planner compiles the search the
others reuse), so a group's figure is its own increment in this order.  ``specialisations`` counts the compiled
signatures over the project's kernels (core.jit.KERNELS); ``repeated`` lists, for each kernel compiled for more than one
signature, those signatures (the candidates for fewer specialisations, issue 20 item 1); ``slowest`` the kernels
whose own compilation (numba's "numba:compile" events, less the callees compiled inside them) took longest.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from lanechange.cli.errors import CliError

GROUP_SEP = ","
PHASES = ("cold", "warm")
SLOWEST = 10
"""How many kernels `slowest` lists."""


def group_names() -> list[str]:
    """Every warm-up group's name, in server/warmup.py's order (simulator first)."""
    from lanechange.server.warmup import groups

    return [name for name, _ in groups()]


def choose_groups(spec: str | None) -> list[str]:
    """The groups named in spec (comma-separated; None: all), in the warm-up's order; CliError naming an unknown one."""
    known = group_names()
    if spec is None:
        return known
    asked = [s.strip() for s in spec.split(GROUP_SEP) if s.strip()]
    unknown = [s for s in asked if s not in known]
    if unknown or not asked:
        raise CliError(f"--groups: unknown group {', '.join(unknown) or repr(spec)} (choose from {', '.join(known)})")
    return [name for name in known if name in asked]


def self_times(buffer: list[tuple[float, Any]]) -> dict[str, float]:
    """Seconds of each kernel's own compilation from numba's recorded "numba:compile" events: a compilation's span
    less the spans of the compilations nested in it (a callee compiled while its caller is typed)."""
    own: dict[str, float] = {}
    stack: list[list[Any]] = []  # [name, start, seconds of nested compilations]
    for stamp, ev in buffer:
        disp = ev.data["dispatcher"]
        name = f"{disp.py_func.__module__}.{disp.py_func.__qualname__}"
        if ev.is_start:
            stack.append([name, stamp, 0.0])
            continue
        _, start, nested = stack.pop()
        span = stamp - start
        own[name] = own.get(name, 0.0) + span - nested
        if stack:
            stack[-1][2] += span
    return own


def measure(names: list[str]) -> dict[str, Any]:
    """In this process: import the project, then run each named warm-up group, timed (wall and CPU seconds)."""
    w0, c0 = time.perf_counter(), time.process_time()
    from lanechange.core import jit
    from lanechange.server.warmup import groups

    work = dict(groups())
    for module in ("lanechange.core.episode", "lanechange.core.gym_env", "lanechange.core.planners.registry"):
        __import__(module)
    out: dict[str, Any] = {
        "import_wall_s": time.perf_counter() - w0,
        "import_cpu_s": time.process_time() - c0,
        "groups": {},
    }
    from numba.core import event

    with event.install_recorder("numba:compile") as rec:
        for name in names:
            g0, gc0 = time.perf_counter(), time.process_time()
            work[name]()
            out["groups"][name] = {"wall_s": time.perf_counter() - g0, "cpu_s": time.process_time() - gc0}
    out["total_wall_s"] = sum(g["wall_s"] for g in out["groups"].values())
    out["total_cpu_s"] = sum(g["cpu_s"] for g in out["groups"].values())
    compiled = [d for d in jit.KERNELS if d.signatures]
    out["kernels"] = len(compiled)
    out["specialisations"] = sum(len(d.signatures) for d in compiled)
    out["repeated"] = {
        f"{d.py_func.__module__}.{d.py_func.__qualname__}": [str(sig) for sig in d.signatures]
        for d in compiled
        if len(d.signatures) > 1
    }
    own = sorted(self_times(rec.buffer).items(), key=lambda kv: -kv[1])
    out["slowest"] = [{"kernel": k, "self_wall_s": v} for k, v in own[:SLOWEST]]
    out["separate"] = {sep.symbol: sep.origin for sep in jit.SEPARATE}
    out["cache_hits"] = sum(sum(d.stats.cache_hits.values()) for d in compiled)
    out["cache_misses"] = sum(sum(d.stats.cache_misses.values()) for d in compiled)
    return out


def _child(names: list[str], cache: Path) -> dict[str, Any]:
    """measure(names) in a fresh interpreter whose numba cache root is `cache`, plus the process's own wall / CPU."""
    env = dict(os.environ)
    from lanechange.core.jit import CACHE_ENV

    env[CACHE_ENV] = str(cache)
    cmd = [sys.executable, "-m", "lanechange.bench.compile", "--child", GROUP_SEP.join(names)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"the measuring process failed (exit {proc.returncode}): {proc.stderr.strip()[-2000:]}")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    res["process_wall_s"] = wall
    res["process_cpu_s"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return res


def run_bench(names: list[str]) -> dict[str, Any]:
    """The cold process, then the warm one, on one fresh cache folder (removed afterwards)."""
    with tempfile.TemporaryDirectory(prefix="lanechange-bench-compile-") as tmp:
        out: dict[str, Any] = {"group_order": names}
        for phase in PHASES:
            out[phase] = _child(names, Path(tmp))
    return out


def run(args: argparse.Namespace) -> int:
    """Entry point of `lanechange bench compile`."""
    res = run_bench(choose_groups(getattr(args, "groups", None)))
    if getattr(args, "json", False):
        print(json.dumps(res))
        return 0
    for phase in PHASES:
        r = res[phase]
        print(
            f"{phase}: {r['total_wall_s']:.1f} s wall, {r['total_cpu_s']:.1f} s CPU "
            f"({r['specialisations']} specialisations of {r['kernels']} kernels)"
        )
        for name, g in r["groups"].items():
            print(f"  {name:>15}: {g['wall_s']:7.2f} s wall {g['cpu_s']:7.2f} s CPU")
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m lanechange.bench.compile [--json] [--groups ...]`, or (internal) `--child GROUPS`."""
    p = argparse.ArgumentParser(prog="python -m lanechange.bench.compile")
    p.add_argument("--json", action="store_true")
    p.add_argument("--groups", default=None)
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child is not None:
        print(json.dumps(measure(args.child.split(GROUP_SEP))))
        return 0
    try:
        return run(args)
    except CliError as exc:
        print(f"lanechange bench: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
