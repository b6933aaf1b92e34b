"""The ego's ten actions, crash-free pruning and the heuristic policy (SPEC §5, §7)."""

from __future__ import annotations

import math

import numpy as np

from lanechange.core.idm import max_safe_acc
from lanechange.core.jit import inline_kernel, internal_kernel, kernel
from lanechange.core.lanes import at_centre, occupies
from lanechange.core.params import (
    BRAKE,
    COAST_KEEP,
    COAST_LEFT,
    LAT_KEEP,
    N_ACTIONS,
    N_LAT,
    P_BHARD,
    P_BMAX,
    P_DT,
    P_LC_FOLLOW_ACC,
    P_LCAR,
    P_N_LANES,
    P_TARGET_LANE,
    PRES,
    V,
    X,
    Y,
)

INF = math.inf


@internal_kernel
def between_lanes(s: np.ndarray) -> bool:
    """Whether the ego is half-way between two lane centres (mid-change or paused, SPEC §5)."""
    return not at_centre(s[Y, 0])


@inline_kernel
def ego_safe_acc_in_lane(s: np.ndarray, lane: float, pv: np.ndarray) -> float:
    """max_safe_acc of the ego against the nearest car ahead occupying `lane` (+inf when the lane ahead is free)."""
    xs = s[X]
    ys = s[Y]
    ps = s[PRES]
    best = -1
    bx = INF
    xe = xs[0]
    for j in range(1, s.shape[1]):
        if ps[j] < 0.5 or xs[j] < xe or not occupies(ys[j], lane):
            continue
        if xs[j] < bx:
            best = j
            bx = xs[j]
    if best < 0:
        return INF
    return max_safe_acc(s[X, best] - xe - pv[P_LCAR], s[V, 0], s[V, best], pv[P_DT], pv[P_BMAX])


@internal_kernel
def ego_safe_acc_now(s: np.ndarray, pv: np.ndarray) -> float:
    """max_safe_acc against the nearest car ahead in every lane the ego occupies now."""
    y = s[Y, 0]
    lo = math.floor(y + 1e-9)
    hi = math.ceil(y - 1e-9)
    ms = ego_safe_acc_in_lane(s, float(lo), pv)
    if hi != lo:
        ms = min(ms, ego_safe_acc_in_lane(s, float(hi), pv))
    return ms


@internal_kernel
def lane_change_blocked(s: np.ndarray, entered: float, pv: np.ndarray) -> bool:
    """A lane-change start is blocked by a car alongside or one behind that could not stop behind the braking ego."""
    xs = s[X]
    ys = s[Y]
    ps = s[PRES]
    xe = xs[0]
    ve = s[V, 0]
    cur = ys[0]
    l_car = pv[P_LCAR]
    for j in range(1, s.shape[1]):
        if ps[j] < 0.5 or xs[j] >= xe + l_car:
            continue
        if not (occupies(ys[j], cur) or occupies(ys[j], entered)):
            continue
        gap = xe - xs[j] - l_car
        if gap <= 0.0:
            return True
        if max_safe_acc(gap, s[V, j], ve, pv[P_DT], pv[P_BMAX]) < pv[P_LC_FOLLOW_ACC]:
            return True
    return False


@kernel
def legal_actions(s: np.ndarray, pv: np.ndarray, mask: np.ndarray, acc: np.ndarray, lat: np.ndarray) -> None:
    """Fill the legal-action mask, each action's acceleration and its lateral direction (SPEC §5).

    At a lane centre a lane-change start is checked against the entered lane; between lanes the ego may continue,
    pause or go back, and only the max_safe_acc check applies (both lanes are occupied already).  The brake action
    has lateral part 0 and is always legal.
    """
    mid = between_lanes(s)
    ms_now = ego_safe_acc_now(s, pv)
    y = s[Y, 0]
    ms_side = np.empty(N_LAT)
    ok_side = np.empty(N_LAT, dtype=np.bool_)
    ms_side[LAT_KEEP] = ms_now
    ok_side[LAT_KEEP] = True
    for d in (-1, 1):
        entered = y + d
        if mid:
            ok_side[d + LAT_KEEP] = True
            ms_side[d + LAT_KEEP] = ms_now
        elif entered < 1.0 or entered > pv[P_N_LANES]:
            ok_side[d + LAT_KEEP] = False
            ms_side[d + LAT_KEEP] = -INF
        else:
            ms_side[d + LAT_KEEP] = min(ms_now, ego_safe_acc_in_lane(s, entered, pv))
            ok_side[d + LAT_KEEP] = not lane_change_blocked(s, entered, pv)
    for idx in range(N_ACTIONS - 1):
        a = float(idx // N_LAT - 1)
        d = idx % N_LAT - LAT_KEEP
        acc[idx] = a
        lat[idx] = d
        mask[idx] = ok_side[d + LAT_KEEP] and a < ms_side[d + LAT_KEEP]
    acc[BRAKE] = min(ms_now, -pv[P_BHARD] / 2.0)
    lat[BRAKE] = 0
    mask[BRAKE] = True


@internal_kernel
def heuristic_start(s: np.ndarray) -> int:
    """Acceleration index the heuristic wants when not changing lanes: 1 (keep) with no car ahead or behind in the
    ego's lanes, 0 (-1 m/s²) when the car ahead is at most as far as the car behind (one at the ego's x counts as
    ahead), else 2 (+1 m/s²)."""
    xs = s[X]
    ys = s[Y]
    ps = s[PRES]
    xe = xs[0]
    y = ys[0]
    lo = float(math.floor(y + 1e-9))
    hi = float(math.ceil(y - 1e-9))
    d_ahead = INF
    d_behind = INF
    for k in range(1, s.shape[1]):
        if ps[k] < 0.5:
            continue
        yk = ys[k]
        if not (occupies(yk, lo) or occupies(yk, hi)):
            continue
        dx = xs[k] - xe
        if dx >= 0.0:
            d_ahead = min(d_ahead, dx)
        else:
            d_behind = min(d_behind, -dx)
    if d_ahead == INF and d_behind == INF:
        return 1
    if d_ahead <= d_behind:
        return 0
    return 2


@kernel
def heuristic_choice(s: np.ndarray, pv: np.ndarray, mask: np.ndarray) -> int:
    """Heuristic rollout policy (SPEC §7, the original's `Simple`) given the legal-action mask.

    A move towards the target lane at acceleration 0 when it is legal (a start at a lane centre, a continuation
    between lanes; in the target lane itself, direction 0, keeping the lane); otherwise lateral part 0 (between
    lanes: a pause) with the wanted acceleration capped.
    """
    first = COAST_LEFT if s[Y, 0] < pv[P_TARGET_LANE] - 1e-9 else COAST_KEEP
    if mask[first]:
        return first
    for i in range(heuristic_start(s), -1, -1):
        if mask[N_LAT * i + LAT_KEEP]:
            return N_LAT * i + LAT_KEEP
    return BRAKE


@kernel
def heuristic_pick(s: np.ndarray, pv: np.ndarray) -> tuple[int, float, int]:
    """(action, acceleration, lateral) of the heuristic, testing only the actions it may take (rollout hot path).

    Same answer as heuristic_choice over the legal_actions mask, without pruning the actions it never looks at.
    """
    ms_now = ego_safe_acc_now(s, pv)
    y = s[Y, 0]
    if y >= pv[P_TARGET_LANE] - 1e-9:
        if 0.0 < ms_now:  # SPEC §7: in the target lane the first choice is (0, 0), keeping the lane
            return COAST_KEEP, 0.0, 0
    elif 0.0 < ms_now:
        if between_lanes(s):
            return COAST_LEFT, 0.0, 1
        if y + 1.0 <= pv[P_N_LANES]:
            ms_left = min(ms_now, ego_safe_acc_in_lane(s, y + 1.0, pv))
            if 0.0 < ms_left and not lane_change_blocked(s, y + 1.0, pv):
                return COAST_LEFT, 0.0, 1
    for i in range(heuristic_start(s), -1, -1):
        a = float(i - 1)
        if a < ms_now:
            return N_LAT * i + LAT_KEEP, a, 0
    return BRAKE, min(ms_now, -pv[P_BHARD] / 2.0), 0


@kernel
def heuristic_action(s: np.ndarray, pv: np.ndarray) -> int:
    """Heuristic action index for state s."""
    mask = np.empty(N_ACTIONS, dtype=np.bool_)
    acc = np.empty(N_ACTIONS)
    lat = np.empty(N_ACTIONS, dtype=np.int64)
    legal_actions(s, pv, mask, acc, lat)
    return heuristic_choice(s, pv, mask)
