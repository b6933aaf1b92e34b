"""MOBIL lane-change decisions with the SPEC §2 safety checks."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from core.idm import max_safe_acc
from core.lanes import follower_in_lane, follower_shared, idm_behind, leader_in_lane, leader_shared
from core.params import (
    A_THR,
    B_SAFE,
    P_BMAX,
    P_DT,
    P_FREE_GAP,
    P_LCAR,
    P_N_LANES,
    POLITE,
    TH0,
    V,
    X,
    Y,
)

NEG_INF = -math.inf


@njit(cache=True)
def side_incentive(s: np.ndarray, c: int, d: int, pv: np.ndarray, a_c: float, lead_c: int, old_f: int) -> float:
    """MOBIL incentive of car c (at a lane centre) for moving to side d (+1 left, -1 right); -inf when unsafe."""
    lane = s[Y, c] + d
    if lane < 1.0 - 1e-9 or lane > pv[P_N_LANES] + 1e-9:
        return NEG_INF
    dt = pv[P_DT]
    l_car = pv[P_LCAR]
    free = pv[P_FREE_GAP]
    nl = leader_in_lane(s, c, lane, -1)
    nf = follower_in_lane(s, c, lane, -1)
    xc = s[X, c]
    vc = s[V, c]
    if nl >= 0:
        gap = s[X, nl] - xc - l_car
        if gap < 0.0 or gap + (s[V, nl] - vc) * dt < 0.0:
            return NEG_INF
        if max_safe_acc(gap, vc, s[V, nl], dt, pv[P_BMAX]) < -pv[P_BMAX]:
            return NEG_INF
    a_n = 0.0
    a_n_new = 0.0
    if nf >= 0:
        gap = xc - s[X, nf] - l_car
        if gap < 0.0 or gap + (vc - s[V, nf]) * dt < 0.0:
            return NEG_INF
        a_n = idm_behind(s, nf, nl, l_car, free)
        a_n_new = idm_behind(s, nf, c, l_car, free)
        if a_n_new < -s[TH0 + B_SAFE, c]:
            return NEG_INF
    a_c_new = idm_behind(s, c, nl, l_car, free)
    a_o = 0.0
    a_o_new = 0.0
    if old_f >= 0:
        a_o = idm_behind(s, old_f, c, l_car, free)
        a_o_new = idm_behind(s, old_f, lead_c, l_car, free)
    return a_c_new - a_c + s[TH0 + POLITE, c] * (a_n_new - a_n + a_o_new - a_o)


@njit(cache=True)
def mobil_direction(s: np.ndarray, c: int, pv: np.ndarray) -> int:
    """Lane-change decision of a human car at a lane centre: +1 left, -1 right, 0 keep (SPEC §2 MOBIL)."""
    lead_c = leader_shared(s, c)
    old_f = follower_shared(s, c)
    y = s[Y, c]
    if (
        lead_c < 0
        and old_f < 0
        and leader_in_lane(s, c, y + 1.0, -1) < 0
        and follower_in_lane(s, c, y + 1.0, -1) < 0
        and leader_in_lane(s, c, y - 1.0, -1) < 0
        and follower_in_lane(s, c, y - 1.0, -1) < 0
    ):
        return 0
    a_c = idm_behind(s, c, lead_c, pv[P_LCAR], pv[P_FREE_GAP])
    left = side_incentive(s, c, 1, pv, a_c, lead_c, old_f)
    right = side_incentive(s, c, -1, pv, a_c, lead_c, old_f)
    thr = s[TH0 + A_THR, c]
    if left >= right:
        return 1 if left > thr else 0
    return -1 if right > thr else 0
