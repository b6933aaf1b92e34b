"""`lanechange bench compare --against COMMIT[,COMMIT...]`: this code against earlier commits, the trees taking turns.

A machine's speed drifts by more than most changes gain, so a before/after ratio is only worth something when the
two trees run side by side on the same core at the same time.  This benchmark copies `core/` and `bench/` of each
commit (``git archive`` from this checkout) into a folder of package copies, renamed to ``lc_<commit>`` (the imports
and the C symbols of core.jit's separate kernels follow), so that one process can import every tree beside the
installed one.  Then each measurement runs the trees in turn, scene by scene or episode by episode, and reports the
current tree's ratio to each other tree per pool, scene or round:

- ``rollout``: `bench sim`'s loop (10-step heuristic rollouts from scenes with 10 other cars, ρ = 0.75), one pool of
  40 scenes a round, the best of ``BEST_ROLLOUT`` runs per tree; µs per rollout step;
- ``decisions``: `bench plan`'s workload (each planner's decision on the initial scene of ``--seeds`` seeds, ρ = 0,
  the SPEC budget), the best of ``BEST_DECISION`` per tree, ms of thread CPU; whether each tree chose the current
  tree's action with the same root visits in every scene;
- ``cost``: whole episodes in `planner_cost`'s cell (bench/jobs.py: λ = 1, ρ = 1, the SPEC budget), thread CPU
  seconds per episode and per step;
- ``compile``: for each tree a fresh process from an empty numba cache, then a second on that cache, each running the
  same small workload (every planner's episode for 3 steps at 20 iterations, depth 5); cold minus warm CPU seconds.

Times are each thread's CPU time, on one numba thread.  The copies are kept (their numba caches with them) under
``--trees`` (default: a folder in the system's temporary directory) and reused by later runs.  An older commit may
lack a function the measurement calls (`bench sim`'s scenes came in early); such a tree is reported with the error
instead of a figure.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np

from lanechange.bench.jobs import COST_LAM, COST_RHO, COST_SEED
from lanechange.bench.phases import POOL_SCENES
from lanechange.bench.sim import DENSE_RHO, ROLLOUT_DEPTH
from lanechange.cli.errors import CliError
from lanechange.core.episode import EpisodeConfig

CURRENT = "lanechange"
"""The package name of the tree being compared: the installed one."""
WHAT = ("rollout", "decisions", "cost", "compile")
PLANNERS = ("omniscient", "assume-normal", "naive-mdp", "mean-state-mdp", "qmdp", "pomcpow")
COPIED = ("core", "bench")
"""The folders copied from each commit: the simulator, planners and filters, and the benchmarks' scene helpers."""
BEST_ROLLOUT = 100
BEST_DECISION = 3
ITERATIONS, DEPTH = EpisodeConfig.iterations, EpisodeConfig.depth
"""The SPEC §7 search budget of `bench plan` and `planner_cost`."""
WORKLOAD = (20, 5, 3, DENSE_RHO)
"""The compile workload: iterations, depth, steps and ρ of each planner's short episode."""
DEFAULT_TREES = Path(tempfile.gettempdir()) / "lanechange-bench-trees"


def rename_imports(source: str, package: str) -> str:
    """A module of a copied tree with its imports of the project's `core` / `bench` (either spelling: the package
    `lanechange.core` or, before the one-package layout, the top-level `core`) and the C symbols of its separate
    kernels moved to `package`."""
    source = re.sub(r"\blanechange\.(core|bench)\b", rf"{package}.\1", source)
    source = re.sub(r"^(\s*)from (core|bench)([. ])", rf"\1from {package}.\2\3", source, flags=re.M)
    source = re.sub(r"^(\s*)import (core|bench)\b", rf"\1import {package}.\2", source, flags=re.M)
    return source.replace('"lanechange_step_', f'"{package}_step_')


def _git(repo: Path, *args: str) -> bytes:
    proc = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, check=False)
    if proc.returncode != 0:
        raise CliError(f"git {' '.join(args)}: {proc.stderr.decode(errors='replace').strip() or 'failed'}")
    return proc.stdout


def checkout_root() -> Path:
    """The git checkout the installed package runs from (an editable install); CliError where there is none."""
    root = Path(importlib.import_module("lanechange.core").__file__).resolve().parents[1]
    if not (root / ".git").exists():
        raise CliError(f"bench compare copies earlier commits from a git checkout; {root} is not one")
    return root


def build_tree(repo: Path, commit: str, trees: Path) -> str:
    """Copy core/ and bench/ at `commit` into trees/lc_<sha> as an importable package (kept for later runs);
    returns the package name.  CliError for a commit git does not know."""
    try:
        sha = _git(repo, "rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}").decode().strip()
    except CliError:
        raise CliError(f"--against: {commit!r} is not a commit of {repo}") from None
    package = f"lc_{sha[:12]}"
    dest = trees / package
    if (dest / "__init__.py").is_file():
        return package
    trees.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{package}.", dir=trees))
    try:
        with tarfile.open(fileobj=BytesIO(_git(repo, "archive", sha, *COPIED))) as tar:
            tar.extractall(tmp, filter="data")
        for path in tmp.rglob("*.py"):
            path.write_text(rename_imports(path.read_text(), package))
        (tmp / "__init__.py").write_text(f'"""core/ and bench/ of commit {sha}, for `lanechange bench compare`."""\n')
        os.replace(tmp, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return package


def _modules(package: str, *names: str) -> dict[str, Any]:
    return {name: importlib.import_module(f"{package}.{name}") for name in names}


def _ratios(rows: list[dict[str, float]], trees: list[str]) -> dict[str, dict[str, float]]:
    """current / other per row, summarised as median, min and max over the rows, for each other tree."""
    out = {}
    for t in trees:
        if t == CURRENT:
            continue
        r = [row[CURRENT] / row[t] for row in rows if row.get(t) and row.get(CURRENT)]
        if r:
            out[t] = {"median": statistics.median(r), "min": min(r), "max": max(r), "n": len(r)}
    return out


def _turns(trees: list[str], k: int) -> list[str]:
    """The trees in turn: forwards on even k, backwards on odd k."""
    return trees if k % 2 == 0 else trees[::-1]


def measure_rollout(trees: list[str], rounds: int, progress: Callable[[str], None]) -> dict[str, Any]:
    """µs per rollout step of each tree, one pool of scenes a round (module docstring)."""
    runs = {}
    for t in trees:
        m = _modules(t, "bench.sim", "core.settings", "core.model")
        settings = m["core.settings"].ModelSettings(rho=DENSE_RHO)
        pv = m["core.model"].LaneChangeModel(settings).pv
        rng = np.random.default_rng(2024)
        scenes = [m["bench.sim"].dense_scene(settings, rng) for _ in range(POOL_SCENES * rounds)]
        pools = np.stack([s.data for s in scenes]), np.stack([s.meta for s in scenes])
        takes_state = "rs" in m["bench.sim"].rollout_steps.py_func.__code__.co_varnames[:5]
        if takes_state:  # the rollout draws from a PCG64 kernel state (core.pcg64), not a numpy Generator
            m.update(_modules(t, "core.pcg64"))
        stream = np.random.default_rng(7)
        runs[t] = (m, pools, pv, takes_state, stream)
    rows = []
    for q in range(rounds):
        best = {t: float("inf") for t in trees}
        steps = {}
        for rep in range(BEST_ROLLOUT):
            for t in _turns(trees, rep):
                m, (data, meta), pv, takes_state, stream = runs[t]
                sl = slice(q * POOL_SCENES, (q + 1) * POOL_SCENES)
                d, mt = data[sl].copy(), meta[sl].copy()
                if takes_state:
                    with m["core.pcg64"].kernel_state(stream) as rs:
                        t0 = time.thread_time()
                        steps[t] = m["bench.sim"].rollout_steps(d, mt, pv, rs, ROLLOUT_DEPTH)[0]
                        dt = time.thread_time() - t0
                else:
                    t0 = time.thread_time()
                    steps[t] = m["bench.sim"].rollout_steps(d, mt, pv, stream, ROLLOUT_DEPTH)[0]
                    dt = time.thread_time() - t0
                best[t] = min(best[t], dt)
        rows.append({t: 1e6 * best[t] / steps[t] for t in trees})
        progress(f"rollout pool {q + 1}/{rounds}")
    return {"rollout_step_us": rows, "ratio": _ratios(rows, trees)}


def _decide(module: Any, planner: str, seed: int, iterations: int, depth: int) -> tuple[float, Any]:
    ep = module.Episode(module.EpisodeConfig(planner=planner, rho=0.0, seed=seed, iterations=iterations, depth=depth))
    view = ep.state if ep.planner.needs_true_state else ep.state.observation()
    best, choice = float("inf"), None
    for _ in range(BEST_DECISION):
        rng = np.random.default_rng(seed)
        t0 = time.thread_time()
        d = ep.planner.plan(view, ep.belief, rng)
        best = min(best, time.thread_time() - t0)
        choice = (int(d.action), tuple(int(v) for v in d.n))
    return 1e3 * best, choice


def measure_decisions(trees: list[str], rounds: int, seeds: int, progress: Callable[[str], None]) -> dict[str, Any]:
    """ms per decision of each planner and tree (module docstring); ratios per scene."""
    eps = {t: importlib.import_module(f"{t}.core.episode") for t in trees}
    for t in trees:  # compile or load every planner's kernels before timing
        for name in PLANNERS:
            _decide(eps[t], name, 0, WORKLOAD[0], WORKLOAD[1])
    out: dict[str, Any] = {}
    for name in PLANNERS:
        per_round = []
        for r in range(rounds):
            rows, same = [], {t: True for t in trees if t != CURRENT}
            for seed in range(seeds):
                ms, choice = {}, {}
                for t in _turns(trees, seed + r):
                    ms[t], choice[t] = _decide(eps[t], name, seed, ITERATIONS, DEPTH)
                rows.append(ms)
                same = {t: same[t] and choice[t] == choice[CURRENT] for t in same}
            per_round.append({"ms": rows, "same_decisions": same, "ratio": _ratios(rows, trees)})
        out[name] = per_round
        progress(f"decisions: {name}")
    mean = {
        t: [statistics.mean(out[p][r]["ratio"][t]["median"] for p in PLANNERS) for r in range(rounds)]
        for t in trees
        if t != CURRENT
    }
    return {"planners": out, "mean_ratio_per_round": mean}


def measure_cost(trees: list[str], rounds: int, seeds: int, progress: Callable[[str], None]) -> dict[str, Any]:
    """Thread CPU seconds per episode and per step in planner_cost's cell (module docstring)."""
    eps = {t: importlib.import_module(f"{t}.core.episode") for t in trees}

    def episode(t: str, planner: str, seed: int, iterations: int = ITERATIONS, depth: int = DEPTH) -> list[float]:
        cfg = eps[t].EpisodeConfig(
            planner=planner, lam=COST_LAM, rho=COST_RHO, seed=seed, iterations=iterations, depth=depth
        )
        ep = eps[t].Episode(cfg)
        t0 = time.thread_time()
        rec = ep.run()
        return [time.thread_time() - t0, float(rec["steps"])]

    for t in trees:
        for name in PLANNERS:
            episode(t, name, 1, WORKLOAD[0], WORKLOAD[1])
    out: dict[str, Any] = {}
    totals = {t: [0.0] * rounds for t in trees}
    for name in PLANNERS:
        rows = []
        for r in range(rounds):
            res: dict[str, list[list[float]]] = {t: [] for t in trees}
            for k in range(seeds):
                for t in _turns(trees, k + r):
                    res[t].append(episode(t, name, COST_SEED + r * seeds + k))
            for t in trees:
                totals[t][r] += sum(e[0] for e in res[t])
            rows.append(res)
        out[name] = {
            "episodes": rows,
            "s_per_step_ratio": _ratios(
                [{t: sum(e[0] for e in row[t]) / sum(e[1] for e in row[t]) for t in trees} for row in rows], trees
            ),
        }
        progress(f"cost: {name}")
    per_episode = {t: [v / (seeds * len(PLANNERS)) for v in totals[t]] for t in trees}
    return {"planners": out, "core_s_per_episode_per_round": per_episode}


_CHILD = """
import importlib, json, resource, sys
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
package, root, iterations, depth, steps, rho = sys.argv[1], sys.argv[2], *map(float, sys.argv[3:])
if root:
    sys.path.insert(0, root)
c0 = cpu()
import numba
numba.set_num_threads(1)
E = importlib.import_module(package + ".core.episode")
for name in {planners!r}:
    cfg = E.EpisodeConfig(planner=name, rho=rho, seed=3, iterations=int(iterations), depth=int(depth))
    E.Episode(cfg).step_n(int(steps))
print(json.dumps({{"cpu_s": cpu() - c0}}))
"""


def _workload_cpu(package: str, root: str, cache: Path) -> float:
    env = dict(os.environ, LANECHANGE_NUMBA_CACHE=str(cache))
    cmd = [sys.executable, "-c", _CHILD.format(planners=PLANNERS), package, root, *map(str, WORKLOAD)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{package}: the workload failed (exit {proc.returncode}): {proc.stderr.strip()[-1000:]}")
    return float(json.loads(proc.stdout.strip().splitlines()[-1])["cpu_s"])


def measure_compile(trees: list[str], root: Path, rounds: int, progress: Callable[[str], None]) -> dict[str, Any]:
    """Cold minus warm CPU seconds of the compile workload per tree and round (module docstring)."""
    rows = []
    for r in range(rounds):
        row = {}
        for t in trees[r % len(trees) :] + trees[: r % len(trees)]:
            with tempfile.TemporaryDirectory(prefix="lanechange-bench-compare-") as cache:
                where = "" if t == CURRENT else str(root)
                cold = _workload_cpu(t, where, Path(cache))
                row[t] = cold - _workload_cpu(t, where, Path(cache))
        rows.append(row)
        progress(f"compile round {r + 1}/{rounds}")
    return {"compile_cpu_s": rows, "ratio": _ratios(rows, trees)}


def run_compare(
    against: list[str], what: list[str], rounds: int, seeds: int, trees_dir: Path, progress: Callable[[str], None]
) -> dict[str, Any]:
    """Build the trees, then run each measurement of `what` (module docstring); JSON-ready."""
    repo = checkout_root()
    head = _git(repo, "rev-parse", "HEAD").decode().strip()
    packages = {}
    for commit in against:
        packages[build_tree(repo, commit, trees_dir)] = commit
    if str(trees_dir) not in sys.path:
        sys.path.insert(0, str(trees_dir))
    trees = [*packages, CURRENT]
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    out: dict[str, Any] = {
        "current": {"package": CURRENT, "head": head, "dirty": bool(_git(repo, "status", "--porcelain", *COPIED))},
        "against": {p: {"commit": c, "sha": p[3:]} for p, c in packages.items()},
        "rounds": rounds,
        "seeds": seeds,
        "load_average": os.getloadavg(),
    }
    try:
        for name in what:
            try:
                if name == "rollout":
                    out[name] = measure_rollout(trees, rounds, progress)
                elif name == "decisions":
                    out[name] = measure_decisions(trees, rounds, seeds, progress)
                elif name == "cost":
                    out[name] = measure_cost(trees, rounds, seeds, progress)
                else:
                    out[name] = measure_compile(trees, trees_dir, rounds, progress)
            except (AttributeError, ImportError, TypeError, RuntimeError) as exc:
                out[name] = {"error": f"{type(exc).__name__}: {exc}"}
    finally:
        numba.set_num_threads(threads)
    return out


def choose(spec: str | None) -> list[str]:
    """The measurements named in spec (comma-separated; None: all), in WHAT's order; CliError naming an unknown one."""
    if spec is None:
        return list(WHAT)
    asked = [s.strip() for s in spec.split(",") if s.strip()]
    unknown = [s for s in asked if s not in WHAT]
    if unknown or not asked:
        raise CliError(
            f"--what: unknown measurement {', '.join(unknown) or repr(spec)} (choose from {', '.join(WHAT)})"
        )
    return [w for w in WHAT if w in asked]


def run(args: argparse.Namespace) -> int:
    """Entry point of `lanechange bench compare`."""
    against = [c.strip() for c in (args.against or "").split(",") if c.strip()]
    if not against:
        raise CliError("--against: name at least one commit to compare with (e.g. --against HEAD~3)")
    rounds = 3 if args.rounds is None else args.rounds
    seeds = 8 if args.seeds is None else args.seeds
    if rounds < 1 or seeds < 1:
        raise CliError("--rounds and --seeds must be at least 1")
    what = choose(args.what)
    trees_dir = Path(args.trees) if args.trees else DEFAULT_TREES

    def progress(line: str) -> None:
        print(f"bench compare: {line}", file=sys.stderr, flush=True)

    res = run_compare(against, what, rounds, seeds, trees_dir, progress)
    if args.json:
        print(json.dumps(res))
        return 0
    for name in what:
        part = res[name]
        if "error" in part:
            print(f"{name}: {part['error']}")
            continue
        if name == "decisions":
            for t, per in part["mean_ratio_per_round"].items():
                print(f"decisions, now / {res['against'][t]['commit']}: " + ", ".join(f"{v:.3f}" for v in per))
            continue
        if name == "cost":
            rows = [(f"cost per step, {p}", v["s_per_step_ratio"]) for p, v in part["planners"].items()]
        else:
            rows = [(name, part["ratio"])]
        for label, ratio in rows:
            for t, v in ratio.items():
                print(
                    f"{label}, now / {res['against'][t]['commit']}: {v['median']:.3f} ({v['min']:.3f}-{v['max']:.3f})"
                )
    return 0
