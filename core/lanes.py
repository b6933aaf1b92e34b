"""Lane occupancy and neighbour search on a state array (SPEC §2 "Neighbours")."""

from __future__ import annotations

import math

import numpy as np

from core.idm import idm_acc
from core.jit import kernel
from core.params import A_MAX, B_COMF, PRES, S0, T_GAP, TH0, V0, V, X, Y


@kernel
def at_centre(y: float) -> bool:
    """A car is at a lane centre when y is (numerically) an integer."""
    return abs(y - math.floor(y + 0.5)) < 1e-6


@kernel
def share_lane(yi: float, yj: float) -> bool:
    """Two cars share a lane when |yi - yj| < 1 or one's ceiling equals the other's floor."""
    return (
        abs(yi - yj) < 1.0 - 1e-9
        or math.ceil(yi - 1e-9) == math.floor(yj + 1e-9)
        or math.ceil(yj - 1e-9) == math.floor(yi + 1e-9)
    )


@kernel
def occupies(y: float, lane: float) -> bool:
    """A car occupies every lane whose centre is less than one lane away (both lanes while mid-change)."""
    return abs(y - lane) < 1.0 - 1e-9


@kernel
def is_ahead(s: np.ndarray, j: int, i: int) -> bool:
    """Car j is ahead of car i (ties broken by slot so the order is strict)."""
    return s[X, j] > s[X, i] or (s[X, j] == s[X, i] and j < i)


@kernel
def leader_in_lane(s: np.ndarray, i: int, lane: float, skip: int) -> int:
    """Nearest car ahead of i occupying `lane`, ignoring slot `skip`; -1 if none."""
    best = -1
    for j in range(s.shape[1]):
        if j == i or j == skip or s[PRES, j] < 0.5 or not occupies(s[Y, j], lane):
            continue
        if is_ahead(s, j, i) and (best < 0 or s[X, j] < s[X, best]):
            best = j
    return best


@kernel
def follower_in_lane(s: np.ndarray, i: int, lane: float, skip: int) -> int:
    """Nearest car behind i occupying `lane`, ignoring slot `skip`; -1 if none."""
    best = -1
    for j in range(s.shape[1]):
        if j == i or j == skip or s[PRES, j] < 0.5 or not occupies(s[Y, j], lane):
            continue
        if is_ahead(s, i, j) and (best < 0 or s[X, j] > s[X, best]):
            best = j
    return best


@kernel
def leader_shared(s: np.ndarray, i: int) -> int:
    """Nearest car ahead of i that shares a lane with it; -1 if none."""
    best = -1
    for j in range(s.shape[1]):
        if j == i or s[PRES, j] < 0.5 or not share_lane(s[Y, i], s[Y, j]):
            continue
        if is_ahead(s, j, i) and (best < 0 or s[X, j] < s[X, best]):
            best = j
    return best


@kernel
def follower_shared(s: np.ndarray, i: int) -> int:
    """Nearest car behind i that shares a lane with it; -1 if none."""
    best = -1
    for j in range(s.shape[1]):
        if j == i or s[PRES, j] < 0.5 or not share_lane(s[Y, i], s[Y, j]):
            continue
        if is_ahead(s, i, j) and (best < 0 or s[X, j] > s[X, best]):
            best = j
    return best


@kernel
def idm_behind(s: np.ndarray, i: int, lead: int, l_car: float, free_gap: float) -> float:
    """IDM acceleration of car i behind car `lead` (-1: free road), with i's own parameters."""
    v = s[V, i]
    if lead < 0:
        gap = free_gap
        vl = v
    else:
        gap = s[X, lead] - s[X, i] - l_car
        vl = s[V, lead]
    return idm_acc(v, vl, gap, s[TH0 + V0, i], s[TH0 + T_GAP, i], s[TH0 + S0, i], s[TH0 + A_MAX, i], s[TH0 + B_COMF, i])


@kernel
def centre_neighbours(s: np.ndarray, c: int, out: np.ndarray) -> None:
    """One scan for car c at a lane centre: leader/follower in its lane, the lane to the left and to the right.

    out = [lead, follow, lead_left, follow_left, lead_right, follow_right] (slot or -1).  For a car at a centre,
    sharing a lane with it is the same as occupying its lane.
    """
    xs = s[X]
    ys = s[Y]
    ps = s[PRES]
    lane = ys[c]
    xc = xs[c]
    inf = math.inf
    l0, f0, l1, f1, l2, f2 = -1, -1, -1, -1, -1, -1
    lx0, lx1, lx2 = inf, inf, inf
    fx0, fx1, fx2 = -inf, -inf, -inf
    near = 1.0 - 1e-9
    for j in range(s.shape[1]):
        if j == c or ps[j] < 0.5:
            continue
        dy = ys[j] - lane
        if dy <= -2.0 or dy >= 2.0:
            continue
        xj = xs[j]
        ahead = xj > xc or (xj == xc and j < c)
        if abs(dy) < near:
            if ahead:
                if xj < lx0:
                    lx0 = xj
                    l0 = j
            elif xj > fx0:
                fx0 = xj
                f0 = j
        if abs(dy - 1.0) < near:
            if ahead:
                if xj < lx1:
                    lx1 = xj
                    l1 = j
            elif xj > fx1:
                fx1 = xj
                f1 = j
        if abs(dy + 1.0) < near:
            if ahead:
                if xj < lx2:
                    lx2 = xj
                    l2 = j
            elif xj > fx2:
                fx2 = xj
                f2 = j
    out[0] = l0
    out[1] = f0
    out[2] = l1
    out[3] = f1
    out[4] = l2
    out[5] = f2
