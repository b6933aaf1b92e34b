"""Scene entry of new cars at the back or front in the lane with the largest clearance (SPEC §4)."""

from __future__ import annotations

import math

import numpy as np

from lanechange.core.arrays import stack_indices
from lanechange.core.copula import phi, theta_from_normals
from lanechange.core.idm import s_star
from lanechange.core.jit import internal_kernel, kernel
from lanechange.core.lanes import occupies
from lanechange.core.params import (
    A_MAX,
    B_COMF,
    ID,
    M_NEXT_ID,
    N_THETA,
    P_LCAR,
    P_N_LANES,
    P_NMAX,
    P_SCENE_LEN,
    P_SIGMA_VEL,
    P_SQRT_1MRHO,
    P_SQRT_RHO,
    P_TH_HI,
    P_TH_LO,
    PRES,
    S0,
    T_GAP,
    TH0,
    V0,
    YD,
    Z_COMMON,
    Z_SPEED,
    Z_THETA,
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


@internal_kernel
def theta_component(z: np.ndarray, pv: np.ndarray, k: int) -> float:
    """Parameter k of the car drawn from the 9 copula normals z (the k-th entry of core.copula.theta_from_normals)."""
    lo = pv[P_TH_LO + k]
    return lo + phi(pv[P_SQRT_RHO] * z[Z_COMMON] + pv[P_SQRT_1MRHO] * z[Z_THETA + k]) * (pv[P_TH_HI + k] - lo)


@internal_kernel
def try_entry(s: np.ndarray, meta: np.ndarray, z: np.ndarray, pv: np.ndarray, th: np.ndarray) -> int:
    """Generate one car from the 10 normals z (9 copula, 1 speed) and place it; returns its slot or -1 (SPEC §4).

    Same result as taking lane_clearance of every lane; one scan finds each lane's rearmost (or foremost) car, and
    the new car's parameters are computed only as far as they are needed.
    """
    C = s.shape[1]
    count = 0
    free = -1
    for j in range(1, C):
        if s[PRES, j] > 0.5:
            count += 1
        elif free < 0:
            free = j
    if count >= pv[P_NMAX] or free < 0:
        return -1
    v_new = max(theta_component(z, pv, V0) + pv[P_SIGMA_VEL] * z[Z_SPEED], 0.0)
    back = v_new > s[V, 0]
    n_lanes = int(pv[P_N_LANES])
    # ext[lane]: the slot of the car occupying `lane` nearest the entry end (-1: empty lane).
    ext = stack_indices(n_lanes + 2)
    for lane in range(n_lanes + 2):
        ext[lane] = -1
    for j in range(C):
        if s[PRES, j] < 0.5:
            continue
        y = s[Y, j]
        xj = s[X, j]
        for lane in range(max(int(math.floor(y + 1e-9)), 1), min(int(math.ceil(y - 1e-9)), n_lanes) + 1):
            b = ext[lane]
            if b < 0 or (back and xj < s[X, b]) or (not back and xj > s[X, b]):
                ext[lane] = j
    l_car = pv[P_LCAR]
    have = False
    n_s0 = n_t = n_a = n_b = 0.0
    best = -math.inf
    best_lane = -1
    for lane in range(1, n_lanes + 1):  # strict > : ties go to the lowest lane
        b = ext[lane]
        if b < 0:
            c = math.inf
        elif back:
            if not have:
                n_s0 = theta_component(z, pv, S0)
                n_t = theta_component(z, pv, T_GAP)
                n_a = theta_component(z, pv, A_MAX)
                n_b = theta_component(z, pv, B_COMF)
                have = True
            c = s[X, b] - l_car - s_star(v_new, v_new - s[V, b], n_s0, n_t, n_a, n_b)
        else:
            vb = s[V, b]
            need = s_star(vb, vb - v_new, s[TH0 + S0, b], s[TH0 + T_GAP, b], s[TH0 + A_MAX, b], s[TH0 + B_COMF, b])
            c = pv[P_SCENE_LEN] - (s[X, b] + l_car) - need
        if c > best:
            best = c
            best_lane = lane
    if not best > 0.0:
        return -1
    theta_from_normals(z, pv, th)
    s[X, free] = 0.0 if back else pv[P_SCENE_LEN]
    s[Y, free] = float(best_lane)
    s[V, free] = v_new
    s[YD, free] = 0.0
    s[PRES, free] = 1.0
    s[ID, free] = meta[M_NEXT_ID]
    meta[M_NEXT_ID] += 1.0
    for k in range(N_THETA):
        s[TH0 + k, free] = th[k]
    return free
