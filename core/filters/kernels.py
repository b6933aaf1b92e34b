"""Compiled pieces of the filter update: resampling, the SPEC §6 likelihood of propagated particle scenes, and
particle draws for the planners (the propagation itself is core.batch.step_particles).

The update's two passes over all cars come in a serial and a parallel twin over one range body (resampling: one
car per work item; weighing: chunks of particles), so the belief does not depend on the number of threads."""

from __future__ import annotations

import numpy as np
from numba import prange

from core import params as P
from core.jit import kernel, parallel_kernel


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
def low_variance_row(w: np.ndarray, c: int, u0: float, out: np.ndarray) -> None:
    """Systematic (low-variance) resampling of M indices from the weights w[c] (M,), not necessarily normalised,
    into out[c] (the rows of whole arrays: a kernel on numba's threads must not pass slices, see resample_cars)."""
    m = w.shape[1]
    total = 0.0
    for i in range(m):
        total += w[c, i]
    step = total / m
    u = u0 * step
    cum = w[c, 0]
    i = 0
    for k in range(m):
        while u > cum and i < m - 1:
            i += 1
            cum += w[c, i]
        out[c, k] = i
        u += step


@kernel
def _resample_range(
    weights: np.ndarray,
    u0: np.ndarray,
    perms: np.ndarray,
    cars: np.ndarray,
    theta: np.ndarray,
    out: np.ndarray,
    pick: np.ndarray,
    idx: np.ndarray,
    lo: int,
    hi: int,
) -> None:
    """Slots cars[lo:hi] of resample_cars."""
    m = theta.shape[1]
    for j in range(lo, hi):
        c = cars[j]
        low_variance_row(weights, c, u0[c], idx)
        for k in range(m):  # the low-variance picks in the order of the shuffle
            p = idx[c, perms[c, k]]
            pick[c, k] = p
            for q in range(P.N_THETA):
                out[c, k, q] = theta[c, p, q]


@kernel
def resample_cars(
    weights: np.ndarray,
    u0: np.ndarray,
    perms: np.ndarray,
    cars: np.ndarray,
    theta: np.ndarray,
    out: np.ndarray,
    pick: np.ndarray,
    idx: np.ndarray,
) -> None:
    """Resample the particles theta[c] (M, 8) of every slot c in `cars` into out[c] (SPEC §6): low-variance
    indices from weights[c] and u0[c], taken in the order of the permutation perms[c] (the caller draws u0 and the
    permutations with numpy, so an episode draws the same numbers as ever); pick[c] (M,) receives the particles
    picked, out[c, k] = theta[c, pick[c, k]].  idx (C, M) is scratch; other slots of out and pick are not written."""
    _resample_range(weights, u0, perms, cars, theta, out, pick, idx, 0, cars.shape[0])


@parallel_kernel
def resample_cars_parallel(
    weights: np.ndarray,
    u0: np.ndarray,
    perms: np.ndarray,
    cars: np.ndarray,
    theta: np.ndarray,
    out: np.ndarray,
    pick: np.ndarray,
    idx: np.ndarray,
) -> None:
    """resample_cars with the cars spread over numba's threads.  The body gets whole arrays and a car's index:
    with array slices made in the prange loop (numba reference-counts them) this call took 8 ms instead of 0.5."""
    for j in prange(cars.shape[0]):
        _resample_range(weights, u0, perms, cars, theta, out, pick, idx, j, j + 1)


@kernel
def _weigh_range(
    phys: np.ndarray,
    thetas: np.ndarray,
    weigh: np.ndarray,
    obs: np.ndarray,
    pv: np.ndarray,
    w_out: np.ndarray,
    lo: int,
    hi: int,
) -> None:
    """Particles lo..hi-1 of weigh_particles."""
    C = phys.shape[2]
    gate_x = pv[P.P_GATE_X]
    dt = pv[P.P_DT]
    gamma_lane = pv[P.P_GAMMA_LANE]
    for m in range(lo, hi):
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
def weigh_particles(
    phys: np.ndarray, thetas: np.ndarray, weigh: np.ndarray, obs: np.ndarray, pv: np.ndarray, w_out: np.ndarray
) -> None:
    """SPEC §6 likelihood of every particle scene: w_out[c, m] for the cars with weigh[c].

    phys: (M, TH0, C) next physical rows of the propagated scenes (core.batch.step_particles); thetas: (C, M, 8) the
    cars' particles (the speed density's width uses the particle's a); obs: (NF, C) the observed next state.
    """
    _weigh_range(phys, thetas, weigh, obs, pv, w_out, 0, phys.shape[0])


@parallel_kernel
def weigh_particles_parallel(
    phys: np.ndarray,
    thetas: np.ndarray,
    weigh: np.ndarray,
    obs: np.ndarray,
    pv: np.ndarray,
    w_out: np.ndarray,
    n_chunks: int,
) -> None:
    """weigh_particles with chunks of particles spread over numba's threads."""
    M = phys.shape[0]
    for k in prange(n_chunks):
        _weigh_range(phys, thetas, weigh, obs, pv, w_out, k * M // n_chunks, (k + 1) * M // n_chunks)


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
