"""The SPEC §6 observation model: how likely a car's observed next state is, given the state a simulated step
predicted for it.  The particle filters weigh their particle scenes with it (core.batch.step_particles) and POMCPOW
weighs its particles at observation nodes (core.planners.models)."""

from __future__ import annotations

import numpy as np

from lanechange.core import params as P
from lanechange.core.jit import internal_kernel, kernel


@kernel
def car_likelihood(
    x_pred: float, y_pred: float, v_pred: float, a_p: float, x_obs: float, y_obs: float, v_obs: float, pv: np.ndarray
) -> float:
    """Triangular speed density with half-width a_p dt / 2, wrong-lane factor and x gate (SPEC §6)."""
    return likelihood(x_pred, y_pred, v_pred, a_p, x_obs, y_obs, v_obs, pv[P.P_GATE_X], pv[P.P_DT], pv[P.P_GAMMA_LANE])


@internal_kernel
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
