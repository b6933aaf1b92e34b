"""Compiled pieces of the filter update: resampling, propagation of M joint scenes, and the SPEC §6 likelihood."""

from __future__ import annotations

import numpy as np

from core import params as P
from core.jit import kernel
from core.step import step_core


@kernel
def car_likelihood(
    x_pred: float, y_pred: float, v_pred: float, a_p: float, x_obs: float, y_obs: float, v_obs: float, pv: np.ndarray
) -> float:
    """Triangular speed density with half-width a_p dt / 2, wrong-lane factor and x gate (SPEC §6)."""
    if abs(x_pred - x_obs) >= pv[P.P_GATE_X]:
        return 0.0
    dy = abs(y_pred - y_obs)
    if dy >= 1.0 - 1e-9:
        return 0.0
    h = a_p * pv[P.P_DT] / 2.0
    w = max(0.0, h - abs(v_obs - v_pred)) / (h * h)
    if dy > 1e-6:
        w *= pv[P.P_GAMMA_LANE]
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
def propagate_and_weigh(
    s: np.ndarray,
    meta: np.ndarray,
    thetas: np.ndarray,
    tracked: np.ndarray,
    weigh: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    obs: np.ndarray,
    pv: np.ndarray,
    rng: np.random.Generator,
    w_out: np.ndarray,
) -> None:
    """Propagate M scenes (scene m: car c has behaviour thetas[c, m]) one step; weigh each car's particle.

    thetas: (C, M, 8); tracked[c]: car c's particles drive it (every other present car keeps its behaviour in s);
    weigh[c]: car c is also in obs with the same id and gets weights in w_out (C, M).  Entries are off in pv, so
    every scene keeps its slots.
    """
    C = s.shape[1]
    M = thetas.shape[1]
    a = s.copy()
    b = np.empty_like(s)
    mb = np.empty_like(meta)
    rnd = np.empty(P.n_rand(C))
    info = np.empty(P.N_INFO)
    work = np.empty((3, C))
    th = np.empty(P.N_THETA)
    for m in range(M):
        for c in range(1, C):
            if tracked[c]:
                for k in range(P.N_THETA):
                    a[P.TH0 + k, c] = thetas[c, m, k]
        for i in range(C):
            rnd[i] = rng.random()
        step_core(a, meta, ego_acc, ego_lat, False, rnd, pv, b, mb, info, work, th)
        for c in range(1, C):
            if weigh[c]:
                w_out[c, m] = car_likelihood(
                    b[P.X, c], b[P.Y, c], b[P.V, c], thetas[c, m, P.A_MAX], obs[P.X, c], obs[P.Y, c], obs[P.V, c], pv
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
