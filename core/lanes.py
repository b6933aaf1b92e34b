"""Lane occupancy and neighbour search on a state array (SPEC §2 "Neighbours")."""

from __future__ import annotations

import math

import numpy as np

from lanechange.core.jit import internal_kernel, kernel
from lanechange.core.params import PRES, X, Y


@internal_kernel
def at_centre(y: float) -> bool:
    """A car is at a lane centre when y is (numerically) an integer."""
    return abs(y - math.floor(y + 0.5)) < 1e-6


@internal_kernel
def occupies(y: float, lane: float) -> bool:
    """A car occupies every lane whose centre is less than one lane away (both lanes while mid-change)."""
    return abs(y - lane) < 1.0 - 1e-9


# Neighbour tables (int64, rows x max(C, n_lanes + 2)) built once per step by build_tables and read by the step:
# T_ORDER[p] the slot of the p-th present car from the front (x descending, ties: lower slot first);
# T_POS[i] its position in that order (-1: absent); T_LO / T_HI the lowest / highest lane car i occupies (equal at a
# centre); T_LAST scratch; rows T_LEAD + lane and T_LEAD + (n_lanes + 2) + lane, lane = 0..n_lanes+1, the nearest car
# ahead / behind car i occupying `lane` (-1: none), filled for the lanes from T_LO - 1 to T_HI + 1 of car i only.
T_ORDER, T_POS, T_LO, T_HI, T_LAST = range(5)
T_LEAD = 5


@kernel
def table_shape(n_lanes: int, capacity: int) -> tuple[int, int]:
    """Shape of the neighbour-table array for build_tables."""
    return T_LEAD + 2 * (n_lanes + 2), max(capacity, n_lanes + 2)


@kernel
def build_tables(s: np.ndarray, n_lanes: int, tab: np.ndarray) -> int:
    """Sort the present cars front to back and find every car's leader / follower per nearby lane; returns their
    count.  Lane sets come from floor / ceil of y, so "occupies" and "shares a lane" are as in core.lanes (SPEC §2)."""
    C = s.shape[1]
    n = 0
    for i in range(C):
        if s[PRES, i] < 0.5:
            tab[T_POS, i] = -1
            continue
        y = s[Y, i]
        tab[T_LO, i] = int(math.floor(y + 1e-9))
        tab[T_HI, i] = int(math.ceil(y - 1e-9))
        x = s[X, i]
        k = n
        while k > 0 and x > s[X, tab[T_ORDER, k - 1]]:
            tab[T_ORDER, k] = tab[T_ORDER, k - 1]
            k -= 1
        tab[T_ORDER, k] = i
        n += 1
    nr = n_lanes + 2
    fol = T_LEAD + nr
    for lane in range(nr):
        tab[T_LAST, lane] = -1
    for p in range(n):
        i = tab[T_ORDER, p]
        tab[T_POS, i] = p
        lo = tab[T_LO, i]
        hi = tab[T_HI, i]
        for lane in range(lo - 1, hi + 2):
            tab[T_LEAD + lane, i] = tab[T_LAST, lane]
        for lane in range(lo, hi + 1):
            tab[T_LAST, lane] = i
    for lane in range(nr):
        tab[T_LAST, lane] = -1
    for p in range(n - 1, -1, -1):
        i = tab[T_ORDER, p]
        lo = tab[T_LO, i]
        hi = tab[T_HI, i]
        for lane in range(lo - 1, hi + 2):
            tab[fol + lane, i] = tab[T_LAST, lane]
        for lane in range(lo, hi + 1):
            tab[T_LAST, lane] = i
    return n
