"""Compiled behaviour draws and the heuristic rollout the searches use (SPEC §7)."""

from __future__ import annotations

import numpy as np

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.actions import heuristic_pick
from lanechange.core.arrays import stack_floats
from lanechange.core.copula import draw_theta
from lanechange.core.filters.kernels import sample_index
from lanechange.core.jit import internal_kernel
from lanechange.core.step import N_WORK, call_step_core, draw_step_randoms


@internal_kernel
def redraw_all(s: np.ndarray, pv: np.ndarray, rs: np.ndarray, th: np.ndarray) -> None:
    """Draw every other car's behaviour afresh from Θ (the Naive MDP's transition model, at every step of its
    searches and rollouts): car after car, the numbers draw_theta would draw.

    At ρ = 0 (8 uniforms per car) and ρ = 1 (one), all the cars' uniforms are drawn first in one pass with the
    generator's state in registers, then mapped as draw_theta maps them (the same bits): a draw_theta call per car
    cost about twice its draws (issue 31 item 3)."""
    C = s.shape[1]
    if pv[P.P_SQRT_RHO] == 0.0 or pv[P.P_SQRT_1MRHO] == 0.0:
        per_car = P.N_THETA if pv[P.P_SQRT_RHO] == 0.0 else 1
        m = 0
        for c in range(1, C):
            if s[P.PRES, c] > 0.5:
                m += 1
        u = stack_floats(P.N_THETA * C)
        pcg64.uniforms_then_normals(rs, u, per_car * m, 0)
        j = 0
        for c in range(1, C):
            if s[P.PRES, c] < 0.5:
                continue
            for k in range(P.N_THETA):
                lo = pv[P.P_TH_LO + k]
                s[P.TH0 + k, c] = lo + u[j + k if per_car == P.N_THETA else j] * (pv[P.P_TH_HI + k] - lo)
            j += per_car
        return
    for c in range(1, C):
        if s[P.PRES, c] > 0.5:
            draw_theta(rs, pv, th)
            for k in range(P.N_THETA):
                s[P.TH0 + k, c] = th[k]


@internal_kernel
def draw_from_belief(
    s: np.ndarray,
    bel_theta: np.ndarray,
    bel_cdf: np.ndarray,
    tracked: np.ndarray,
    pv: np.ndarray,
    rs: np.ndarray,
    th: np.ndarray,
) -> None:
    """Give each car of s a behaviour drawn from its filter particles (the prior for untracked cars)."""
    for c in range(1, s.shape[1]):
        if s[P.PRES, c] < 0.5:
            continue
        if tracked[c]:
            i = sample_index(bel_cdf[c], pcg64.random(rs))
            for k in range(P.N_THETA):
                s[P.TH0 + k, c] = bel_theta[c, i, k]
        else:
            draw_theta(rs, pv, th)
            for k in range(P.N_THETA):
                s[P.TH0 + k, c] = th[k]


@internal_kernel
def rollout(
    s: np.ndarray,
    meta: np.ndarray,
    pv: np.ndarray,
    rs: np.ndarray,
    depth: int,
    redraw: bool,
    record: bool,
    rx: np.ndarray,
    ry: np.ndarray,
    rid: np.ndarray,
    rdist: np.ndarray,
    rtime: np.ndarray,
) -> float:
    """Discounted heuristic-policy return for `depth` steps; optionally records positions (row 0 = the start)."""
    C = s.shape[1]
    a = s.copy()
    b = np.empty_like(s)
    ma = meta.copy()
    mb = np.empty_like(meta)
    rnd = np.empty(P.n_rand(C))
    info = np.empty(P.N_INFO)
    work = np.empty((N_WORK, C))
    th = np.empty(P.N_THETA)
    gamma = pv[P.P_GAMMA]
    disc = 1.0
    total = 0.0
    if record:
        record_row(a, ma, 0, rx, ry, rid, rdist, rtime)
    for t in range(depth):
        _, ax, ay = heuristic_pick(a, pv)
        if redraw:
            redraw_all(a, pv, rs, th)
        draw_step_randoms(rs, rnd, C)
        call_step_core(a, ma, ax, ay, False, rnd, pv, b, mb, info, work, th)
        total += disc * info[P.I_REWARD]
        disc *= gamma
        a, b = b, a
        ma, mb = mb, ma
        if record:
            record_row(a, ma, t + 1, rx, ry, rid, rdist, rtime)
        if info[P.I_TERM] != P.TERM_NONE:
            break
    return total


@internal_kernel
def record_row(
    s: np.ndarray,
    meta: np.ndarray,
    t: int,
    rx: np.ndarray,
    ry: np.ndarray,
    rid: np.ndarray,
    rdist: np.ndarray,
    rtime: np.ndarray,
) -> None:
    """Write the cars' positions of s into row t of the rollout record."""
    for c in range(s.shape[1]):
        if s[P.PRES, c] > 0.5:
            rx[t, c] = s[P.X, c]
            ry[t, c] = s[P.Y, c]
            rid[t, c] = int(s[P.ID, c])
    rdist[t] = meta[P.M_DIST]
    rtime[t] = meta[P.M_TIME]
