"""Compiled pieces of the filter update: resampling (a serial and a parallel twin over one range body, one car per
work item, so the belief does not depend on the number of threads), and particle draws for the planners.  The
propagation and the weighing are one pass of core.batch.step_particles, the likelihood core.observation's."""

from __future__ import annotations

import numpy as np
from numba import prange

from lanechange.core import params as P
from lanechange.core.jit import internal_kernel, kernel, parallel_kernel


@internal_kernel
def low_variance_row(w: np.ndarray, c: int, u0: float, out: np.ndarray) -> None:
    """Systematic (low-variance) resampling of M indices from the weights w[c] (M,), not necessarily normalised,
    into out[c]."""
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


@internal_kernel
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


@internal_kernel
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
