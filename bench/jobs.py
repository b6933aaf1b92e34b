"""`lanechange bench jobs`: runner throughput with 1 and 2 workers, store overhead, memory over a long sweep, and
what a sweep costs per episode for each paper planner.

Throughput episodes are heuristic-planner episodes (about 1.5 ms each), the hardest case for the runner: per-episode
costs in the parent (pickling, SQLite) weigh most when episodes are shortest.  The planner cost (issue 20, item 3)
runs each of the six paper planners at the SPEC budget (1000 iterations, depth 40) in Scenario 2's cell at λ = 1,
ρ = 1 on one worker, and reports core-seconds per episode: the worker's CPU time in the episodes plus the parent's
(store, scheduling), so it is what a sweep pays however many cores run it.  Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

TARGET_SPEEDUP = 1.8
TARGET_STORE_OVERHEAD = 0.02
TARGET_CORE_S_PER_EPISODE = 0.45  # issue 20, item 3: the six planners' mean
DEFAULT_PLANNER_EPISODES = 20  # per planner: about a core-minute in all
PAPER_STUDY_EPISODES = 1_020_000  # the paper's four studies at 5000 episodes per cell (SPEC §8)
COST_LAM = 1.0  # the planner-cost cell: Scenario 2 (ρ = 1) at λ = 1
COST_RHO = 1.0
COST_SEED = 50_001
"""The planner-cost episodes' first seed."""


def _rss_mb(pid: int | str = "self") -> float:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _spec(episodes_per_cell: int, seed: int) -> Any:
    from lanechange.jobs.spec import parse_spec

    return parse_spec(
        {"planners": ["heuristic"], "lams": [1.0, 2.0], "rhos": [0.0, 1.0], "episodes": episodes_per_cell, "seed": seed}
    )


def _throughput(runner: Any, workers: int, episodes: int, seed: int) -> dict[str, Any]:
    """One timed job of `episodes` episodes on a warm runner."""
    store = runner.store
    runner.store_seconds = runner.episode_seconds = runner.episode_cpu_seconds = 0.0
    job_id = store.create_job(_spec(max(1, episodes // 4), seed))
    cpu0 = _own_cpu()
    t0 = time.perf_counter()
    job = runner.run_job(job_id)
    wall = time.perf_counter() - t0
    parent_cpu = _own_cpu() - cpu0
    n = job["episodes_done"]
    return {
        "workers": workers,
        "episodes": n,
        "wall_s": wall,
        "episodes_per_s": n / wall,
        "mean_episode_ms": 1e3 * runner.episode_seconds / max(n, 1),
        "mean_episode_cpu_ms": 1e3 * runner.episode_cpu_seconds / max(n, 1),
        "worker_cpu_utilisation": runner.episode_cpu_seconds / (wall * workers),
        "parent_cpu_s": parent_cpu,
        "store_s": runner.store_seconds,
        "episode_s": runner.episode_seconds,
    }


def _scaling(episodes: int, repeats: int, tmp: Path) -> list[dict[str, Any]]:
    """Alternate 1-worker and 2-worker jobs (warm pools) `repeats` times, so a change in machine load hits both."""
    from lanechange.jobs.executors import LocalExecutor
    from lanechange.jobs.runner import JobRunner
    from lanechange.jobs.store import Store

    store = Store(tmp / "throughput.sqlite")
    pools = {w: LocalExecutor(w) for w in (1, 2)}
    runners = {w: JobRunner(store, ex) for w, ex in pools.items()}
    try:
        for w, runner in runners.items():
            runner.run_job(store.create_job(_spec(10 * w, 10**6 + w)))  # warm-up: every worker loads its kernels
        out = []
        for r in range(repeats):
            pair = {w: _throughput(runners[w], w, episodes, 10_000 * (2 * r + w)) for w in (1, 2)}
            out.append({"w1": pair[1], "w2": pair[2], "speedup": pair[2]["episodes_per_s"] / pair[1]["episodes_per_s"]})
        return out
    finally:
        for ex in pools.values():
            ex.close()


def planner_cost(episodes: int, seed: int = COST_SEED) -> dict[str, Any]:
    """Core-seconds per episode of each paper planner at the SPEC budget (module docstring), one worker."""
    from lanechange.jobs.executors import LocalExecutor
    from lanechange.jobs.runner import JobRunner
    from lanechange.jobs.spec import PAPER_PLANNERS, parse_spec
    from lanechange.jobs.store import Store

    def spec(planner: str, n: int, base: int) -> Any:
        return parse_spec({"planners": [planner], "lams": [COST_LAM], "rhos": [COST_RHO], "episodes": n, "seed": base})

    per: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="lanechange-bench-cost-") as d, LocalExecutor(1) as ex:
        store = Store(Path(d) / "cost.sqlite")
        runner = JobRunner(store, ex)
        for planner in PAPER_PLANNERS:
            runner.run_job(store.create_job(spec(planner, 1, 0)))  # the worker loads this planner's kernels
            runner.episode_cpu_seconds = runner.episode_seconds = 0.0
            cpu0, t0 = _own_cpu(), time.perf_counter()
            job = runner.run_job(store.create_job(spec(planner, episodes, seed)))
            wall, parent = time.perf_counter() - t0, _own_cpu() - cpu0
            n = max(job["episodes_done"], 1)
            steps = [r["steps"] for r in store.episodes(job["id"])]
            per[planner] = {
                "episodes": job["episodes_done"],
                "core_s_per_episode": (runner.episode_cpu_seconds + parent) / n,
                "worker_cpu_s_per_episode": runner.episode_cpu_seconds / n,
                "parent_cpu_s_per_episode": parent / n,
                "wall_s_per_episode": wall / n,
                "mean_steps": sum(steps) / n,
            }
    mean = sum(p["core_s_per_episode"] for p in per.values()) / len(per)
    return {
        "cell": {"lam": COST_LAM, "rho": COST_RHO, "iterations": 1000, "depth": 40, "seed": seed},
        "planners": per,
        "core_s_per_episode_mean": mean,
        "target_core_s_per_episode": TARGET_CORE_S_PER_EPISODE,
        "paper_study_episodes": PAPER_STUDY_EPISODES,
        "paper_study_core_hours": mean * PAPER_STUDY_EPISODES / 3600.0,
    }


def _own_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _store_micro(tmp: Path, n: int = 10_000, batch: int = 500) -> float:
    """Seconds per episode to store results in runner-sized batches."""
    from lanechange.core.episode import EpisodeConfig, run_episode
    from lanechange.jobs.store import Store

    store = Store(tmp / "micro.sqlite")
    spec = _spec(n // 4, 0)
    job_id = store.create_job(spec)
    rec = run_episode(EpisodeConfig(planner="heuristic"))
    keys = [(c.index, k) for k in range(spec.episodes) for c in spec.cells()]
    t0 = time.perf_counter()
    for i in range(0, len(keys), batch):
        store.write_results(job_id, [(c, k, rec, 0.0) for c, k in keys[i : i + batch]], run=1)
    return (time.perf_counter() - t0) / len(keys)


def _memory(episodes: int, workers: int, tmp: Path) -> dict[str, Any]:
    from lanechange.jobs.executors import LocalExecutor
    from lanechange.jobs.runner import JobRunner
    from lanechange.jobs.store import Store

    store = Store(tmp / "memory.sqlite")
    samples: list[tuple[int, float]] = []
    with LocalExecutor(workers) as ex:
        runner = JobRunner(store, ex)
        job_id = store.create_job(_spec(max(1, episodes // 4), 0))
        runner.run_job(job_id, on_progress=lambda p: samples.append((p.done + p.failed, _rss_mb())))
        pool = getattr(ex, "_pool", None)
        worker_rss = [_rss_mb(p) for p in (getattr(pool, "_processes", None) or {})]
    total = samples[-1][0] if samples else 0
    after_warmup = [rss for n, rss in samples if n >= 0.1 * total] or [samples[-1][1]]
    return {
        "episodes": total,
        "workers": workers,
        "parent_rss_mb_at_10pct": after_warmup[0],
        "parent_rss_mb_end": samples[-1][1],
        "parent_rss_mb_max": max(r for _, r in samples),
        "parent_growth_mb_after_10pct": samples[-1][1] - after_warmup[0],
        "worker_rss_mb_end": worker_rss,
    }


def measure(
    episodes: int = 4000,
    sweep_episodes: int = 10_000,
    repeats: int = 3,
    planner_episodes: int = DEFAULT_PLANNER_EPISODES,
) -> dict[str, Any]:
    """Run every measurement and return the JSON-ready result (planner_episodes 0: no planner cost)."""
    with tempfile.TemporaryDirectory(prefix="lanechange-bench-jobs-") as d:
        tmp = Path(d)
        load = os.getloadavg()
        pairs = _scaling(episodes, repeats, tmp)
        micro = _store_micro(tmp)
        mem = _memory(sweep_episodes, 2, tmp)
    cost = planner_cost(planner_episodes) if planner_episodes > 0 else None
    speedups = sorted(p["speedup"] for p in pairs)
    # On a shared machine other processes take CPU from the workers; the pair whose workers got the most of their
    # cores (highest worker CPU utilisation, both runs) is the least disturbed measurement of the runner itself.
    best = max(pairs, key=lambda p: min(p["w1"]["worker_cpu_utilisation"], p["w2"]["worker_cpu_utilisation"]))
    one = [p["w1"] for p in pairs]
    store_s, episode_s = sum(r["store_s"] for r in one), sum(r["episode_s"] for r in one)
    return {
        "episode": "heuristic planner, λ in {1, 2}, ρ in {0, 1}",
        "cpu_count": os.cpu_count(),
        "load_avg_before": list(load),
        "runs": pairs,
        "episodes_per_s_1": best["w1"]["episodes_per_s"],
        "episodes_per_s_2": best["w2"]["episodes_per_s"],
        "speedup_2_vs_1": best["speedup"],
        "speedup_selected_by": "the run pair with the highest worker CPU utilisation (least disturbed by other load)",
        "worker_cpu_utilisation_selected": [best["w1"]["worker_cpu_utilisation"], best["w2"]["worker_cpu_utilisation"]],
        "speedup_2_vs_1_median": speedups[len(speedups) // 2],
        "target_speedup": TARGET_SPEEDUP,
        "store_overhead_fraction": store_s / episode_s if episode_s else float("nan"),
        "store_us_per_episode": 1e6 * micro,
        "store_overhead_fraction_micro": micro / (episode_s / max(sum(r["episodes"] for r in one), 1)),
        "target_store_overhead": TARGET_STORE_OVERHEAD,
        "memory": mem,
        "planner_cost": cost,
    }


def run(args: argparse.Namespace) -> int:
    """Entry point of `lanechange bench jobs` (args.json: JSON only; optional episodes, sweep_episodes, repeats)."""
    episodes = int(getattr(args, "episodes", None) or 4000)
    sweep_episodes = int(getattr(args, "sweep_episodes", None) or 10_000)
    planner_episodes = getattr(args, "planner_episodes", None)
    planner_episodes = DEFAULT_PLANNER_EPISODES if planner_episodes is None else int(planner_episodes)
    res = measure(episodes, sweep_episodes, int(getattr(args, "repeats", None) or 3), planner_episodes)
    if getattr(args, "json", False):
        print(json.dumps(res))
        return 0
    print(json.dumps(res, indent=1))
    ok = res["speedup_2_vs_1"] >= TARGET_SPEEDUP and res["store_overhead_fraction"] <= TARGET_STORE_OVERHEAD
    print(
        f"2 workers: {res['speedup_2_vs_1']:.2f}x of 1 (target {TARGET_SPEEDUP}x); store overhead "
        f"{100 * res['store_overhead_fraction']:.2f}% (target {100 * TARGET_STORE_OVERHEAD:.0f}%); parent RSS growth "
        f"{res['memory']['parent_growth_mb_after_10pct']:.1f} MB over {res['memory']['episodes']} episodes"
        + ("" if ok else "  [below target]"),
        file=sys.stderr,
    )
    cost = res["planner_cost"]
    if cost is not None:
        each = ", ".join(f"{k} {v['core_s_per_episode']:.2f}" for k, v in cost["planners"].items())
        print(
            f"core-seconds per episode: {each}; mean {cost['core_s_per_episode_mean']:.2f} (target "
            f"{TARGET_CORE_S_PER_EPISODE}); the paper's study: {cost['paper_study_core_hours']:.0f} core-hours",
            file=sys.stderr,
        )
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Optional flags for a `bench jobs` parser."""
    p.add_argument("--json", action="store_true", help="print only the JSON object")
    p.add_argument("--episodes", type=int, default=4000, help="episodes per throughput run")
    p.add_argument("--sweep-episodes", dest="sweep_episodes", type=int, default=10_000, help="episodes, memory run")
    p.add_argument("--repeats", type=int, default=3, help="alternating 1-/2-worker run pairs")
    p.add_argument(
        "--planner-episodes",
        dest="planner_episodes",
        type=int,
        default=DEFAULT_PLANNER_EPISODES,
        help="episodes per planner, cost (0: none)",
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m lanechange.bench.jobs", description=__doc__)
    add_arguments(parser)
    sys.exit(run(parser.parse_args()))
