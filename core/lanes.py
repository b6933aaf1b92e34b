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
    for k in range(6):
        out[k] = -1
    lane = s[Y, c]
    xc = s[X, c]
    for j in range(s.shape[1]):
        if j == c or s[PRES, j] < 0.5:
            continue
        yj = s[Y, j]
        if abs(yj - lane) > 2.0 - 1e-9:
            continue
        xj = s[X, j]
        ahead = xj > xc or (xj == xc and j < c)
        if occupies(yj, lane):
            _keep_nearest(s, out, 0, j, xj, ahead)
        if occupies(yj, lane + 1.0):
            _keep_nearest(s, out, 2, j, xj, ahead)
        if occupies(yj, lane - 1.0):
            _keep_nearest(s, out, 4, j, xj, ahead)


@kernel
def _keep_nearest(s: np.ndarray, out: np.ndarray, base: int, j: int, xj: float, ahead: bool) -> None:
    """Record j as the leader out[base] or follower out[base + 1] of a lane if it is nearer than the current one."""
    if ahead:
        if out[base] < 0 or xj < s[X, out[base]]:
            out[base] = j
    elif out[base + 1] < 0 or xj > s[X, out[base + 1]]:
        out[base + 1] = j
