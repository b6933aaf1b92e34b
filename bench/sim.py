"""Simulator benchmark (issue 2 item 8): `lanechange bench sim [--json] [--peer PYTHON] [--quick]`.

Measured in one run, on one core (numba threads = 1) except `batch5000_ms_all_threads`; every figure is the best of
several repetitions (the least disturbed by other processes):

- rollout_step_us: µs per scene step inside a compiled heuristic rollout (policy, random draws, step with entry and
  exits) from scenes that start with 10 other cars;
- python_step_us: µs per `LaneChangeModel.step` called from Python on such a scene;
- batch5000_ms_1thread / batch5000_ms_all_threads: ms per shared-state batch step (core.batch.step_shared,
  K = 5000 behaviour matrices on one 10-car scene), single-threaded and on all of numba's threads (the filter's own
  pass, core.batch.step_particles with its weighing, is in `bench plan`'s filter updates);
- oracle_step_us: µs per step of the pure-Python oracle (core.testing.reference) on the same scene;
- speedup_vs_oracle: oracle_step_us / python_step_us (both a single step called from Python);
- heuristic_episode_ms: ms per whole heuristic-policy episode: seeding, the 200-step warm-up and the episode;
- peer_vehicle_steps_ratio (with --peer): our vehicle-steps per second over highway-env's, both per 0.75 s of
  simulated time (highway-env's pure traffic simulation, `road.act(); road.step(dt)`, from
  bench/peer_highway_env.py --quick run by the given interpreter).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numba
import numpy as np

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.actions import heuristic_pick
from lanechange.core.batch import draw_batch_randoms, step_shared
from lanechange.core.copula import sample_theta
from lanechange.core.jit import kernel
from lanechange.core.model import LaneChangeModel
from lanechange.core.rng import EpisodeStreams
from lanechange.core.rollout import POLICY_HEURISTIC, run_policy_episode
from lanechange.core.scene import initial_state
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State
from lanechange.core.step import N_WORK, draw_step_randoms, step_core
from lanechange.core.testing.reference import reference_step

PEER_SCRIPT = Path(__file__).resolve().with_name("peer_highway_env.py")
DENSE_RHO = 0.75
"""The ρ of the dense scenes whose rollouts bench sim, bench phases and bench compare time."""
ROLLOUT_DEPTH = 10
"""Steps per timed heuristic rollout (bench sim, bench phases, bench compare)."""
TARGETS = {
    "rollout_step_us": 2.0,
    "python_step_us": 5.0,
    "batch5000_ms_1thread": 5.0,
    "heuristic_episode_ms": 2.0,
}


def dense_scene(settings: ModelSettings, rng: np.random.Generator, n_cars: int = 10, min_gap: float = 22.0) -> State:
    """A scene (SPEC §1) with n_cars other cars at lane centres, >= min_gap apart in a lane, at 27-33 m/s."""
    st = State.empty(settings)
    theta = sample_theta(settings, n_cars, rng)
    placed = [(settings.ego_x, 1.0)]
    k = 0
    while k < n_cars:
        x = float(rng.uniform(0.0, settings.scene_length - 1e-6))
        y = float(rng.integers(1, settings.n_lanes + 1))
        if any(abs(x - px) < min_gap and py == y for px, py in placed):
            continue
        placed.append((x, y))
        i = k + 1
        st.data[P.X, i] = x
        st.data[P.Y, i] = y
        st.data[P.V, i] = rng.uniform(27.0, 33.0)
        st.data[P.PRES, i] = 1.0
        st.data[P.ID, i] = st.meta[P.M_NEXT_ID]
        st.meta[P.M_NEXT_ID] += 1
        st.data[P.TH0 :, i] = theta[k]
        k += 1
    return st


@kernel
def rollout_steps(pool: np.ndarray, metas: np.ndarray, pv: np.ndarray, rs: np.ndarray, depth: int) -> tuple[int, int]:
    """Heuristic rollouts (SPEC §7) of `depth` steps from every pool scene: the planners' rollout loop.

    Returns (steps, other-car steps) so the caller knows the traffic it measured.
    """
    C = pool.shape[2]
    a = np.empty((P.NF, C))
    b = np.empty((P.NF, C))
    ma = np.empty(P.N_META)
    mb = np.empty(P.N_META)
    rnd = np.empty(C + 10)
    info = np.empty(P.N_INFO)
    work = np.empty((N_WORK, C))
    th = np.empty(8)
    steps = 0
    cars = 0
    for q in range(pool.shape[0]):
        a[:, :] = pool[q]
        ma[:] = metas[q]
        for _ in range(depth):
            for i in range(1, C):
                if a[P.PRES, i] > 0.5:
                    cars += 1
            _, ax, ay = heuristic_pick(a, pv)
            draw_step_randoms(rs, rnd, C)
            step_core(a, ma, ax, ay, False, rnd, pv, b, mb, info, work, th)
            a, b = b, a
            ma, mb = mb, ma
            steps += 1
    return steps, cars


def _best(fn, reps: int) -> float:
    """Best wall time of `reps` calls of fn() (seconds)."""
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def measure(quick: bool = False) -> tuple[dict[str, float], dict[str, Any]]:
    """The benchmark figures (issue 2 item 8) and some context (traffic, threads)."""
    settings = ModelSettings(rho=DENSE_RHO)
    model = LaneChangeModel(settings)
    pv = model.pv
    C = settings.capacity
    rng = np.random.default_rng(2024)
    all_threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        n_pool = 40 if quick else 400
        scenes = [dense_scene(settings, rng) for _ in range(n_pool)]
        pool = np.stack([s.data for s in scenes])
        metas = np.stack([s.meta for s in scenes])
        depth = ROLLOUT_DEPTH
        with pcg64.kernel_state(rng) as rs:  # the rollouts draw rng's stream (core.pcg64)
            rollout_steps(pool[:2], metas[:2], pv, rs, 2)  # compile / load
            counts = rollout_steps(pool, metas, pv, rs, depth)
            t = _best(lambda: rollout_steps(pool, metas, pv, rs, depth), 3 if quick else 15)
        rollout_us = 1e6 * t / counts[0]
        mean_cars = counts[1] / counts[0]

        st = scenes[0]
        action = model.heuristic(st)
        out = st.copy()
        n_py = 2000
        model.step(st, action, rng)

        def python_steps() -> None:
            for _ in range(n_py):
                model.step(st, action, rng)

        python_us = 1e6 * _best(python_steps, 3 if quick else 30) / n_py  # short repetitions: the best is undisturbed
        del out

        K = 5000
        thetas = np.empty((K, C, 8))
        thetas[:, 1:] = sample_theta(settings, K * (C - 1), rng).reshape(K, C - 1, 8)
        thetas[:, 0] = st.theta[0]
        rnd = draw_batch_randoms(rng, K, C)
        res = step_shared(st.data, st.meta, thetas, 0.0, 0, rnd, pv, parallel=False)
        reps = 5 if quick else 25
        batch1 = 1e3 * _best(
            lambda: step_shared(st.data, st.meta, thetas, 0.0, 0, rnd, pv, parallel=False, out=res), reps
        )
        numba.set_num_threads(all_threads)
        step_shared(st.data, st.meta, thetas, 0.0, 0, rnd, pv, parallel=True, out=res)
        batch_all = 1e3 * _best(
            lambda: step_shared(st.data, st.meta, thetas, 0.0, 0, rnd, pv, parallel=True, out=res), reps
        )
        numba.set_num_threads(1)

        mask, acc, lat = model.actions(st)
        r1 = np.concatenate([rng.random(C), rng.standard_normal(10)])
        n_or = 50 if quick else 400

        def oracle_steps() -> None:
            for _ in range(n_or):
                reference_step(st.data, st.meta, float(acc[action]), int(lat[action]), False, r1, pv)

        oracle_us = 1e6 * _best(oracle_steps, 3) / n_or

        rec = np.empty(10)
        n_ep = 50 if quick else 100
        streams0 = EpisodeStreams.from_seed(0)
        s0 = initial_state(settings, streams0.scene)
        run_policy_episode(s0.data, s0.meta, pv, streams0.world, POLICY_HEURISTIC, rec)
        ep_steps = [0]

        def episodes() -> None:
            total = 0
            for seed in range(n_ep):
                streams = EpisodeStreams.from_seed(seed)
                s = initial_state(settings, streams.scene)
                run_policy_episode(s.data, s.meta, pv, streams.world, POLICY_HEURISTIC, rec)
                total += int(rec[1])
            ep_steps[0] = total

        episode_ms = 1e3 * _best(episodes, 3 if quick else 15) / n_ep
    finally:
        numba.set_num_threads(all_threads)
    figures = {
        "rollout_step_us": rollout_us,
        "python_step_us": python_us,
        "batch5000_ms_1thread": batch1,
        "batch5000_ms_all_threads": batch_all,
        "oracle_step_us": oracle_us,
        "speedup_vs_oracle": oracle_us / python_us,
        "heuristic_episode_ms": episode_ms,
    }
    context = {
        "rollout_mean_other_cars": mean_cars,
        "python_step_other_cars": int(st.present[1:].sum()),
        "threads": all_threads,
        "heuristic_episode_mean_steps": ep_steps[0] / n_ep,
    }
    return figures, context


def peer_ratio(python: str, rollout_us: float, mean_cars: float, timeout: float = 900.0) -> tuple[float | None, str]:
    """Our vehicle-steps/s over highway-env's, per 0.75 s simulated (issue 2 item 8); (None, reason) if not run."""
    if not PEER_SCRIPT.exists():
        return None, f"peer script not found at {PEER_SCRIPT}"
    try:
        proc = subprocess.run(
            [python, str(PEER_SCRIPT), "--quick"], capture_output=True, text=True, timeout=timeout, check=False
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return None, f"could not run {python}: {exc}"
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return None, f"{python} {PEER_SCRIPT.name} failed ({last}); install highway-env==1.12.1 for it"
    try:
        out = json.loads(proc.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        return None, "the peer printed no JSON line"
    results = out["results"]
    exact = [r for r in results if abs(r["sim_seconds_per_env_step"] - 0.75) < 1e-9]
    r = (exact or results)[0]
    # vehicle sub-steps per second of the bare traffic simulation, turned into vehicle-0.75 s steps per second
    peer = r["vehicle_substeps_per_s_road_only"] / (0.75 * r["simulation_frequency_hz"])
    ours = (1.0 + mean_cars) * 1e6 / rollout_us
    return (
        ours / peer,
        f"highway-env {out['versions'].get('highway-env')}, config {r['config']}: {peer:.0f} vs {ours:.0f}",
    )


def run(args: Any) -> int:
    """Entry point of `lanechange bench sim` (issue 2 item 8)."""
    figures, context = measure(quick=bool(getattr(args, "quick", False)))
    peer = getattr(args, "peer", None)
    note = ""
    if peer:
        ratio, note = peer_ratio(peer, figures["rollout_step_us"], context["rollout_mean_other_cars"])
        figures["peer_vehicle_steps_ratio"] = ratio
        if ratio is None:
            print(f"bench sim: peer skipped: {note}", file=sys.stderr)
    if getattr(args, "json", False):
        print(json.dumps(figures))
        return 0
    for key, value in figures.items():
        if value is None:
            continue
        target = TARGETS.get(key)
        mark = "" if target is None else f"   (target <= {target:g}: {'ok' if value <= target else 'MISSED'})"
        print(f"{key:>26}: {value:10.3f}{mark}")
    print(
        f"rollout scenes: {context['rollout_mean_other_cars']:.2f} other cars per step on average (10 at the start); "
        f"all threads = {context['threads']}; heuristic episodes: {context['heuristic_episode_mean_steps']:.1f} "
        "steps after the 200-step warm-up"
    )
    if note:
        print(f"peer: {note}")
    return 0
