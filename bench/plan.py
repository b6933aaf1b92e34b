"""Planner benchmark (issue 3): ms per decision of every planner at the SPEC budget, filter updates, POMCPOW at 10k."""

from __future__ import annotations

import json
import time
from typing import Any

import numba
import numpy as np

from lanechange.core.episode import Episode, EpisodeConfig
from lanechange.core.filters import FilterSettings, make_belief
from lanechange.core.filters.belief import AGGRESSIVENESS, JOINT
from lanechange.core.model import LaneChangeModel
from lanechange.core.planners import PlannerSettings, make_planner
from lanechange.core.settings import ModelSettings

SEARCH_PLANNERS = ("omniscient", "assume-normal", "naive-mdp", "mean-state-mdp", "qmdp", "pomcpow")


def decision_times(name: str, seeds: int, iterations: int, depth: int, rho: float) -> list[float]:
    """Planning ms for the initial scene of each seed (beliefs from the prior, as at an episode's start)."""
    ms = []
    for seed in range(seeds):
        ep = Episode(EpisodeConfig(planner=name, rho=rho, seed=seed, iterations=iterations, depth=depth))
        view = ep.state if ep.planner.needs_true_state else ep.state.observation()
        rng = np.random.default_rng(seed)
        t0 = time.perf_counter()
        ep.planner.plan(view, ep.belief, rng)
        ms.append((time.perf_counter() - t0) * 1e3)
    return ms


def dense_decisions(scenes: int, iterations: int, depth: int) -> dict[str, dict[str, float]]:
    """Median ms per decision in crowded scenes with 10 other cars (beliefs from the prior), for context."""
    from lanechange.bench.sim import dense_scene

    out = {}
    for name in SEARCH_PLANNERS:
        ms = []
        for k in range(scenes):
            st = ModelSettings(rho=0.0)
            model = LaneChangeModel(st)
            s = dense_scene(st, np.random.default_rng(100 + k), n_cars=10)
            planner = make_planner(name, model, PlannerSettings(iterations=iterations, depth=depth, collect_tree=False))
            belief = None
            if planner.belief_kind is not None:
                belief = make_belief(planner.belief_kind, st, s, np.random.default_rng(k))
            view = s if planner.needs_true_state else s.observation()
            t0 = time.perf_counter()
            planner.plan(view, belief, np.random.default_rng(k))
            ms.append((time.perf_counter() - t0) * 1e3)
        out[name] = {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90))}
    return out


def filter_ms(kind: str, repeats: int, parallel: bool = False) -> tuple[float, float, int]:
    """Median wall and CPU ms of one belief update in a scene with 10 other cars (bench.sim's dense scene).

    One belief is updated `repeats` times from the same scene, as an episode updates its belief every step; the
    first update, which also allocates the belief's scratch arrays, is not counted.  The CPU time (process_time, all
    threads together) is what the update costs where other processes share the cores and stretch the wall time.
    """
    from lanechange.bench.sim import dense_scene

    st = ModelSettings(rho=0.0 if kind == JOINT else 1.0)
    model = LaneChangeModel(st)
    rng = np.random.default_rng(0)
    s = dense_scene(st, rng, n_cars=10)
    b = make_belief(kind, st, s, rng, FilterSettings(parallel=parallel))
    a = model.heuristic(s)
    wall, cpu = [], []
    for _ in range(repeats + 1):
        r = model.step(s, a, rng)
        t0, c0 = time.perf_counter(), time.process_time()
        b.update(s.observation(), a, r.state.observation(), rng)
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return float(np.median(wall[1:])), float(np.median(cpu[1:])), len(s.others())


FILTER_REPEATS = 21


def filter_bench(repeats: int) -> dict[str, Any]:
    """Both filters' update on one thread (the default) and with the propagation on all of numba's threads
    (FilterSettings.parallel), in the same run: wall ms (`filter_*_ms*`) and CPU ms (`filter_*_cpu_ms*`)."""
    all_threads = numba.get_num_threads()
    out: dict[str, Any] = {"filter_threads": all_threads, "filter_repeats": repeats}
    for parallel, suffix in ((False, ""), (True, "_all_threads")):
        filter_ms(JOINT, 1, parallel)  # compile / load before timing
        for kind in (JOINT, AGGRESSIVENESS):
            wall, cpu, out["filter_cars"] = filter_ms(kind, repeats, parallel)
            out[f"filter_{kind}_ms{suffix}"] = wall
            out[f"filter_{kind}_cpu_ms{suffix}"] = cpu
    return out


def run_bench(seeds: int = 20, iterations: int = 1000, depth: int = 40) -> dict[str, Any]:
    """All measurements in one run, on one core."""
    for name in SEARCH_PLANNERS:  # compile / load caches before timing
        decision_times(name, 1, 20, 5, 0.0)
    out: dict[str, Any] = {"planners": {}}
    for name in SEARCH_PLANNERS:
        ms = decision_times(name, seeds, iterations, depth, 0.0)
        out["planners"][name] = {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90))}
    out["planners_dense10"] = dense_decisions(max(5, seeds // 2), iterations, depth)
    out.update(filter_bench(FILTER_REPEATS))
    ms10k = decision_times("pomcpow", max(3, seeds // 4), 10 * iterations, depth, 0.0)
    out["pomcpow_10k_median_ms"] = float(np.median(ms10k))
    t0 = time.perf_counter()
    rec = Episode(EpisodeConfig(planner="pomcpow", rho=0.0, seed=0, iterations=iterations, depth=depth)).run()
    out["pomcpow_episode_s"] = time.perf_counter() - t0
    out["pomcpow_episode_steps"] = rec["steps"]
    out["iterations"] = iterations
    out["depth"] = depth
    out["seeds"] = seeds
    return out


def run(args: Any) -> int:
    """Entry point of `lanechange bench plan`."""
    res = run_bench(seeds=getattr(args, "seeds", 20) or 20)
    if getattr(args, "json", False):
        print(json.dumps(res))
    else:
        for name, v in res["planners"].items():
            print(f"{name:>15}: median {v['median_ms']:.1f} ms, p90 {v['p90_ms']:.1f} ms")
        for k in (
            "filter_joint_ms",
            "filter_joint_cpu_ms",
            "filter_joint_ms_all_threads",
            "filter_joint_cpu_ms_all_threads",
            "filter_aggressiveness_ms",
            "filter_aggressiveness_cpu_ms",
            "filter_aggressiveness_ms_all_threads",
            "filter_aggressiveness_cpu_ms_all_threads",
            "pomcpow_10k_median_ms",
            "pomcpow_episode_s",
        ):
            print(f"{k}: {res[k]:.2f}")
    return 0


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser()
    p.add_argument("--json", action="store_true")
    p.add_argument("--seeds", type=int, default=20)
    raise SystemExit(run(p.parse_args()))
