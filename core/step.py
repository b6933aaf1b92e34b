"""The compiled world step (SPEC §1–5): accelerations, MOBIL, coordination, kinematics, exits, entry, reward.

The step is split so that the particle-filter batch (core.batch) can share the work that depends on the physical
state only: `build_tables` (core.lanes) sorts the cars and finds every neighbour once; `step_physics` then runs
one scene's accelerations, lane decisions, coordination, kinematics and exits with behaviour parameters read from
any (8, C) matrix; `try_entry` and `finish_step` complete it.  `step_core` chains them for one plain state.

Length (about 600 lines, over the project's 500): SPEC §5's step in its order, one compiled stage after another
calling the ones above it; the helpers it shares with the filters' batch already live apart (core.lanes, core.idm,
core.entry), and what is left reads top to bottom as the SPEC does.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, types

from lanechange.core.arrays import stack_floats, stack_indices, stack_table
from lanechange.core.entry import try_entry
from lanechange.core.idm import (
    braking_scale,
    idm_acc_scaled,
    max_safe_acc,
    max_safe_acc_select,
    noisy_acc_select,
)
from lanechange.core.jit import SeparateKernel, inline_kernel, internal_kernel, kernel
from lanechange.core.lanes import T_HI, T_LEAD, T_LO, T_ORDER, T_POS, build_tables, table_shape
from lanechange.core.params import (
    A_MAX,
    A_THR,
    B_COMF,
    B_SAFE,
    I_EGO_LAT,
    I_ENTERED,
    I_LANE_REACHED,
    I_MINV,
    I_NHARD,
    I_REWARD,
    I_SLOW,
    I_TERM,
    I_UNSAFE,
    ID,
    M_DIST,
    M_STEPS,
    M_TIME,
    N_META,
    N_STEP_NORMALS,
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
    P_TERMINALS,
    P_VSLOW,
    P_YDOT_LC,
    POLITE,
    PRES,
    S0,
    T_GAP,
    TERM_BRAKE,
    TERM_DISTANCE,
    TERM_LANE,
    TERM_NONE,
    TERM_SPEED,
    TERM_STEPS,
    TH0,
    V0,
    YD,
    V,
    X,
    Y,
)
from lanechange.core.pcg64 import uniforms_then_normals

W_ACC, W_DIR, W_SCALE = range(3)
N_WORK = 3
"""Rows of step_core's float scratch `work` (N_WORK, C): step_physics' acc, dirs and scale."""


@kernel
def step_physics(
    s: np.ndarray,
    th: np.ndarray,
    tb: int,
    tab: np.ndarray,
    n: int,
    meta: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    ego_idm: bool,
    rnd: np.ndarray,
    pv: np.ndarray,
    out: np.ndarray,
    meta2: np.ndarray,
    acc: np.ndarray,
    dirs: np.ndarray,
    scale: np.ndarray,
) -> int:
    """Accelerations, MOBIL, coordination, kinematics and exits of one scene (SPEC §1–2); returns the hard brakes.

    Physical rows X..ID come from s, behaviour parameter k of car j from th[tb + k, j]; `tab` / `n` are
    build_tables(s).  Writes rows X..ID of `out` (not the behaviour rows), meta2, and acc / dirs (dirs[0] is the
    ego's effective lateral direction after coordination); `scale` (C,) is scratch for each car's
    idm.braking_scale.
    """
    C = s.shape[1]
    dt = pv[P_DT]
    b_max = pv[P_BMAX]
    l_car = pv[P_LCAR]
    free = pv[P_FREE_GAP]
    n_lanes = int(pv[P_N_LANES])
    fol = T_LEAD + n_lanes + 2  # first follower row of the tables
    # Accelerations (IDM, crash-free cap, triangular noise) on the current state, across cars: each car's leader
    # gathered into contiguous per-car arrays, then one branch-free loop over every slot that LLVM vectorises
    # (packed square roots and divisions, correctly rounded like the scalar ones: the same bits).
    lead_of = stack_indices(C)
    gap_l = stack_floats(C)
    vl_l = stack_floats(C)
    a_own = stack_floats(C)
    acc_all = stack_floats(C)
    for i in range(C):
        acc[i] = 0.0
        dirs[i] = 0.0
        scale[i] = braking_scale(th[tb + A_MAX, i], th[tb + B_COMF, i])
        lead_of[i] = -1
        gap_l[i] = free
        vl_l[i] = s[V, i]
    # Each car's leader (the nearer of two lanes' when mid-change), gathered.
    for p in range(n):
        i = tab[T_ORDER, p]
        lo = tab[T_LO, i]
        hi = tab[T_HI, i]
        lead = tab[T_LEAD + lo, i]
        if hi != lo:  # mid-change: the nearer of the two lanes' leaders
            other = tab[T_LEAD + hi, i]
            if other >= 0 and (lead < 0 or tab[T_POS, other] > tab[T_POS, lead]):
                lead = other
        lead_of[i] = lead
        if lead >= 0:
            gap_l[i] = s[X, lead] - s[X, i] - l_car
            vl_l[i] = s[V, lead]
    for i in range(C):
        vi = s[V, i]
        am = th[tb + A_MAX, i]
        a_idm = idm_acc_scaled(vi, vl_l[i], gap_l[i], th[tb + V0, i], th[tb + T_GAP, i], th[tb + S0, i], am, scale[i])
        safe = max_safe_acc_select(gap_l[i], vi, vl_l[i], dt, b_max) if lead_of[i] >= 0 else math.inf
        a_own[i] = a_idm
        acc_all[i] = noisy_acc_select(min(a_idm, safe), safe, am, b_max, rnd[i])
    first = 0 if ego_idm else 1
    for p in range(n):
        i = tab[T_ORDER, p]
        if i >= first:
            acc[i] = acc_all[i]
    # Lateral decisions, on the current state.
    for p in range(n):
        i = tab[T_ORDER, p]
        if i < 1:
            continue  # the ego's lateral move is its action, between lanes too (SPEC §5)
        lo = tab[T_LO, i]
        hi = tab[T_HI, i]
        lead = lead_of[i]
        xi = s[X, i]
        vi = s[V, i]
        am = th[tb + A_MAX, i]
        a_idm = a_own[i]
        if hi != lo:
            dirs[i] = 1.0 if s[YD, i] > 0.0 else -1.0  # a human's lane change never reverses or pauses
            continue
        # MOBIL (SPEC §2) for a human car at a lane centre, written out with scalar IDM calls: numba charges
        # reference counting for array arguments of calls, and this is the simulator's innermost loop.
        own = lo
        old_f = tab[fol + own, i]
        if (
            lead < 0
            and old_f < 0
            and tab[T_LEAD + own + 1, i] < 0
            and tab[fol + own + 1, i] < 0
            and tab[T_LEAD + own - 1, i] < 0
            and tab[fol + own - 1, i] < 0
        ):
            continue  # no neighbours at all: keep the lane
        v0 = th[tb + V0, i]
        tg = th[tb + T_GAP, i]
        s0 = th[tb + S0, i]
        have_old = False
        old_gain = 0.0  # a_o~ - a_o, the same for both sides
        best = -math.inf
        best_d = 0
        for d in (1, -1):  # left first: ties go left
            lane = own + d
            if lane < 1 or lane > n_lanes:
                continue  # the target lane is off the road
            nl = tab[T_LEAD + lane, i]
            nf = tab[fol + lane, i]
            if nl >= 0:
                vl = s[V, nl]
                gap = s[X, nl] - xi - l_car
                if gap < 0.0 or gap + (vl - vi) * dt < 0.0:
                    continue
                if max_safe_acc(gap, vi, vl, dt, b_max) < -b_max:
                    continue  # could not stop behind the new leader
                a_c_new = idm_acc_scaled(vi, vl, gap, v0, tg, s0, am, scale[i])
            else:
                a_c_new = idm_acc_scaled(vi, vi, free, v0, tg, s0, am, scale[i])
            a_n = 0.0
            a_n_new = 0.0
            if nf >= 0:
                xf = s[X, nf]
                vf = s[V, nf]
                gap = xi - xf - l_car
                if gap < 0.0 or gap + (vi - vf) * dt < 0.0:
                    continue
                fv0 = th[tb + V0, nf]
                ftg = th[tb + T_GAP, nf]
                fs0 = th[tb + S0, nf]
                fa = th[tb + A_MAX, nf]
                a_n_new = idm_acc_scaled(vf, vi, gap, fv0, ftg, fs0, fa, scale[nf])
                if a_n_new < -th[tb + B_SAFE, i]:
                    continue  # the safety criterion
                if nl >= 0:
                    a_n = idm_acc_scaled(vf, s[V, nl], s[X, nl] - xf - l_car, fv0, ftg, fs0, fa, scale[nf])
                else:
                    a_n = idm_acc_scaled(vf, vf, free, fv0, ftg, fs0, fa, scale[nf])
            if old_f >= 0 and not have_old:
                have_old = True
                xo = s[X, old_f]
                vo = s[V, old_f]
                ov0 = th[tb + V0, old_f]
                otg = th[tb + T_GAP, old_f]
                os0 = th[tb + S0, old_f]
                oa = th[tb + A_MAX, old_f]
                a_o = idm_acc_scaled(vo, vi, xi - xo - l_car, ov0, otg, os0, oa, scale[old_f])
                if lead >= 0:
                    a_o_new = idm_acc_scaled(vo, s[V, lead], s[X, lead] - xo - l_car, ov0, otg, os0, oa, scale[old_f])
                else:
                    a_o_new = idm_acc_scaled(vo, vo, free, ov0, otg, os0, oa, scale[old_f])
                old_gain = a_o_new - a_o
            incentive = a_c_new - a_idm + th[tb + POLITE, i] * (a_n_new - a_n + old_gain)
            if incentive > best:
                best = incentive
                best_d = d
        if best_d != 0 and best > th[tb + A_THR, i]:
            dirs[i] = float(best_d)
    if not ego_idm:
        acc[0] = max(ego_acc, -b_max)
        dirs[0] = float(ego_lat)  # continue, pause or go back between lanes (SPEC §5)
    # Coordination: consecutive front-to-back pairs of starters within two lanes; the rear one yields.
    front = -1
    for p in range(n):
        r = tab[T_ORDER, p]
        if dirs[r] == 0.0 or tab[T_LO, r] != tab[T_HI, r]:
            continue
        f = front
        front = r
        if f < 0 or abs(s[Y, f] - s[Y, r]) > 2.0 + 1e-9:
            continue
        xf = s[X, f] + s[V, f] * dt + 0.5 * acc[f] * dt * dt
        xr = s[X, r] + s[V, r] * dt + 0.5 * acc[r] * dt * dt
        vf = max(s[V, f] + acc[f] * dt, 0.0)
        vr = max(s[V, r] + acc[r] * dt, 0.0)
        if s[X, f] - s[X, r] <= l_car or xf - xr <= l_car or max_safe_acc(xf - xr - l_car, vr, vf, dt, b_max) < -b_max:
            dirs[r] = 0.0
    # Kinematics, lane-change progress, the section moving with the ego, exits and hard brakes.
    ydot_lc = pv[P_YDOT_LC]
    scene_len = pv[P_SCENE_LEN]
    b_hard = pv[P_BHARD]
    dx_e = (s[X, 0] + s[V, 0] * dt + 0.5 * acc[0] * dt * dt) - s[X, 0]
    n_hard = 0
    for i in range(C):
        out[X, i] = s[X, i]
        out[Y, i] = s[Y, i]
        out[V, i] = s[V, i]
        out[YD, i] = s[YD, i]
        out[PRES, i] = s[PRES, i]
        out[ID, i] = s[ID, i]
        if s[PRES, i] < 0.5:
            continue
        v = s[V, i]
        a = acc[i]
        if i == 0:
            out[X, 0] = pv[P_EGO_X]
        else:
            x = (s[X, i] + v * dt + 0.5 * a * dt * dt) - dx_e
            out[X, i] = x
            if x < 0.0 or x >= scene_len:
                out[PRES, i] = 0.0
        v2 = max(v + a * dt, 0.0)
        out[V, i] = v2
        if out[PRES, i] > 0.5 and (v2 - v) / dt < -b_hard:
            n_hard += 1
        d = dirs[i]
        if d == 0.0:
            out[YD, i] = 0.0
            continue
        y = s[Y, i]
        if tab[T_LO, i] == tab[T_HI, i]:
            target = y + d
        elif d > 0.0:
            target = float(tab[T_HI, i])
        else:
            target = float(tab[T_LO, i])
        target = min(max(target, 1.0), float(n_lanes))
        ny = y + d * ydot_lc * dt
        if (d > 0.0 and ny >= target - 1e-6) or (d < 0.0 and ny <= target + 1e-6):
            out[Y, i] = target  # snap onto the lane centre, lateral motion stops
            out[YD, i] = 0.0
        else:
            out[Y, i] = ny
            out[YD, i] = d * ydot_lc
    for k in range(N_META):
        meta2[k] = meta[k]
    meta2[M_DIST] = meta[M_DIST] + dx_e
    meta2[M_TIME] = meta[M_TIME] + dt
    meta2[M_STEPS] = meta[M_STEPS] + 1.0
    return n_hard


def _step_physics_c(
    s_p: object,
    s_f: int,
    s_c: int,
    th_p: object,
    th_f: int,
    th_c: int,
    tb: int,
    tab_p: object,
    tab_r: int,
    tab_c: int,
    n: int,
    meta_p: object,
    meta_n: int,
    ego_acc: float,
    ego_lat: int,
    ego_idm: int,
    rnd_p: object,
    rnd_n: int,
    pv_p: object,
    pv_n: int,
    out_p: object,
    out_f: int,
    out_c: int,
    meta2_p: object,
    meta2_n: int,
    acc_p: object,
    acc_n: int,
    dirs_p: object,
    dirs_n: int,
    scale_p: object,
    scale_n: int,
) -> int:
    """The C function of SEPARATE_PHYSICS: the arrays rebuilt from their pointers and dimensions, then step_physics.
    (Inlining step_physics here, rather than calling it, was about 3 % faster per rollout step but added several
    seconds to every cold compile: numba types and optimises the whole body again.)"""
    return step_physics(
        carray(s_p, (s_f, s_c)),
        carray(th_p, (th_f, th_c)),
        tb,
        carray(tab_p, (tab_r, tab_c)),
        n,
        carray(meta_p, (meta_n,)),
        ego_acc,
        ego_lat,
        ego_idm != 0,
        carray(rnd_p, (rnd_n,)),
        carray(pv_p, (pv_n,)),
        carray(out_p, (out_f, out_c)),
        carray(meta2_p, (meta2_n,)),
        carray(acc_p, (acc_n,)),
        carray(dirs_p, (dirs_n,)),
        carray(scale_p, (scale_n,)),
    )


_MATRIX = types.float64[:, ::1]
_VECTOR = types.float64[::1]
_TABLE = types.int64[:, ::1]
SEPARATE_PHYSICS = SeparateKernel(
    "lanechange_step_physics",
    (
        _MATRIX,
        _MATRIX,
        types.int64,
        _TABLE,
        types.int64,
        _VECTOR,
        types.float64,
        types.int64,
        types.boolean,
        _VECTOR,
        _VECTOR,
        _MATRIX,
        _VECTOR,
        _VECTOR,
        _VECTOR,
        _VECTOR,
    ),
    _step_physics_c,
    restype=types.int64,
)
call_step_physics = SEPARATE_PHYSICS.call
"""step_physics for kernels: compiled once, called by its symbol (core.jit.SeparateKernel); the particle filters'
batches and the world step share it."""


@internal_kernel
def finish_step(
    y_ego_before: float,
    s2: np.ndarray,
    meta2: np.ndarray,
    pv: np.ndarray,
    n_hard: int,
    ego_dir: float,
    entered: int,
    info: np.ndarray,
) -> None:
    """Too-slow check, reward and termination of a transition into s2 (SPEC §5), written into info.

    Termination order: distance, lane, (λ = 0 studies) brake then speed, the step cap; none at all when the
    settings vector says the model has no terminal states.
    """
    min_v = math.inf
    for i in range(s2.shape[1]):
        if s2[PRES, i] > 0.5 and s2[V, i] < min_v:
            min_v = s2[V, i]
    slow = min_v < pv[P_VSLOW]
    unsafe = n_hard > 0 or slow
    target_lane = pv[P_TARGET_LANE]
    reached = s2[Y, 0] == target_lane and y_ego_before < target_lane
    reward = 0.0
    if reached:
        reward += 1.0
    if unsafe:
        reward -= pv[P_LAM]
    term = TERM_NONE
    if pv[P_TERMINALS] < 0.5:
        pass  # a planning model without terminal states (the Naive MDP, SPEC §7)
    elif meta2[M_DIST] > pv[P_L]:
        term = TERM_DISTANCE
    elif s2[Y, 0] == target_lane:
        term = TERM_LANE  # the lane label wins over brake / speed on the same transition
    elif pv[P_TERM_UNSAFE] > 0.5 and n_hard > 0:
        term = TERM_BRAKE
    elif pv[P_TERM_UNSAFE] > 0.5 and slow:
        term = TERM_SPEED
    elif meta2[M_STEPS] >= pv[P_MAX_STEPS]:
        term = TERM_STEPS
    info[I_REWARD] = reward
    info[I_TERM] = term
    info[I_NHARD] = n_hard
    info[I_UNSAFE] = 1.0 if unsafe else 0.0
    info[I_SLOW] = 1.0 if slow else 0.0
    info[I_MINV] = min_v
    info[I_LANE_REACHED] = 1.0 if reached else 0.0
    info[I_EGO_LAT] = ego_dir
    info[I_ENTERED] = entered


_entry_inline = inline_kernel(try_entry.py_func)
"""try_entry compiled into the world step's C function (3 % of a rollout step; inlining build_tables or
finish_step there measured no gain)."""


@inline_kernel
def _advance(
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
    """The world step of step_core, inlined into the one C function that every kernel calls (SEPARATE_STEP); the
    neighbour tables live on that function's stack."""
    C = s.shape[1]
    n_lanes = int(pv[P_N_LANES])
    rows, cols = table_shape(n_lanes, C)
    tab = stack_table(rows, cols)
    n = build_tables(s, n_lanes, tab)
    acc = work[W_ACC]
    dirs = work[W_DIR]
    n_hard = call_step_physics(
        s, s, TH0, tab, n, meta, ego_acc, ego_lat, ego_idm, rnd, pv, s2, meta2, acc, dirs, work[W_SCALE]
    )
    for f in range(TH0, s.shape[0]):
        for i in range(C):
            s2[f, i] = s[f, i]
    entered = -1
    if pv[P_ENTRY] > 0.5:
        entered = _entry_inline(s2, meta2, rnd[C:], pv, th)
    finish_step(s[Y, 0], s2, meta2, pv, n_hard, dirs[0], entered, info)


@kernel
def draw_step_randoms(rs: np.ndarray, rnd: np.ndarray, capacity: int) -> None:
    """Fill one step's random numbers: `capacity` uniforms, then 10 standard normals (fixed count for CRN), from
    the PCG64 kernel state rs (core.pcg64.kernel_state: the numbers numpy's Generator would draw)."""
    uniforms_then_normals(rs, rnd, capacity, N_STEP_NORMALS)


def _step_core_c(
    s_p: object,
    s_f: int,
    s_c: int,
    meta_p: object,
    meta_n: int,
    ego_acc: float,
    ego_lat: int,
    ego_idm: int,
    rnd_p: object,
    rnd_n: int,
    pv_p: object,
    pv_n: int,
    s2_p: object,
    s2_f: int,
    s2_c: int,
    meta2_p: object,
    meta2_n: int,
    info_p: object,
    info_n: int,
    work_p: object,
    work_f: int,
    work_c: int,
    th_p: object,
    th_n: int,
) -> int:
    """The C function of SEPARATE_STEP: the arrays rebuilt from their pointers and dimensions, then the step."""
    _advance(
        carray(s_p, (s_f, s_c)),
        carray(meta_p, (meta_n,)),
        ego_acc,
        ego_lat,
        ego_idm != 0,
        carray(rnd_p, (rnd_n,)),
        carray(pv_p, (pv_n,)),
        carray(s2_p, (s2_f, s2_c)),
        carray(meta2_p, (meta2_n,)),
        carray(info_p, (info_n,)),
        carray(work_p, (work_f, work_c)),
        carray(th_p, (th_n,)),
    )
    return 0


SEPARATE_STEP = SeparateKernel(
    "lanechange_step_core",
    (
        _MATRIX,
        _VECTOR,
        types.float64,
        types.int64,
        types.boolean,
        _VECTOR,
        _VECTOR,
        _MATRIX,
        _VECTOR,
        _VECTOR,
        _MATRIX,
        _VECTOR,
    ),
    _step_core_c,
)
call_step_core = SEPARATE_STEP.call
"""step_core for kernels: the one separately compiled world step, called by its symbol (core.jit.SeparateKernel)."""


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
    `work` is (N_WORK, C) scratch, `th` (8,) scratch; s2 must not alias s.  Every array is C-contiguous float64.  The
    step itself is compiled once, as a C function (SEPARATE_STEP); kernels call it as call_step_core.
    """
    call_step_core(s, meta, ego_acc, ego_lat, ego_idm, rnd, pv, s2, meta2, info, work, th)
