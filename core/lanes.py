"""Lane occupancy and neighbour search on a state array (SPEC §2 "Neighbours")."""

from __future__ import annotations

import math

import numpy as np

from lanechange.core.arrays import flat_view, stack_floats
from lanechange.core.jit import inline_kernel, internal_kernel, kernel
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
    count.  Lane sets come from floor / ceil of y, so "occupies" and "shares a lane" are as in core.lanes (SPEC §2).

    Written for the rollouts' innermost step (issue 20 item 2): the insertion sort keeps the sorted x values
    beside the order, and the tables are addressed as one flat array with the lanes of a car at a centre (most
    cars) written out, instead of loops of three or four passes over the rows.
    """
    C = s.shape[1]
    cols = tab.shape[1]
    flat = flat_view(tab)
    o_order = T_ORDER * cols
    o_pos = T_POS * cols
    o_lo = T_LO * cols
    o_hi = T_HI * cols
    o_last = T_LAST * cols
    keys = stack_floats(C)  # keys[k]: the x of the k-th car of the order so far
    n = 0
    for i in range(C):
        if s[PRES, i] < 0.5:
            flat[o_pos + i] = -1
            continue
        y = s[Y, i]
        flat[o_lo + i] = int(math.floor(y + 1e-9))
        flat[o_hi + i] = int(math.ceil(y - 1e-9))
        x = s[X, i]
        k = n
        while k > 0 and x > keys[k - 1]:
            flat[o_order + k] = flat[o_order + k - 1]
            keys[k] = keys[k - 1]
            k -= 1
        flat[o_order + k] = i
        keys[k] = x
        n += 1
    nr = n_lanes + 2
    for lane in range(nr):
        flat[o_last + lane] = -1
    o_lead = T_LEAD * cols
    for p in range(n):
        i = flat[o_order + p]
        flat[o_pos + i] = p
        lo = flat[o_lo + i]
        hi = flat[o_hi + i]
        _link(flat, cols, o_lead + i, o_last, lo, hi, i)
    for lane in range(nr):
        flat[o_last + lane] = -1
    o_fol = (T_LEAD + nr) * cols
    for p in range(n - 1, -1, -1):
        i = flat[o_order + p]
        _link(flat, cols, o_fol + i, o_last, flat[o_lo + i], flat[o_hi + i], i)
    return n


@inline_kernel
def _link(flat: np.ndarray, cols: int, o_car: int, o_last: int, lo: int, hi: int, i: int) -> None:
    """One car's pass of build_tables: its neighbour in each lane from lo - 1 to hi + 1 is that lane's last car
    (flat[o_car + lane * cols]), and it becomes the last car of the lanes it occupies."""
    if lo == hi:
        flat[o_car + (lo - 1) * cols] = flat[o_last + lo - 1]
        flat[o_car + lo * cols] = flat[o_last + lo]
        flat[o_car + (lo + 1) * cols] = flat[o_last + lo + 1]
        flat[o_last + lo] = i
        return
    for lane in range(lo - 1, hi + 2):
        flat[o_car + lane * cols] = flat[o_last + lane]
    for lane in range(lo, hi + 1):
        flat[o_last + lane] = i
