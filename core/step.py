"""The compiled world step (SPEC §1–5): accelerations, MOBIL, coordination, kinematics, exits, entry, reward."""

from __future__ import annotations

import math

import numpy as np

from core.entry import try_entry
from core.idm import max_safe_acc, noisy_acc
from core.jit import kernel
from core.lanes import at_centre, centre_neighbours, idm_behind, leader_shared
from core.mobil import mobil_from_neighbours
from core.params import (
    A_MAX,
    I_EGO_LAT,
    I_ENTERED,
    I_LANE_REACHED,
    I_MINV,
    I_NHARD,
    I_REWARD,
    I_SLOW,
    I_TERM,
    I_UNSAFE,
    M_DIST,
    M_STEPS,
    M_TIME,
    N_META,
    P_BHARD,
    P_BMAX,
    P_DT,
    P_EGO_X,
    P_ENTRY,
    P_FREE_GAP,
    P_L,
    P_LAM,
    P_LCAR,
    P_MAX_STEPS,
    P_N_LANES,
    P_SCENE_LEN,
    P_TARGET_LANE,
    P_TERM_UNSAFE,
    P_VSLOW,
    P_YDOT_LC,
    PRES,
    TERM_BRAKE,
    TERM_DISTANCE,
    TERM_LANE,
    TERM_NONE,
    TERM_SPEED,
    TERM_STEPS,
    TH0,
    YD,
    V,
    X,
    Y,
)

W_ACC, W_DIR, W_ORDER = range(3)


@kernel
def human_accelerations(
    s: np.ndarray, pv: np.ndarray, rnd: np.ndarray, acc: np.ndarray, dirs: np.ndarray, first: int, mobil: bool
) -> None:
    """Noisy capped IDM accelerations (SPEC §2) of present cars from slot `first` on and, with `mobil`, the MOBIL
    decisions of those at a lane centre, from one neighbour scan per car."""
    dt = pv[P_DT]
    b_max = pv[P_BMAX]
    l_car = pv[P_LCAR]
    nb = np.empty(6, dtype=np.int64)
    for i in range(first, s.shape[1]):
        if s[PRES, i] < 0.5:
            continue
        centre = at_centre(s[Y, i])
        if centre:
            centre_neighbours(s, i, nb)
            lead = nb[0]
        else:
            lead = leader_shared(s, i)
        a_idm = idm_behind(s, i, lead, l_car, pv[P_FREE_GAP])
        safe = math.inf
        if lead >= 0:
            safe = max_safe_acc(s[X, lead] - s[X, i] - l_car, s[V, i], s[V, lead], dt, b_max)
        acc[i] = noisy_acc(min(a_idm, safe), safe, s[TH0 + A_MAX, i], b_max, rnd[i])
        if not centre:
            dirs[i] = 1.0 if s[YD, i] > 0.0 else -1.0
        elif mobil and i > 0:
            dirs[i] = float(mobil_from_neighbours(s, i, pv, nb))


@kernel
def coordinate(s: np.ndarray, pv: np.ndarray, acc: np.ndarray, dirs: np.ndarray, order: np.ndarray) -> None:
    """Cancel the rear car of each consecutive front-to-back pair of lane-change starters in conflict (SPEC §2)."""
    n = 0
    for i in range(s.shape[1]):
        if s[PRES, i] > 0.5 and dirs[i] != 0.0 and at_centre(s[Y, i]):
            order[n] = i
            n += 1
    if n < 2:
        return
    for a in range(1, n):
        k = a
        while k > 0 and s[X, int(order[k])] > s[X, int(order[k - 1])]:
            t = order[k]
            order[k] = order[k - 1]
            order[k - 1] = t
            k -= 1
    dt = pv[P_DT]
    l_car = pv[P_LCAR]
    b_max = pv[P_BMAX]
    for a in range(1, n):
        f = int(order[a - 1])
        r = int(order[a])
        if abs(s[Y, f] - s[Y, r]) > 2.0 + 1e-9:
            continue
        xf = s[X, f] + s[V, f] * dt + 0.5 * acc[f] * dt * dt
        xr = s[X, r] + s[V, r] * dt + 0.5 * acc[r] * dt * dt
        vf = max(s[V, f] + acc[f] * dt, 0.0)
        vr = max(s[V, r] + acc[r] * dt, 0.0)
        if s[X, f] - s[X, r] <= l_car or xf - xr <= l_car or max_safe_acc(xf - xr - l_car, vr, vf, dt, b_max) < -b_max:
            dirs[r] = 0.0


@kernel
def step_core(
    s: np.ndarray,
    meta: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    ego_idm: bool,
    rnd: np.ndarray,
    pv: np.ndarray,
    s2: np.ndarray,
    meta2: np.ndarray,
    info: np.ndarray,
    work: np.ndarray,
    th: np.ndarray,
) -> None:
    """Advance state (s, meta) one step into (s2, meta2); `rnd` holds C noise uniforms then 10 entry normals.

    With ego_idm the ego drives as a lane-keeping IDM car with its own (normal) parameters, as in the warm-up.
    """
    C = s.shape[1]
    dt = pv[P_DT]
    b_max = pv[P_BMAX]
    acc = work[W_ACC]
    dirs = work[W_DIR]
    for i in range(C):
        acc[i] = 0.0
        dirs[i] = 0.0
    human_accelerations(s, pv, rnd, acc, dirs, 0 if ego_idm else 1, True)
    if not ego_idm:
        acc[0] = max(ego_acc, -b_max)
        if at_centre(s[Y, 0]):
            dirs[0] = float(ego_lat)
        else:
            dirs[0] = 1.0 if s[YD, 0] > 0.0 else -1.0
    coordinate(s, pv, acc, dirs, work[W_ORDER])
    ydot_lc = pv[P_YDOT_LC]
    n_lanes = pv[P_N_LANES]
    for f in range(s.shape[0]):
        for i in range(C):
            s2[f, i] = s[f, i]
    for i in range(C):
        if s[PRES, i] < 0.5:
            continue
        v = s[V, i]
        a = acc[i]
        s2[X, i] = s[X, i] + v * dt + 0.5 * a * dt * dt
        s2[V, i] = max(v + a * dt, 0.0)
        y = s[Y, i]
        d = dirs[i]
        if d == 0.0:
            s2[YD, i] = 0.0
            continue
        if at_centre(y):
            target = math.floor(y + 0.5) + d
        elif d > 0.0:
            target = math.ceil(y)
        else:
            target = math.floor(y)
        target = min(max(target, 1.0), n_lanes)
        ny = y + d * ydot_lc * dt
        if (d > 0.0 and ny >= target - 1e-6) or (d < 0.0 and ny <= target + 1e-6):
            s2[Y, i] = target
            s2[YD, i] = 0.0
        else:
            s2[Y, i] = ny
            s2[YD, i] = d * ydot_lc
    dx_e = s2[X, 0] - s[X, 0]
    s2[X, 0] = pv[P_EGO_X]
    for k in range(N_META):
        meta2[k] = meta[k]
    meta2[M_DIST] = meta[M_DIST] + dx_e
    meta2[M_TIME] = meta[M_TIME] + dt
    meta2[M_STEPS] = meta[M_STEPS] + 1.0
    n_hard = 0
    b_hard = pv[P_BHARD]
    scene_len = pv[P_SCENE_LEN]
    for i in range(1, C):
        if s[PRES, i] < 0.5:
            continue
        x = s2[X, i] - dx_e
        s2[X, i] = x
        if x < 0.0 or x >= scene_len:
            s2[PRES, i] = 0.0
    for i in range(C):
        if s[PRES, i] > 0.5 and s2[PRES, i] > 0.5 and (s2[V, i] - s[V, i]) / dt < -b_hard:
            n_hard += 1
    entered = -1
    if pv[P_ENTRY] > 0.5:
        entered = try_entry(s2, meta2, rnd[C:], pv, th)
    min_v = math.inf
    for i in range(C):
        if s2[PRES, i] > 0.5 and s2[V, i] < min_v:
            min_v = s2[V, i]
    slow = min_v < pv[P_VSLOW]
    unsafe = n_hard > 0 or slow
    target_lane = pv[P_TARGET_LANE]
    reached = s2[Y, 0] == target_lane and s[Y, 0] < target_lane
    reward = 0.0
    if reached:
        reward += 1.0
    if unsafe:
        reward -= pv[P_LAM]
    term = TERM_NONE
    if meta2[M_DIST] > pv[P_L]:
        term = TERM_DISTANCE
    elif pv[P_TERM_UNSAFE] > 0.5 and n_hard > 0:
        term = TERM_BRAKE
    elif pv[P_TERM_UNSAFE] > 0.5 and slow:
        term = TERM_SPEED
    elif s2[Y, 0] == target_lane:
        term = TERM_LANE
    elif meta2[M_STEPS] >= pv[P_MAX_STEPS]:
        term = TERM_STEPS
    info[I_REWARD] = reward
    info[I_TERM] = term
    info[I_NHARD] = n_hard
    info[I_UNSAFE] = 1.0 if unsafe else 0.0
    info[I_SLOW] = 1.0 if slow else 0.0
    info[I_MINV] = min_v
    info[I_LANE_REACHED] = 1.0 if reached else 0.0
    info[I_EGO_LAT] = dirs[0]
    info[I_ENTERED] = entered


@kernel
def draw_step_randoms(rng: np.random.Generator, rnd: np.ndarray, capacity: int) -> None:
    """Fill one step's random numbers: `capacity` uniforms, then 10 standard normals (fixed count for CRN)."""
    for i in range(capacity):
        rnd[i] = rng.random()
    for i in range(capacity, capacity + 10):
        rnd[i] = rng.standard_normal()
