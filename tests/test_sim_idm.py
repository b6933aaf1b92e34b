"""IDM, s*, the crash-free cap and the triangular noise against hand-computed values (SPEC §2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sim_helpers import kernel_step, make_state, no_entry

from lanechange.core import params as P
from lanechange.core.idm import idm_acc, max_safe_acc, noisy_acc, s_star, triangular
from lanechange.core.settings import ModelSettings

# The table's normal column (v0 = 33.3 here to keep the hand arithmetic short).
V0, T, S0, A, B = 33.3, 1.5, 2.0, 1.4, 2.0
DT, BMAX = 0.75, 8.0


def test_s_star_closing_and_opening():
    # closing at 5 m/s: s* = 2 + 30*1.5 + 30*5 / (2 sqrt(1.4*2)) = 47 + 150 / 3.346640 = 91.821073
    assert s_star(30.0, 5.0, S0, T, A, B) == pytest.approx(91.821073, abs=1e-6)
    # opening fast: v T + v dv / (2 sqrt(ab)) = 15 - 300 / 3.35 < 0, so the max(0, .) leaves s0
    assert s_star(10.0, -30.0, S0, T, A, B) == S0


def test_idm_behind_a_leader():
    # a (1 - (30/33.3)^4 - (91.821073/40)^2) = 1.4 (1 - 0.658690 - 5.269349) = -6.899444
    assert idm_acc(30.0, 25.0, 40.0, V0, T, S0, A, B) == pytest.approx(-6.899444, abs=1e-5)


def test_idm_no_leader_uses_1000_m_and_zero_dv():
    # 1.4 (1 - 0.658690 - (47/1000)^2) = 0.474684
    assert idm_acc(30.0, 30.0, 1000.0, V0, T, S0, A, B) == pytest.approx(0.474684, abs=1e-6)
    # the step uses exactly that for a car alone on the road (uniform 0.5 is the triangular mode here)
    settings = ModelSettings()
    theta = P.NORMAL.copy()
    theta[P.V0] = V0
    st = make_state(settings, [dict(x=20.0, y=3.0, v=30.0, theta=theta)], ego=dict(y=1.0))
    nxt, _ = kernel_step(st, no_entry(settings))
    assert (nxt.v[1] - 30.0) / DT == pytest.approx(0.474684, abs=1e-6)


def test_max_safe_acc_hand_value():
    # disc = 8*20*8 + 64*0.5625 - 4*8*0.75*30 + 4*25^2 = 1280 + 36 - 720 + 2500 = 3096
    # -(8*0.75 + 60 - sqrt(3096)) / 1.5 = -(66 - 55.641711) / 1.5 = -6.905526
    assert max_safe_acc(20.0, 30.0, 25.0, DT, BMAX) == pytest.approx(-6.905526, abs=1e-6)


def test_max_safe_acc_negative_discriminant_is_minus_b_max():
    # 8*0.5*8 + 36 - 720 + 0 = -652 < 0
    assert max_safe_acc(0.5, 30.0, 0.0, DT, BMAX) == -BMAX


@pytest.mark.parametrize(("gap", "v", "v_lead"), [(20.0, 30.0, 25.0), (5.0, 20.0, 18.0), (60.0, 35.0, 10.0)])
def test_max_safe_acc_is_the_last_acceleration_that_can_still_stop(gap, v, v_lead):
    """Accelerate at a* for one step, then brake at b_max: the follower stops exactly where the leader does."""
    a = max_safe_acc(gap, v, v_lead, DT, BMAX)
    x1 = v * DT + a * DT * DT / 2.0
    v1 = v + a * DT
    assert x1 + v1 * v1 / (2 * BMAX) == pytest.approx(gap + v_lead * v_lead / (2 * BMAX), abs=1e-9)


def test_triangular_quantiles():
    lo, mode, hi = -1.0, 0.0, 2.0
    assert triangular(mode, lo, hi, 0.0) == lo
    assert triangular(mode, lo, hi, 1.0 - 1e-15) == pytest.approx(hi, abs=1e-6)
    assert triangular(mode, lo, hi, 1.0 / 3.0) == pytest.approx(mode)  # F(mode) = (mode - lo) / (hi - lo)
    u = np.random.default_rng(0).random(20000)
    draws = np.array([triangular(mode, lo, hi, x) for x in u])
    assert draws.mean() == pytest.approx((lo + mode + hi) / 3.0, abs=0.02)


def test_noise_bounds_never_crash_nor_exceed_b_max():
    rng = np.random.default_rng(1)
    for _ in range(2000):
        a = rng.uniform(0.8, 2.0)
        acc = rng.uniform(-12.0, 2.0)
        safe = rng.uniform(-10.0, 3.0) if rng.random() < 0.7 else math.inf
        mean = min(acc, safe)
        out = noisy_acc(mean, safe, a, BMAX, rng.random())
        assert out >= -BMAX
        assert out <= max(mean + min(a / 2, max(safe - mean, 1e-5)), -BMAX) + 1e-12
        assert out >= max(mean + min(-1e-5, max(-a / 2, -BMAX - mean)), -BMAX) - 1e-12
        if -BMAX <= safe < math.inf:
            assert out <= safe + 1e-5  # never faster than the crash-free cap
