"""Compiled pieces of the filter update: resampling, the SPEC §6 likelihood of propagated particle scenes, and
particle draws for the planners (the propagation itself is core.batch.step_particles)."""

from __future__ import annotations

import numpy as np

from core import params as P
from core.jit import kernel


@kernel
def car_likelihood(
    x_pred: float, y_pred: float, v_pred: float, a_p: float, x_obs: float, y_obs: float, v_obs: float, pv: np.ndarray
) -> float:
    """Triangular speed density with half-width a_p dt / 2, wrong-lane factor and x gate (SPEC §6)."""
    return likelihood(x_pred, y_pred, v_pred, a_p, x_obs, y_obs, v_obs, pv[P.P_GATE_X], pv[P.P_DT], pv[P.P_GAMMA_LANE])


@kernel
def likelihood(
    x_pred: float,
    y_pred: float,
    v_pred: float,
    a_p: float,
    x_obs: float,
    y_obs: float,
    v_obs: float,
    gate_x: float,
    dt: float,
    gamma_lane: float,
) -> float:
    """car_likelihood with the settings as scalars: numba passes an array argument at a cost that, once per
    particle and car, took three quarters of the likelihood pass."""
    if abs(x_pred - x_obs) >= gate_x:
        return 0.0
    dy = abs(y_pred - y_obs)
    if dy >= 1.0 - 1e-9:
        return 0.0
    h = a_p * dt / 2.0
    w = max(0.0, h - abs(v_obs - v_pred)) / (h * h)
    if dy > 1e-6:
        w *= gamma_lane
    return w


@kernel
def low_variance_indices(w: np.ndarray, m: int, u0: float, out: np.ndarray) -> None:
    """Systematic (low-variance) resampling of m indices from weights w (not necessarily normalised)."""
    total = 0.0
    for i in range(w.shape[0]):
        total += w[i]
    step = total / m
    u = u0 * step
    c = w[0]
    i = 0
    for k in range(m):
        while u > c and i < w.shape[0] - 1:
            i += 1
            c += w[i]
        out[k] = i
        u += step


@kernel
def resample_car(
    weights: np.ndarray,
    u0: float,
    perm: np.ndarray,
    theta: np.ndarray,
    idx: np.ndarray,
    pick: np.ndarray,
    moved: np.ndarray,
) -> None:
    """Resample one car's particles theta (M, 8) in place (SPEC §6): low-variance indices from `weights` and u0,
    taken in the order of `perm` (the caller draws u0 and perm with numpy, so an episode draws the same numbers as
    ever), into pick (M,); idx (M,) and moved (M, 8) are scratch."""
    m = theta.shape[0]
    low_variance_indices(weights, m, u0, idx)
    for j in range(m):  # idx is sorted: a forward read of theta
        for q in range(P.N_THETA):
            moved[j, q] = theta[idx[j], q]
    for k in range(m):  # then the shuffle, out of the copy just written (in cache)
        pick[k] = idx[perm[k]]
        for q in range(P.N_THETA):
            theta[k, q] = moved[perm[k], q]


@kernel
def weigh_particles(
    phys: np.ndarray, thetas: np.ndarray, weigh: np.ndarray, obs: np.ndarray, pv: np.ndarray, w_out: np.ndarray
) -> None:
    """SPEC §6 likelihood of every particle scene: w_out[c, m] for the cars with weigh[c].

    phys: (M, TH0, C) next physical rows of the propagated scenes (core.batch.step_particles); thetas: (C, M, 8) the
    cars' particles (the speed density's width uses the particle's a); obs: (NF, C) the observed next state.
    """
    M = phys.shape[0]
    C = phys.shape[2]
    gate_x = pv[P.P_GATE_X]
    dt = pv[P.P_DT]
    gamma_lane = pv[P.P_GAMMA_LANE]
    for m in range(M):
        for c in range(1, C):
            if weigh[c]:
                w_out[c, m] = likelihood(
                    phys[m, P.X, c],
                    phys[m, P.Y, c],
                    phys[m, P.V, c],
                    thetas[c, m, P.A_MAX],
                    obs[P.X, c],
                    obs[P.Y, c],
                    obs[P.V, c],
                    gate_x,
                    dt,
                    gamma_lane,
                )


@kernel
def sample_index(cdf: np.ndarray, u: float) -> int:
    """Index i with cdf[i-1] <= u * cdf[-1] < cdf[i] (binary search)."""
    target = u * cdf[cdf.shape[0] - 1]
    lo = 0
    hi = cdf.shape[0] - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if cdf[mid] > target:
            hi = mid
        else:
            lo = mid + 1
    return lo
