"""Batch stepping (issue 2 item 5): one call advances K scenes, in parallel over cores or on one thread.

Two cases, both with pre-drawn random numbers `rnd` of shape (K, C + 10) (C noise uniforms, then 10 entry normals, as
one step of core.step.step_core consumes; step_particles, whose scenes have no entries, takes the uniforms only), so
the result depends on the randoms only, never on the thread count:

* `step_shared`: K scenes that share one physical state and the ego's action but differ in the other cars'
  behaviour matrices `thetas` (K, C, 8) -- the particle filter's propagation (SPEC §6).  The neighbour tables are
  built once for all K.  Entries are off by default: then it writes the next physical rows (K, TH0, C) (X, Y, V,
  YD, PRES, ID; behaviour does not change in a step); with entries on, full next states (K, NF, C).  Also the meta
  vectors and the step infos.
* `step_independent`: K unrelated full states (K, NF, C) with their own metas and ego actions.

Each has a compiled parallel kernel (numba prange, parallel=True) and a single-threaded one; `parallel` selects.
`draw_batch_randoms` draws the randoms from a numpy Generator.

Length (about 530 lines, over the project's 500): each parallel kernel and its serial twin run the same range body
and must change together (core.jit.parallel_kernel), so both cases stay side by side.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import get_num_threads, get_parallel_chunksize, prange, set_parallel_chunksize

from lanechange.core import params as P
from lanechange.core.entry import try_entry
from lanechange.core.jit import internal_kernel, kernel, parallel_kernel
from lanechange.core.lanes import build_tables, table_shape
from lanechange.core.observation import likelihood
from lanechange.core.step import call_step_core, call_step_physics, finish_step


class SharedBatch(NamedTuple):
    """Outputs of step_shared: next physical rows (K, TH0, C), metas (K, N_META), infos (K, N_INFO)."""

    phys: np.ndarray
    meta: np.ndarray
    info: np.ndarray


class IndependentBatch(NamedTuple):
    """Outputs of step_independent: next states (K, NF, C), metas (K, N_META), infos (K, N_INFO)."""

    states: np.ndarray
    meta: np.ndarray
    info: np.ndarray


def draw_batch_randoms(rng: np.random.Generator, k: int, capacity: int, out: np.ndarray | None = None) -> np.ndarray:
    """Randoms for K scene steps, shape (K, C + 10): uniforms (K, C), then standard normals (K, 10) (issue 2 item 5)."""
    if out is None:
        out = np.empty((k, P.n_rand(capacity)))
    out[:, :capacity] = rng.random((k, capacity))
    out[:, capacity:] = rng.standard_normal((k, P.N_STEP_NORMALS))
    return out


@kernel
def _tables(s: np.ndarray, pv: np.ndarray) -> tuple[np.ndarray, int]:
    """The neighbour tables of the shared physical state (core.lanes), built once for a whole batch."""
    n_lanes = int(pv[P.P_N_LANES])
    rows, cols = table_shape(n_lanes, s.shape[1])
    tab = np.empty((rows, cols), dtype=np.int64)
    n = build_tables(s, n_lanes, tab)
    return tab, n


@kernel
def _shared_theta(s: np.ndarray) -> np.ndarray:
    """A scene's behaviour matrix (8, C), starting from the shared state's rows (the ego keeps its own)."""
    C = s.shape[1]
    th = np.empty((P.N_THETA, C))
    for q in range(P.N_THETA):
        for i in range(C):
            th[q, i] = s[P.TH0 + q, i]
    return th


@internal_kernel
def _shared_range(
    s_in: np.ndarray,
    meta_in: np.ndarray,
    tab_in: np.ndarray,
    n: int,
    thetas: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    rnd: np.ndarray,
    pv_in: np.ndarray,
    out: np.ndarray,
    out_meta: np.ndarray,
    out_info: np.ndarray,
    lo: int,
    hi: int,
) -> None:
    """Scenes lo..hi-1 of a shared-state batch: scene k gives every other car its behaviour thetas[k, i] (K, C, 8).

    Each range works on private copies and writes results element by element: numba reference-counts arrays
    passed to calls, and counters shared between threads would serialise them.
    """
    s = s_in.copy()
    meta = meta_in.copy()
    tab = tab_in.copy()
    pv = pv_in.copy()
    C = s.shape[1]
    rows = out.shape[1]
    full = rows == P.NF  # full next states (behaviour rows and entries) rather than physical rows only
    acc = np.empty(C)
    dirs = np.empty(C)
    scale = np.empty(C)
    th = _shared_theta(s)
    new_th = np.empty(P.N_THETA)
    rk = np.empty(rnd.shape[1])
    o = np.empty((P.NF, C))
    om = np.empty(P.N_META)
    oi = np.empty(P.N_INFO)
    for k in range(lo, hi):
        for i in range(1, C):
            for q in range(P.N_THETA):
                th[q, i] = thetas[k, i, q]
        for j in range(rk.shape[0]):
            rk[j] = rnd[k, j]
        n_hard = call_step_physics(s, th, 0, tab, n, meta, ego_acc, ego_lat, False, rk, pv, o, om, acc, dirs, scale)
        entered = -1
        if full:
            for q in range(P.N_THETA):
                for i in range(C):
                    o[P.TH0 + q, i] = th[q, i]
            if pv[P.P_ENTRY] > 0.5:
                entered = try_entry(o, om, rk[C:], pv, new_th)
        finish_step(s[P.Y, 0], o, om, pv, n_hard, dirs[0], entered, oi)
        for f in range(rows):
            for i in range(C):
                out[k, f, i] = o[f, i]
        for j in range(P.N_META):
            out_meta[k, j] = om[j]
        for j in range(P.N_INFO):
            out_info[k, j] = oi[j]


@kernel
def _shared_serial(
    s: np.ndarray,
    meta: np.ndarray,
    thetas: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    rnd: np.ndarray,
    pv: np.ndarray,
    out: np.ndarray,
    out_meta: np.ndarray,
    out_info: np.ndarray,
) -> None:
    """Single-threaded shared-state batch step."""
    tab, n = _tables(s, pv)
    _shared_range(s, meta, tab, n, thetas, ego_acc, ego_lat, rnd, pv, out, out_meta, out_info, 0, thetas.shape[0])


@parallel_kernel
def _shared_parallel(
    s: np.ndarray,
    meta: np.ndarray,
    thetas: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    rnd: np.ndarray,
    pv: np.ndarray,
    out: np.ndarray,
    out_meta: np.ndarray,
    out_info: np.ndarray,
    n_chunks: int,
) -> None:
    """Shared-state batch step, chunks of scenes spread over numba's threads."""
    tab, n = _tables(s, pv)
    K = thetas.shape[0]
    for c in prange(n_chunks):
        lo, hi = c * K // n_chunks, (c + 1) * K // n_chunks
        _shared_range(s, meta, tab, n, thetas, ego_acc, ego_lat, rnd, pv, out, out_meta, out_info, lo, hi)


@internal_kernel
def _particles_range(
    s_in: np.ndarray,
    meta_in: np.ndarray,
    tab_in: np.ndarray,
    n: int,
    theta: np.ndarray,
    tracked: np.ndarray,
    weigh: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    rnd: np.ndarray,
    pv_in: np.ndarray,
    obs: np.ndarray,
    w_out: np.ndarray,
    lo: int,
    hi: int,
) -> None:
    """Particle scenes lo..hi-1 of step_particles (private copies as in _shared_range)."""
    s = s_in.copy()
    meta = meta_in.copy()
    tab = tab_in.copy()
    pv = pv_in.copy()
    C = s.shape[1]
    gate_x = pv[P.P_GATE_X]
    dt = pv[P.P_DT]
    gamma_lane = pv[P.P_GAMMA_LANE]
    acc = np.empty(C)
    dirs = np.empty(C)
    scale = np.empty(C)
    th = _shared_theta(s)
    rk = np.empty(C)
    o = np.empty((P.NF, C))
    om = np.empty(P.N_META)
    for k in range(lo, hi):
        for i in range(1, C):
            if tracked[i]:
                for q in range(P.N_THETA):
                    th[q, i] = theta[i, k, q]
        for j in range(C):
            rk[j] = rnd[k, j]
        call_step_physics(s, th, 0, tab, n, meta, ego_acc, ego_lat, False, rk, pv, o, om, acc, dirs, scale)
        for c in range(1, C):
            if weigh[c]:
                w_out[c, k] = likelihood(
                    o[P.X, c],
                    o[P.Y, c],
                    o[P.V, c],
                    th[P.A_MAX, c],
                    obs[P.X, c],
                    obs[P.Y, c],
                    obs[P.V, c],
                    gate_x,
                    dt,
                    gamma_lane,
                )


@kernel
def _particles_serial(
    s: np.ndarray,
    meta: np.ndarray,
    theta: np.ndarray,
    tracked: np.ndarray,
    weigh: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    rnd: np.ndarray,
    pv: np.ndarray,
    obs: np.ndarray,
    w_out: np.ndarray,
) -> None:
    """Single-threaded step_particles."""
    tab, n = _tables(s, pv)
    K = theta.shape[1]
    _particles_range(s, meta, tab, n, theta, tracked, weigh, ego_acc, ego_lat, rnd, pv, obs, w_out, 0, K)


@parallel_kernel
def _particles_parallel(
    s: np.ndarray,
    meta: np.ndarray,
    theta: np.ndarray,
    tracked: np.ndarray,
    weigh: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    rnd: np.ndarray,
    pv: np.ndarray,
    obs: np.ndarray,
    w_out: np.ndarray,
    n_chunks: int,
) -> None:
    """step_particles, chunks of particle scenes spread over numba's threads."""
    tab, n = _tables(s, pv)
    K = theta.shape[1]
    for c in prange(n_chunks):
        lo, hi = c * K // n_chunks, (c + 1) * K // n_chunks
        _particles_range(
            s,
            meta,
            tab,
            n,
            theta,
            tracked,
            weigh,
            ego_acc,
            ego_lat,
            rnd,
            pv,
            obs,
            w_out,
            lo,
            hi,
        )


@internal_kernel
def _independent_range(
    states: np.ndarray,
    metas: np.ndarray,
    ego_acc: np.ndarray,
    ego_lat: np.ndarray,
    rnd: np.ndarray,
    pv_in: np.ndarray,
    out: np.ndarray,
    out_meta: np.ndarray,
    out_info: np.ndarray,
    lo: int,
    hi: int,
) -> None:
    """Scenes lo..hi-1 of an independent batch, on private copies (see _shared_range)."""
    C = states.shape[2]
    pv = pv_in.copy()
    work = np.empty((3, C))
    th = np.empty(P.N_THETA)
    sk = np.empty((P.NF, C))
    mk = np.empty(P.N_META)
    rk = np.empty(rnd.shape[1])
    o = np.empty((P.NF, C))
    om = np.empty(P.N_META)
    oi = np.empty(P.N_INFO)
    for k in range(lo, hi):
        for f in range(P.NF):
            for i in range(C):
                sk[f, i] = states[k, f, i]
        for j in range(P.N_META):
            mk[j] = metas[k, j]
        for j in range(rk.shape[0]):
            rk[j] = rnd[k, j]
        call_step_core(sk, mk, ego_acc[k], ego_lat[k], False, rk, pv, o, om, oi, work, th)
        for f in range(P.NF):
            for i in range(C):
                out[k, f, i] = o[f, i]
        for j in range(P.N_META):
            out_meta[k, j] = om[j]
        for j in range(P.N_INFO):
            out_info[k, j] = oi[j]


@kernel
def _independent_serial(
    states: np.ndarray,
    metas: np.ndarray,
    ego_acc: np.ndarray,
    ego_lat: np.ndarray,
    rnd: np.ndarray,
    pv: np.ndarray,
    out: np.ndarray,
    out_meta: np.ndarray,
    out_info: np.ndarray,
) -> None:
    """Single-threaded independent batch step."""
    _independent_range(states, metas, ego_acc, ego_lat, rnd, pv, out, out_meta, out_info, 0, states.shape[0])


@parallel_kernel
def _independent_parallel(
    states: np.ndarray,
    metas: np.ndarray,
    ego_acc: np.ndarray,
    ego_lat: np.ndarray,
    rnd: np.ndarray,
    pv: np.ndarray,
    out: np.ndarray,
    out_meta: np.ndarray,
    out_info: np.ndarray,
    n_chunks: int,
) -> None:
    """Independent batch step, chunks of scenes spread over numba's threads."""
    K = states.shape[0]
    for c in prange(n_chunks):
        _independent_range(
            states,
            metas,
            ego_acc,
            ego_lat,
            rnd,
            pv,
            out,
            out_meta,
            out_info,
            c * K // n_chunks,
            (c + 1) * K // n_chunks,
        )


def work_chunks(k: int) -> int:
    """Work units for the parallel kernels over k items (scenes, particles): several per thread, at least 64 items
    each."""
    return max(1, min(k // 64, 8 * get_num_threads()))


def run_parallel(kernel_fn: Callable[..., None], *args: object) -> None:
    """Call a prange kernel with dynamic scheduling (chunks of one work unit): a thread slowed by another process
    then does less of the batch instead of holding everyone up; results do not depend on the schedule."""
    old = get_parallel_chunksize()
    set_parallel_chunksize(1)
    try:
        kernel_fn(*args)
    finally:
        set_parallel_chunksize(old)


def _check_rnd(rnd: np.ndarray, k: int, width: int) -> np.ndarray:
    rnd = np.ascontiguousarray(rnd, dtype=np.float64)
    if rnd.shape != (k, width):
        raise ValueError(f"rnd must have shape {(k, width)}, got {rnd.shape}")
    return rnd


def step_shared(
    s: np.ndarray,
    meta: np.ndarray,
    thetas: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    rnd: np.ndarray,
    pv: np.ndarray,
    *,
    entries: bool = False,
    parallel: bool = True,
    out: SharedBatch | None = None,
) -> SharedBatch:
    """Step K scenes sharing physical state (s, meta) with behaviour matrices thetas (K, C, 8) (issue 2 item 5).

    `thetas[:, 0]` is ignored (the ego keeps its row of s).  Scene entry is off by default (particle propagation)
    and the output holds the physical rows (K, TH0, C); with entries=True it holds full next states (K, NF, C),
    behaviour rows and each scene's new car included.  `out` may supply the arrays.
    """
    s = np.ascontiguousarray(s, dtype=np.float64)
    C = s.shape[1]
    thetas = np.ascontiguousarray(thetas, dtype=np.float64)
    if thetas.ndim != 3 or thetas.shape[1:] != (C, P.N_THETA):
        raise ValueError(f"thetas must have shape (K, {C}, {P.N_THETA}), got {thetas.shape}")
    K = thetas.shape[0]
    rnd = _check_rnd(rnd, K, P.n_rand(C))
    pv = np.array(pv, dtype=np.float64)
    pv[P.P_ENTRY] = 1.0 if entries else 0.0
    rows = P.NF if entries else P.TH0
    if out is None:
        out = SharedBatch(np.empty((K, rows, C)), np.empty((K, P.N_META)), np.empty((K, P.N_INFO)))
    elif out.phys.shape != (K, rows, C):
        raise ValueError(f"out.phys must have shape {(K, rows, C)}, got {out.phys.shape}")
    meta = np.ascontiguousarray(meta, dtype=np.float64)
    args = (s, meta, thetas, float(ego_acc), int(ego_lat), rnd, pv, *out)
    if parallel:
        run_parallel(_shared_parallel, *args, work_chunks(K))
    else:
        _shared_serial(*args)
    return out


def step_particles(
    s: np.ndarray,
    meta: np.ndarray,
    theta: np.ndarray,
    tracked: np.ndarray,
    weigh: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    rnd: np.ndarray,
    pv: np.ndarray,
    next_obs: np.ndarray,
    *,
    parallel: bool = True,
    w_out: np.ndarray | None = None,
) -> np.ndarray:
    """A particle filter's propagation and weighing (SPEC §6) in one pass over K particle scenes that share the
    physical state (s, meta) and the ego's action.

    Scene k gives each car i with tracked[i] its particle theta[i, k] (theta is the filter's (C, K, 8)), every other
    car its row of s.  Entries are off, so `rnd` is each scene's C noise uniforms (K, C).  Weighing in the same pass
    reads each scene's step while it is in cache, and no (K, TH0, C) array of next states is written.

    Returns w_out (C, K): for each car c with weigh[c], the SPEC §6 likelihood of its observed next state next_obs
    (NF, C) given scene k's step (core.observation); other rows are not written.
    """
    s = np.ascontiguousarray(s, dtype=np.float64)
    C = s.shape[1]
    if theta.ndim != 3 or theta.shape[0] != C or theta.shape[2] != P.N_THETA or not theta.flags.c_contiguous:
        raise ValueError(f"theta must be C-contiguous with shape ({C}, K, {P.N_THETA}), got {theta.shape}")
    K = theta.shape[1]
    rnd = _check_rnd(rnd, K, C)
    pv = np.array(pv, dtype=np.float64)
    pv[P.P_ENTRY] = 0.0
    if w_out is None:
        w_out = np.zeros((C, K))
    meta = np.ascontiguousarray(meta, dtype=np.float64)
    tracked = np.ascontiguousarray(tracked, dtype=np.bool_)
    weigh = np.ascontiguousarray(weigh, dtype=np.bool_)
    obs = np.ascontiguousarray(next_obs, dtype=np.float64)
    args = (s, meta, theta, tracked, weigh, float(ego_acc), int(ego_lat), rnd, pv, obs, w_out)
    if parallel:
        run_parallel(_particles_parallel, *args, work_chunks(K))
    else:
        _particles_serial(*args)
    return w_out


def step_independent(
    states: np.ndarray,
    metas: np.ndarray,
    ego_acc: np.ndarray,
    ego_lat: np.ndarray,
    rnd: np.ndarray,
    pv: np.ndarray,
    *,
    entries: bool = True,
    parallel: bool = True,
    out: IndependentBatch | None = None,
) -> IndependentBatch:
    """Step K independent scenes (K, NF, C) with per-scene ego accelerations and lateral requests (issue 2 item 5)."""
    states = np.ascontiguousarray(states, dtype=np.float64)
    if states.ndim != 3 or states.shape[1] != P.NF:
        raise ValueError(f"states must have shape (K, {P.NF}, C), got {states.shape}")
    K, _, C = states.shape
    metas = np.ascontiguousarray(metas, dtype=np.float64).reshape(K, P.N_META)
    ego_acc = np.ascontiguousarray(np.broadcast_to(ego_acc, (K,)), dtype=np.float64)
    ego_lat = np.ascontiguousarray(np.broadcast_to(ego_lat, (K,)), dtype=np.int64)
    rnd = _check_rnd(rnd, K, P.n_rand(C))
    pv = np.array(pv, dtype=np.float64)
    pv[P.P_ENTRY] = 1.0 if entries else 0.0
    if out is None:
        out = IndependentBatch(np.empty_like(states), np.empty((K, P.N_META)), np.empty((K, P.N_INFO)))
    if parallel:
        run_parallel(_independent_parallel, states, metas, ego_acc, ego_lat, rnd, pv, *out, work_chunks(K))
    else:
        _independent_serial(states, metas, ego_acc, ego_lat, rnd, pv, *out)
    return out
