"""MOBIL lane-change decisions with the SPEC §2 safety checks."""

from __future__ import annotations

import math

import numpy as np

from core.idm import max_safe_acc
from core.jit import kernel
from core.lanes import centre_neighbours, idm_behind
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


@kernel
def side_incentive(
    s: np.ndarray, c: int, d: int, pv: np.ndarray, a_c: float, old_gain: float, nl: int, nf: int
) -> float:
    """MOBIL incentive of car c (at a lane centre) for moving to side d (+1 left, -1 right); -inf when unsafe.

    nl / nf are the new leader and new follower in the target lane (-1 when missing); old_gain = a_o~ - a_o.
    """
    lane = s[Y, c] + d
    if lane < 1.0 - 1e-9 or lane > pv[P_N_LANES] + 1e-9:
        return NEG_INF
    dt = pv[P_DT]
    l_car = pv[P_LCAR]
    free = pv[P_FREE_GAP]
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
    return a_c_new - a_c + s[TH0 + POLITE, c] * (a_n_new - a_n + old_gain)


@kernel
def mobil_direction(s: np.ndarray, c: int, pv: np.ndarray) -> int:
    """Lane-change decision of a human car at a lane centre: +1 left, -1 right, 0 keep (SPEC §2 MOBIL)."""
    nb = np.empty(6, dtype=np.int64)
    centre_neighbours(s, c, nb)
    return mobil_from_neighbours(s, c, pv, nb)


@kernel
def mobil_from_neighbours(s: np.ndarray, c: int, pv: np.ndarray, nb: np.ndarray) -> int:
    """MOBIL decision given the neighbours found by core.lanes.centre_neighbours."""
    lead_c = nb[0]
    old_f = nb[1]
    if nb[0] < 0 and nb[1] < 0 and nb[2] < 0 and nb[3] < 0 and nb[4] < 0 and nb[5] < 0:
        return 0
    l_car = pv[P_LCAR]
    free = pv[P_FREE_GAP]
    a_c = idm_behind(s, c, lead_c, l_car, free)
    old_gain = 0.0
    if old_f >= 0:
        old_gain = idm_behind(s, old_f, lead_c, l_car, free) - idm_behind(s, old_f, c, l_car, free)
    left = side_incentive(s, c, 1, pv, a_c, old_gain, nb[2], nb[3])
    right = side_incentive(s, c, -1, pv, a_c, old_gain, nb[4], nb[5])
    thr = s[TH0 + A_THR, c]
    if left >= right:
        return 1 if left > thr else 0
    return -1 if right > thr else 0
