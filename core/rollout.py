"""Compiled heuristic rollouts and whole policy episodes with independent safety checks (SPEC §5, §7)."""

from __future__ import annotations

import math

import numpy as np

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.actions import heuristic_choice, legal_actions
from lanechange.core.jit import kernel
from lanechange.core.lanes import at_centre
from lanechange.core.step import N_WORK, call_step_core, draw_step_randoms

POLICY_HEURISTIC = 0
POLICY_KEEP_LANE = 1
POLICIES = {"heuristic": POLICY_HEURISTIC, "keep-lane": POLICY_KEEP_LANE}

# Episode record written by run_policy_episode.
R_TERM, R_STEPS, R_DIST, R_NHARD, R_UNSAFE, R_MINV, R_CRASH, R_REVERSAL, R_RETURN, R_SUCCESS = range(10)
N_REC = 10


@kernel
def keep_lane_choice(mask: np.ndarray) -> int:
    """Keep the lane (lateral part 0) at acceleration 0, or the largest legal lower acceleration, else brake.

    Action N_LAT * i + LAT_KEEP keeps the lane at acceleration i - 1 (core.params' action layout, SPEC §5).
    """
    for i in range(1, -1, -1):
        if mask[P.N_LAT * i + P.LAT_KEEP]:
            return P.N_LAT * i + P.LAT_KEEP
    return P.BRAKE


@kernel
def choose(s: np.ndarray, pv: np.ndarray, policy: int, mask: np.ndarray, acc: np.ndarray, lat: np.ndarray) -> int:
    """Action index of a fixed ego policy; fills the legal mask and action accelerations."""
    legal_actions(s, pv, mask, acc, lat)
    if policy == POLICY_KEEP_LANE:
        return keep_lane_choice(mask)
    return heuristic_choice(s, pv, mask)


@kernel
def count_overlaps(s: np.ndarray, l_car: float) -> int:
    """Independent geometric crash check: pairs of 4 m x 2 m boxes (lanes 4 m apart) that overlap."""
    n = 0
    C = s.shape[1]
    for i in range(C):
        if s[P.PRES, i] < 0.5:
            continue
        for j in range(i + 1, C):
            if s[P.PRES, j] < 0.5:
                continue
            if abs(s[P.X, i] - s[P.X, j]) < l_car and abs(s[P.Y, i] - s[P.Y, j]) * 4.0 < 2.0:
                n += 1
    return n


@kernel
def count_reversals(s: np.ndarray, s2: np.ndarray) -> int:
    """Cars that jumped more than half a lane or left the road in s2, and human cars that were mid-change in s and
    paused or moved against their direction (the ego may pause or go back between lanes, SPEC §5)."""
    n = 0
    for i in range(s.shape[1]):
        if s[P.PRES, i] < 0.5 or s2[P.PRES, i] < 0.5 or s[P.ID, i] != s2[P.ID, i]:
            continue
        dy = s2[P.Y, i] - s[P.Y, i]
        if abs(dy) > 0.5 + 1e-6 or s2[P.Y, i] < 1.0 or s2[P.Y, i] > 4.0:
            n += 1
        elif i > 0 and not at_centre(s[P.Y, i]) and dy * s[P.YD, i] <= 0.0:
            n += 1
    return n


def run_policy_episode(
    s: np.ndarray, meta: np.ndarray, pv: np.ndarray, rng: np.random.Generator, policy: int, rec: np.ndarray
) -> None:
    """Run a fixed-policy episode from (s, meta) to termination with the world generator rng (numpy's PCG64),
    writing the SPEC §8 record fields into rec."""
    with pcg64.kernel_state(rng) as rs:
        policy_episode(s, meta, pv, rs, policy, rec)


@kernel
def policy_episode(
    s: np.ndarray, meta: np.ndarray, pv: np.ndarray, rs: np.ndarray, policy: int, rec: np.ndarray
) -> None:
    """run_policy_episode compiled, drawing from the PCG64 kernel state rs (core.pcg64)."""
    C = s.shape[1]
    a = s.copy()
    b = np.empty_like(s)
    ma = meta.copy()
    mb = np.empty_like(meta)
    rnd = np.empty(P.n_rand(C))
    info = np.empty(P.N_INFO)
    work = np.empty((N_WORK, C))
    th = np.empty(P.N_THETA)
    mask = np.empty(P.N_ACTIONS, dtype=np.bool_)
    acc = np.empty(P.N_ACTIONS)
    lat = np.empty(P.N_ACTIONS, dtype=np.int64)
    for k in range(N_REC):
        rec[k] = 0.0
    rec[R_MINV] = math.inf
    disc = 1.0
    while True:
        k = choose(a, pv, policy, mask, acc, lat)
        draw_step_randoms(rs, rnd, C)
        call_step_core(a, ma, acc[k], lat[k], False, rnd, pv, b, mb, info, work, th)
        rec[R_CRASH] += count_overlaps(b, pv[P.P_LCAR])
        rec[R_REVERSAL] += count_reversals(a, b)
        rec[R_NHARD] += info[P.I_NHARD]
        if info[P.I_UNSAFE] > 0.5:
            rec[R_UNSAFE] = 1.0
        rec[R_MINV] = min(rec[R_MINV], info[P.I_MINV])
        rec[R_RETURN] += disc * info[P.I_REWARD]
        disc *= pv[P.P_GAMMA]
        a, b = b, a
        ma, mb = mb, ma
        if info[P.I_TERM] != P.TERM_NONE:
            rec[R_TERM] = info[P.I_TERM]
            break
    rec[R_STEPS] = ma[P.M_STEPS]
    rec[R_DIST] = ma[P.M_DIST]
    rec[R_SUCCESS] = 1.0 if rec[R_TERM] == P.TERM_LANE else 0.0
