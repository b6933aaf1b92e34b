"""Behaviour distributions Θ (SPEC §3): uniform marginals, copula correlation, ρ = 1, expansion and truncation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.special import ndtri

from lanechange.core import params as P
from lanechange.core.copula import aggressiveness, sample_theta, sample_u, theta_from_normals, theta_to_u, u_to_theta
from lanechange.core.settings import ModelSettings

N = 20_000


def kernel_draws(settings: ModelSettings, n: int, seed: int) -> np.ndarray:
    """Parameter vectors as scene entry draws them: the compiled map of 9 standard normals."""
    z = np.random.default_rng(seed).standard_normal((n, 9))
    pv = settings.vector()
    out = np.empty((n, 8))
    for k in range(n):
        theta_from_normals(z[k], pv, out[k])
    return out


@pytest.mark.parametrize("rho", [0.0, 0.75, 1.0])
@pytest.mark.parametrize("source", ["numpy", "kernel"])
def test_marginals_uniform_between_timid_and_aggressive(rho, source):
    settings = ModelSettings(rho=rho)
    theta = sample_theta(settings, N, np.random.default_rng(1)) if source == "numpy" else kernel_draws(settings, N, 1)
    for k in range(8):
        lo, hi = sorted((P.TIMID[k], P.AGGRESSIVE[k]))
        assert theta[:, k].min() >= lo and theta[:, k].max() <= hi
        assert stats.kstest(theta[:, k], stats.uniform(loc=lo, scale=hi - lo).cdf).pvalue > 1e-3


@pytest.mark.parametrize("rho", [0.0, 0.2, 0.5, 0.75, 0.9])
@pytest.mark.parametrize("source", ["numpy", "kernel"])
def test_normal_scores_correlation_is_rho(rho, source):
    settings = ModelSettings(rho=rho)
    theta = sample_theta(settings, N, np.random.default_rng(2)) if source == "numpy" else kernel_draws(settings, N, 2)
    u = theta_to_u(theta, settings)
    z = ndtri(np.clip(u, 1e-12, 1 - 1e-12))
    corr = np.corrcoef(z.T)
    off = corr[~np.eye(8, dtype=bool)]
    assert np.all(np.abs(off - rho) < 0.03), (rho, off.min(), off.max())


def test_rho_one_gives_one_aggressiveness_for_all_parameters():
    settings = ModelSettings(rho=1.0)
    for u in (
        sample_u(settings, 1000, np.random.default_rng(3)),
        theta_to_u(kernel_draws(settings, 1000, 3), settings),
    ):
        np.testing.assert_allclose(u, np.repeat(u[:, :1], 8, axis=1), atol=1e-12)
    theta = kernel_draws(settings, 1000, 4)
    np.testing.assert_allclose(aggressiveness(theta, settings), theta_to_u(theta, settings)[:, 0], atol=1e-12)


def test_u_one_is_the_aggressive_end_for_every_parameter():
    settings = ModelSettings()
    np.testing.assert_allclose(u_to_theta(np.ones(8), settings), P.AGGRESSIVE)
    np.testing.assert_allclose(u_to_theta(np.zeros(8), settings), P.TIMID)
    np.testing.assert_allclose(u_to_theta(np.full(8, 0.5), settings), P.NORMAL_MID)


def test_normal_driver():
    assert P.NORMAL[P.V0] == pytest.approx(120 / 3.6)
    np.testing.assert_array_equal(np.delete(P.NORMAL, P.V0), np.delete(P.NORMAL_MID, P.V0))
    np.testing.assert_array_equal(P.NORMAL, [120 / 3.6, 1.5, 2.0, 1.4, 2.0, 0.5, 2.0, 0.1])


def test_expansion_widens_around_normal_and_truncates():
    lo, hi = ModelSettings(expansion=2.0).theta_bounds()
    # normal ± 2 half ranges: v0 33.3 ± 11.26, T 1.5 ± 1, s0 2 ± 4 -> 0, a 1.4 ± 1.2, b 2 ± 2 -> 0.01,
    # p 0.5 ± 1 -> [1.5, 0], b_safe 2 ± 2 -> 0.01, a_thr 0.1 ± 0.2 -> 0
    np.testing.assert_allclose(lo, [22.04, 2.5, 6.0, 0.2, 0.01, 1.5, 0.01, 0.3])
    np.testing.assert_allclose(hi, [44.56, 0.5, 0.0, 2.6, 4.0, 0.0, 4.0, 0.0])
    lo, hi = ModelSettings(expansion=0.2).theta_bounds()
    np.testing.assert_allclose(hi - lo, 0.2 * (P.AGGRESSIVE - P.TIMID))
    lo, hi = ModelSettings(expansion=6.0).theta_bounds()
    assert lo[P.A_MAX] == 0.01 and hi[P.V0] == pytest.approx(33.3 + 6 * 5.63) and lo[P.V0] == pytest.approx(0.01)
    theta = kernel_draws(ModelSettings(expansion=6.0), 5000, 5)
    assert (theta >= P.LOWER_BOUND - 1e-12).all()
    assert (theta[:, [P.A_MAX, P.B_COMF, P.V0, P.B_SAFE]] >= 0.01 - 1e-12).all()


def test_bad_settings_are_refused():
    for bad in (dict(rho=-0.1), dict(rho=1.5), dict(expansion=0.0), dict(n_max=0)):
        with pytest.raises(ValueError):
            ModelSettings(**bad)
