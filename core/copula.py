"""Behaviour distributions Θ (SPEC §3): independent, fully correlated and Gaussian-copula parameter draws."""

from __future__ import annotations

import math

import numpy as np

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.arrays import stack_floats
from lanechange.core.jit import internal_kernel, kernel
from lanechange.core.settings import ModelSettings


@internal_kernel
def phi(z: float) -> float:
    """Standard normal CDF."""
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


@kernel
def theta_from_normals(z: np.ndarray, pv: np.ndarray, out: np.ndarray) -> None:
    """Map 9 standard normals (common w, then e_1..e_8) to a parameter vector.

    z_k = sqrt(rho) w + sqrt(1-rho) e_k has covariance rho 11ᵀ + (1-rho) I, so u_k = Φ(z_k) is the Gaussian copula;
    rho = 0 gives independent uniforms and rho = 1 one common aggressiveness (SPEC §3).
    """
    sr = pv[P.P_SQRT_RHO]
    s1 = pv[P.P_SQRT_1MRHO]
    for k in range(P.N_THETA):
        u = phi(sr * z[P.Z_COMMON] + s1 * z[P.Z_THETA + k])
        lo = pv[P.P_TH_LO + k]
        out[k] = lo + u * (pv[P.P_TH_HI + k] - lo)


@internal_kernel
def theta_from_u(u: float, pv: np.ndarray, out: np.ndarray) -> None:
    """Parameters of aggressiveness u (u = 1 is the aggressive end of every parameter)."""
    for k in range(P.N_THETA):
        lo = pv[P.P_TH_LO + k]
        out[k] = lo + u * (pv[P.P_TH_HI + k] - lo)


@kernel
def draw_theta(rs: np.ndarray, pv: np.ndarray, out: np.ndarray) -> None:
    """One draw from Θ with the PCG64 kernel state rs (core.pcg64); ρ = 0 and ρ = 1 draw their uniforms directly
    (same law, no erf)."""
    if pv[P.P_SQRT_RHO] == 0.0:
        for k in range(P.N_THETA):
            lo = pv[P.P_TH_LO + k]
            out[k] = lo + pcg64.random(rs) * (pv[P.P_TH_HI + k] - lo)
        return
    if pv[P.P_SQRT_1MRHO] == 0.0:
        theta_from_u(pcg64.random(rs), pv, out)
        return
    z = stack_floats(P.N_THETA + 1)
    for k in range(P.N_THETA + 1):
        z[k] = pcg64.standard_normal(rs)
    theta_from_normals(z, pv, out)


def sample_u(settings: ModelSettings, n: int, rng: np.random.Generator) -> np.ndarray:
    """n draws of u in [0,1]^8 from the copula of SPEC §3 (vectorised, for filters and tests)."""
    from scipy.special import ndtr  # here, not at import: the env never samples, and scipy.special is 0.25 s more

    w = rng.standard_normal((n, 1))
    e = rng.standard_normal((n, P.N_THETA))
    return ndtr(math.sqrt(settings.rho) * w + math.sqrt(1.0 - settings.rho) * e)


def u_to_theta(u: np.ndarray, settings: ModelSettings) -> np.ndarray:
    """Map u of shape (..., 8) to parameter vectors."""
    lo, hi = settings.theta_bounds()
    return lo + np.asarray(u, dtype=float) * (hi - lo)


def aggressiveness_to_theta(u: np.ndarray, settings: ModelSettings) -> np.ndarray:
    """Map scalar aggressiveness values, shape (...), to parameter vectors of shape (..., 8)."""
    return u_to_theta(np.asarray(u, dtype=float)[..., None], settings)


def theta_to_u(theta: np.ndarray, settings: ModelSettings) -> np.ndarray:
    """Inverse of u_to_theta per parameter; the mean over the 8 entries is the car's aggressiveness."""
    lo, hi = settings.theta_bounds()
    return (np.asarray(theta) - lo) / (hi - lo)


def aggressiveness(theta: np.ndarray, settings: ModelSettings) -> np.ndarray:
    """Mean normalised parameter in [0, 1] (0 timid, 1 aggressive): the colour of a car in the views."""
    return theta_to_u(theta, settings).mean(axis=-1)


def sample_theta(settings: ModelSettings, n: int, rng: np.random.Generator) -> np.ndarray:
    """n parameter vectors from Θ, shape (n, 8)."""
    return u_to_theta(sample_u(settings, n, rng), settings)
