"""Scene entry of new cars at the back or front in the lane with the largest clearance (SPEC §4)."""

from __future__ import annotations

import math

import numpy as np

from core.copula import theta_from_normals
from core.idm import s_star
from core.jit import kernel
from core.lanes import occupies
from core.params import (
    A_MAX,
    B_COMF,
    ID,
    M_NEXT_ID,
    P_LCAR,
    P_N_LANES,
    P_NMAX,
    P_SCENE_LEN,
    P_SIGMA_VEL,
    PRES,
    S0,
    T_GAP,
    TH0,
    V0,
    YD,
    V,
    X,
    Y,
)


@kernel
def lane_clearance(s: np.ndarray, lane: float, back: bool, v_new: float, th: np.ndarray, pv: np.ndarray) -> float:
    """Clearance for a new car entering `lane` at the back (x = 0) or front (x = scene length); +inf if empty."""
    xs = s[X]
    ys = s[Y]
    ps = s[PRES]
    best = -1
    bx = 0.0
    for j in range(s.shape[1]):
        if ps[j] < 0.5 or not occupies(ys[j], lane):
            continue
        xj = xs[j]
        if best < 0 or (back and xj < bx) or (not back and xj > bx):
            best = j
            bx = xj
    if best < 0:
        return math.inf
    l_car = pv[P_LCAR]
    vj = s[V, best]
    if back:
        need = s_star(v_new, v_new - vj, th[S0], th[T_GAP], th[A_MAX], th[B_COMF])
        return s[X, best] - l_car - need
    need = s_star(vj, vj - v_new, s[TH0 + S0, best], s[TH0 + T_GAP, best], s[TH0 + A_MAX, best], s[TH0 + B_COMF, best])
    return pv[P_SCENE_LEN] - (s[X, best] + l_car) - need


@kernel
def try_entry(s: np.ndarray, meta: np.ndarray, z: np.ndarray, pv: np.ndarray, th: np.ndarray) -> int:
    """Generate one car from the 10 normals z (9 copula, 1 speed) and place it; returns its slot or -1."""
    count = 0
    free = -1
    for j in range(1, s.shape[1]):
        if s[PRES, j] > 0.5:
            count += 1
        elif free < 0:
            free = j
    if count >= pv[P_NMAX] or free < 0:
        return -1
    theta_from_normals(z, pv, th)
    v_new = max(th[V0] + pv[P_SIGMA_VEL] * z[9], 0.0)
    back = v_new > s[V, 0]
    best = -math.inf
    best_lane = -1
    for k in range(int(pv[P_N_LANES])):
        c = lane_clearance(s, float(k + 1), back, v_new, th, pv)
        if c > best:
            best = c
            best_lane = k + 1
    if not best > 0.0:
        return -1
    s[X, free] = 0.0 if back else pv[P_SCENE_LEN]
    s[Y, free] = float(best_lane)
    s[V, free] = v_new
    s[YD, free] = 0.0
    s[PRES, free] = 1.0
    s[ID, free] = meta[M_NEXT_ID]
    meta[M_NEXT_ID] += 1.0
    for k in range(8):
        s[TH0 + k, free] = th[k]
    return free
