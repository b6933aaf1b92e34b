"""Where a rollout step's time goes (issue 20, item 2): `lanechange bench phases [--json] [--quick]`.

The heuristic rollouts of `bench sim` (scenes of 10 other cars, 10 steps each) are recorded once: every step's input
state, meta, random numbers, the heuristic's action, the neighbour tables and the step's output.  Each phase is then
timed over the recorded inputs in a compiled loop on one thread, best of several repetitions:

- policy: ``core.actions.heuristic_pick``; randoms: ``core.step.draw_step_randoms``;
- neighbours: ``core.lanes.build_tables``;
- IDM, MOBIL, coordination, kinematics and exits: ``core.step.step_physics``, split by compiling variants of its own
  source with blocks removed (bench-only copies, never used for results): MOBIL = the full kernel minus the one without
  the MOBIL block; coordination = that minus the one also without coordination; IDM (leader, IDM, crash-free cap,
  noise) = that minus the one also without the acceleration block; kinematics and exits = what is left;
- entry: ``core.entry.try_entry`` (minus the copy of its input); reward and termination: ``core.step.finish_step``.

A removed block changes what follows it a little (no MOBIL: no lane changes to coordinate or move), so the split is
an estimate; ``step_core_us`` (the chained step) and ``rollout_step_us`` (policy, randoms and step, as ``bench sim``)
are timed whole, and ``glue_us`` is the chained step minus its phases (calls, copies).
"""

from __future__ import annotations

import inspect
import json
import sys
import time
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numba import njit

from lanechange.bench.sim import DENSE_RHO, ROLLOUT_DEPTH, dense_scene
from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core import step as step_module
from lanechange.core.actions import heuristic_pick
from lanechange.core.entry import try_entry
from lanechange.core.jit import KERNEL_OPTIONS
from lanechange.core.lanes import build_tables, table_shape
from lanechange.core.model import LaneChangeModel
from lanechange.core.settings import ModelSettings
from lanechange.core.step import draw_step_randoms, finish_step, step_core, step_physics

DEPTH = ROLLOUT_DEPTH  # steps per recorded rollout, as bench sim
POOL_SCENES = 40  # scenes per timed pool: 400 recorded steps, about 2 MB, stay in cache
POOLS, POOLS_QUICK = 10, 1
TARGET_ROLLOUT_STEP_US = 1.1  # issue 20, item 2
REPEATS, REPEATS_QUICK = 15, 3
BLOCKS = {
    # name: (first line's text, text of the line after the block); both are stripped lines of step_physics' source
    "mobil": ("# MOBIL (SPEC §2) for a human car at a lane centre, written out with scalar IDM calls: numba charges",
              "if not ego_idm:"),
    "coordination": ("# Coordination: consecutive front-to-back pairs of starters within two lanes; the rear one "
                     "yields.", "# Kinematics, lane-change progress, the section moving with the ego, exits and hard "
                     "brakes."),
    "acceleration": ("# Each car's leader (the nearer of two lanes' when mid-change), gathered.",
                     "# Lateral decisions, on the current state."),
}  # fmt: skip


def physics_without(*blocks: str) -> Callable:
    """step_physics compiled from its own source with `blocks` (BLOCKS) cut out, in core.step's namespace."""
    lines = inspect.getsource(step_physics.py_func).splitlines()
    lines = [ln for ln in lines if not ln.startswith("@")]
    for name in blocks:
        first, after = BLOCKS[name]
        starts = [k for k, ln in enumerate(lines) if ln.strip() == first]
        if len(starts) != 1:
            raise RuntimeError(f"bench phases: the {name} block of step_physics was not found; update BLOCKS")
        a = starts[0]
        b = next(k for k in range(a + 1, len(lines)) if lines[k].strip() == after)
        del lines[a:b]
    namespace = dict(step_module.__dict__)
    exec(compile("\n".join(lines), f"<step_physics without {', '.join(blocks)}>", "exec"), namespace)  # noqa: S102
    return njit(**KERNEL_OPTIONS)(namespace["step_physics"])


@njit(**KERNEL_OPTIONS)
def step_scratch(C: int):  # noqa: ANN201
    """A step's output state and meta, info, work rows and theta scratch, for C car slots."""
    return np.empty((P.NF, C)), np.empty(P.N_META), np.empty(P.N_INFO), np.empty((3, C)), np.empty(P.N_THETA)


@njit(**KERNEL_OPTIONS)
def record(pool, metas, pv, rs, depth, S, M, R, A, TAB, NT, S2, M2, HARD, DIR):  # noqa: ANN001, ANN201
    """Run the heuristic rollouts, keeping each step's inputs (S, M, R, A = acc, lat), tables and physics output."""
    C = pool.shape[2]
    b, mb, info, work, th = step_scratch(C)
    a, ma = np.empty_like(b), np.empty_like(mb)
    n_lanes = int(pv[P.P_N_LANES])
    k = 0
    for q in range(pool.shape[0]):
        a[:, :] = pool[q]
        ma[:] = metas[q]
        for _ in range(depth):
            _, ax, ay = heuristic_pick(a, pv)
            draw_step_randoms(rs, R[k], C)
            S[k] = a
            M[k] = ma
            A[k, 0] = ax
            A[k, 1] = ay
            NT[k] = build_tables(a, n_lanes, TAB[k])
            S2[k] = a  # behaviour rows as step_core leaves them; step_physics writes the physical rows
            HARD[k] = step_physics(
                a, a, P.TH0, TAB[k], NT[k], ma, ax, ay, False, R[k], pv, S2[k], M2[k], work[0], work[1], work[2]
            )
            DIR[k] = work[1, 0]
            step_core(a, ma, ax, ay, False, R[k], pv, b, mb, info, work, th)
            a, b = b, a
            ma, mb = mb, ma
            k += 1
    return k


@njit(**KERNEL_OPTIONS)
def time_policy(S, pv):  # noqa: ANN001, ANN201
    acc = 0.0
    for k in range(S.shape[0]):
        _, ax, ay = heuristic_pick(S[k], pv)
        acc += ax + ay
    return acc


@njit(**KERNEL_OPTIONS)
def time_randoms(rs, R):  # noqa: ANN001, ANN201
    C = R.shape[1] - 10
    for k in range(R.shape[0]):
        draw_step_randoms(rs, R[k], C)
    return R[0, 0]


@njit(**KERNEL_OPTIONS)
def time_tables(S, TAB, pv):  # noqa: ANN001, ANN201
    n_lanes = int(pv[P.P_N_LANES])
    total = 0
    for k in range(S.shape[0]):
        total += build_tables(S[k], n_lanes, TAB[k])
    return total


@njit(**KERNEL_OPTIONS)
def time_physics(fn, S, M, R, A, TAB, NT, pv, S2, M2):  # noqa: ANN001, ANN201
    C = S.shape[2]
    work = np.empty((3, C))
    total = 0
    for k in range(S.shape[0]):
        s = S[k]
        total += fn(
            s, s, P.TH0, TAB[k], NT[k], M[k], A[k, 0], int(A[k, 1]), False, R[k], pv, S2[k], M2[k],
            work[0], work[1], work[2],
        )  # fmt: skip
    return total


@njit(**KERNEL_OPTIONS)
def time_entry(S2, M2, R, pv, enter):  # noqa: ANN001, ANN201
    C = S2.shape[2]
    s2 = np.empty_like(S2[0])
    m2 = np.empty_like(M2[0])
    th = np.empty(P.N_THETA)
    total = 0
    for k in range(S2.shape[0]):
        s2[:, :] = S2[k]
        m2[:] = M2[k]
        if enter and pv[P.P_ENTRY] > 0.5:
            total += try_entry(s2, m2, R[k, C:], pv, th)
    return total


@njit(**KERNEL_OPTIONS)
def time_finish(S, S2, M2, HARD, DIR, pv):  # noqa: ANN001, ANN201
    info = np.empty(P.N_INFO)
    total = 0.0
    for k in range(S.shape[0]):
        finish_step(S[k, P.Y, 0], S2[k], M2[k], pv, HARD[k], DIR[k], -1, info)
        total += info[P.I_REWARD]
    return total


@njit(**KERNEL_OPTIONS)
def time_step(S, M, R, A, pv):  # noqa: ANN001, ANN201
    b, mb, info, work, th = step_scratch(S.shape[2])
    total = 0.0
    for k in range(S.shape[0]):
        step_core(S[k], M[k], A[k, 0], int(A[k, 1]), False, R[k], pv, b, mb, info, work, th)
        total += info[P.I_REWARD]
    return total


@njit(**KERNEL_OPTIONS)
def time_rollout(S, M, pv, rs, depth):  # noqa: ANN001, ANN201
    """The rollout loop of bench sim from the recorded start states (every depth-th one)."""
    C = S.shape[2]
    b, mb, info, work, th = step_scratch(C)
    a, ma = np.empty_like(b), np.empty_like(mb)
    rnd = np.empty(P.n_rand(C))
    total = 0.0
    for q in range(0, S.shape[0], depth):
        a[:, :] = S[q]
        ma[:] = M[q]
        for _ in range(depth):
            _, ax, ay = heuristic_pick(a, pv)
            draw_step_randoms(rs, rnd, C)
            step_core(a, ma, ax, ay, False, rnd, pv, b, mb, info, work, th)
            total += info[P.I_REWARD]
            a, b = b, a
            ma, mb = mb, ma
    return total


def _best_us(fn: Callable[[], Any], steps: int, repeats: int) -> float:
    """Best µs per step of `repeats` calls of fn() over `steps` recorded steps (fn is called once first to compile)."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return 1e6 * best / steps


def _profile_pool(scenes: list[Any], pv: np.ndarray, rng: np.random.Generator, repeats: int) -> dict[str, Any]:
    """Record the rollouts of one pool of scenes and time every phase over them (µs per step)."""
    pool = np.stack([s.data for s in scenes])
    metas = np.stack([s.meta for s in scenes])
    with pcg64.kernel_state(rng) as rs:  # the kernels draw rng's stream (core.pcg64)
        return _time_pool(pool, metas, pv, rs, repeats)


def _time_pool(pool: np.ndarray, metas: np.ndarray, pv: np.ndarray, rs: np.ndarray, repeats: int) -> dict[str, Any]:
    """_profile_pool's work, drawing from the PCG64 kernel state rs."""
    C = pool.shape[2]
    K = pool.shape[0] * DEPTH
    rows, cols = table_shape(int(pv[P.P_N_LANES]), C)
    S, S2 = np.empty((K, P.NF, C)), np.empty((K, P.NF, C))
    M, M2 = np.empty((K, P.N_META)), np.empty((K, P.N_META))
    R = np.empty((K, P.n_rand(C)))
    A = np.empty((K, 2))
    TAB = np.empty((K, rows, cols), dtype=np.int64)
    NT = np.empty(K, dtype=np.int64)
    HARD = np.empty(K, dtype=np.int64)
    DIR = np.empty(K)
    record(pool, metas, pv, rs, DEPTH, S, M, R, A, TAB, NT, S2, M2, HARD, DIR)
    out_s, out_m, r_scratch, tab_scratch = S2.copy(), M2.copy(), R.copy(), TAB.copy()  # written by the timed loops
    phys = {
        name: _best_us(lambda fn=fn: time_physics(fn, S, M, R, A, TAB, NT, pv, out_s, out_m), K, repeats)
        for name, fn in _VARIANTS.items()
    }
    entry_copy = _best_us(lambda: time_entry(S2, M2, R, pv, False), K, repeats)
    phases = {
        "policy": _best_us(lambda: time_policy(S, pv), K, repeats),
        "randoms": _best_us(lambda: time_randoms(rs, r_scratch), K, repeats),
        "neighbours": _best_us(lambda: time_tables(S, tab_scratch, pv), K, repeats),
        "idm": phys["no_mobil_coord"] - phys["no_mobil_coord_acc"],
        "mobil": phys["full"] - phys["no_mobil"],
        "coordination": phys["no_mobil"] - phys["no_mobil_coord"],
        "kinematics_exits": phys["no_mobil_coord_acc"],
        "entry": max(_best_us(lambda: time_entry(S2, M2, R, pv, True), K, repeats) - entry_copy, 0.0),
        "reward_termination": _best_us(lambda: time_finish(S, S2, M2, HARD, DIR, pv), K, repeats),
    }
    return {
        "steps": K,
        "other_cars": float((S[:, P.PRES, 1:] > 0.5).sum()),
        "phases": phases,
        "physics": phys,
        "step_core": _best_us(lambda: time_step(S, M, R, A, pv), K, repeats),
        "rollout": _best_us(lambda: time_rollout(S, M, pv, rs, DEPTH), K, repeats),
    }


_VARIANTS: dict[str, Callable] = {}


def measure(quick: bool = False) -> dict[str, Any]:
    """The phase profile (module docstring) as a JSON-ready dict: pools of POOL_SCENES scenes (their recorded steps
    stay in cache, as a rollout's do), each timed on its own, then averaged."""
    settings = ModelSettings(rho=DENSE_RHO)
    pv = LaneChangeModel(settings).pv
    rng = np.random.default_rng(2024)
    repeats = REPEATS_QUICK if quick else REPEATS
    if not _VARIANTS:
        _VARIANTS.update(
            full=step_physics,
            no_mobil=physics_without("mobil"),
            no_mobil_coord=physics_without("mobil", "coordination"),
            no_mobil_coord_acc=physics_without("mobil", "coordination", "acceleration"),
        )
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        pools = [
            _profile_pool([dense_scene(settings, rng) for _ in range(POOL_SCENES)], pv, rng, repeats)
            for _ in range(POOLS_QUICK if quick else POOLS)
        ]
    finally:
        numba.set_num_threads(threads)

    def mean(get: Callable[[dict[str, Any]], float]) -> float:
        return sum(get(p) for p in pools) / len(pools)

    phases = {k: mean(lambda p, k=k: p["phases"][k]) for k in pools[0]["phases"]}
    step_us = mean(lambda p: p["step_core"])
    in_step = ("neighbours", "idm", "mobil", "coordination", "kinematics_exits", "entry", "reward_termination")
    total = sum(phases.values())
    return {
        "steps": sum(p["steps"] for p in pools),
        "mean_other_cars": sum(p["other_cars"] for p in pools) / sum(p["steps"] for p in pools),
        "phase_us": phases,
        "phase_share": {k: v / total for k, v in phases.items()},
        "physics_variant_us": {k: mean(lambda p, k=k: p["physics"][k]) for k in pools[0]["physics"]},
        "step_core_us": step_us,
        "glue_us": step_us - sum(phases[k] for k in in_step),
        "rollout_step_us": mean(lambda p: p["rollout"]),
        "target_rollout_step_us": TARGET_ROLLOUT_STEP_US,
    }


def run(args: Any) -> int:
    """Entry point of `lanechange bench phases`."""
    res = measure(quick=bool(getattr(args, "quick", False)))
    if getattr(args, "json", False):
        print(json.dumps(res))
        return 0
    print(json.dumps(res, indent=1))
    shares = ", ".join(f"{k} {100 * v:.0f}%" for k, v in sorted(res["phase_share"].items(), key=lambda kv: -kv[1]))
    print(f"rollout step {res['rollout_step_us']:.2f} µs (target 1.1): {shares}", file=sys.stderr)
    return 0
