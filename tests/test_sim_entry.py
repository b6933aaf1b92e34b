"""Scene entry (SPEC §4): back or front by speed, the lane with the largest clearance, none without clearance,
never more than N_max other cars."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sim_helpers import kernel_step, make_state

from lanechange.core import params as P
from lanechange.core.copula import theta_from_normals
from lanechange.core.model import LaneChangeModel
from lanechange.core.rng import EpisodeStreams
from lanechange.core.settings import ModelSettings

SETTINGS = ModelSettings()
PV = SETTINGS.vector()
C = SETTINGS.capacity


def rnd_with(z9=0.0, z=None):
    """Noise uniforms at 0.5 and the entry normals: copula normals z (default 0: the middle of every range)."""
    normals = np.zeros(10) if z is None else np.concatenate([z, [0.0]])
    normals[9] = z9
    return np.concatenate([np.full(C, 0.5), normals])


def new_theta(rnd):
    th = np.empty(8)
    theta_from_normals(rnd[C : C + 9], PV, th)
    return th


def s_star(v, dv, th):
    return th[P.S0] + max(0.0, v * th[P.T_GAP] + v * dv / (2 * math.sqrt(th[P.A_MAX] * th[P.B_COMF])))


def entered(st, rnd):
    nxt, info = kernel_step(st, PV, rnd=rnd)
    return nxt, int(info[P.I_ENTERED])


def test_faster_car_enters_at_the_back_lowest_of_the_empty_lanes():
    rnd = rnd_with(z9=1.0)
    st = make_state(SETTINGS, [], ego=dict(y=1.0, v=20.0))
    nxt, slot = entered(st, rnd)
    th = new_theta(rnd)
    assert slot == 1
    assert nxt.x[1] == 0.0 and nxt.y[1] == 2.0  # lanes 2-4 empty (infinite clearance), ties: lowest lane
    assert nxt.v[1] == pytest.approx(th[P.V0] + 0.5 * 1.0)
    assert nxt.ids[1] == 2 and nxt.meta[P.M_NEXT_ID] == 3
    np.testing.assert_array_equal(nxt.theta[1], th)


def test_slower_or_equal_car_enters_at_the_front():
    rnd = rnd_with()
    v_new = new_theta(rnd)[P.V0]
    for v_ego in (45.0, v_new):  # "slower or equal"
        st = make_state(SETTINGS, [], ego=dict(y=1.0, v=v_ego))
        nxt, slot = entered(st, rnd)
        assert slot == 1 and nxt.x[1] == SETTINGS.scene_length and nxt.y[1] == 2.0


@pytest.mark.parametrize("back", [True, False])
def test_enters_in_the_lane_with_the_largest_clearance(back):
    rng = np.random.default_rng(7)
    for _ in range(30):
        xs = rng.uniform(55.0, 99.0, 4) if not back else rng.uniform(1.0, 45.0, 4)
        vs = rng.uniform(25.0, 35.0, 4)
        cars = [dict(x=float(x), y=float(k + 1), v=float(v)) for k, (x, v) in enumerate(zip(xs, vs, strict=True))]
        st = make_state(SETTINGS, cars, ego=dict(y=1.0, v=15.0 if back else 45.0))
        rnd = rnd_with(z=rng.standard_normal(9))
        nxt, slot = entered(st, rnd)
        th = new_theta(rnd)
        v_new = th[P.V0]
        clear = []
        for lane in (1.0, 2.0, 3.0, 4.0):
            idx = [i for i in range(C) if i != slot and nxt.present[i] and abs(nxt.y[i] - lane) < 1.0]
            if back:
                j = min(idx, key=lambda i: nxt.x[i])
                clear.append(nxt.x[j] - 4.0 - s_star(v_new, v_new - nxt.v[j], th))
            else:
                j = max(idx, key=lambda i: nxt.x[i])
                clear.append(100.0 - (nxt.x[j] + 4.0) - s_star(nxt.v[j], nxt.v[j] - v_new, nxt.theta[j]))
        if max(clear) > 0:
            assert slot >= 0 and nxt.y[slot] == 1.0 + int(np.argmax(clear))
            assert nxt.x[slot] == (0.0 if back else 100.0)
        else:
            assert slot == -1


@pytest.mark.parametrize("back", [True, False])
def test_no_entry_without_positive_clearance(back):
    x = 3.0 if back else 96.0
    cars = [dict(x=x + 0.1 * k, y=float(k + 1), v=20.0 if back else 45.0) for k in range(4)]
    st = make_state(SETTINGS, cars, ego=dict(y=1.0, v=20.0 if back else 45.0))
    nxt, slot = entered(st, rnd_with())
    assert slot == -1
    assert nxt.present.sum() == 5 and nxt.meta[P.M_NEXT_ID] == st.meta[P.M_NEXT_ID]


def test_no_entry_when_n_max_cars_are_there():
    cars = [dict(x=5.0 + 9.5 * k, y=float(1 + k % 4), v=30.0) for k in range(10)]
    cars[4]["x"] = 60.0  # keep clear of the ego at x = 50 in lane 1
    st = make_state(SETTINGS, cars, ego=dict(y=1.0, v=30.0))
    assert st.present.sum() == 11
    _, slot = entered(st, rnd_with(z9=3.0))
    assert slot == -1


@pytest.mark.parametrize("n_max", [3, 10])
def test_never_more_than_n_max_cars(n_max):
    settings = ModelSettings(n_max=n_max)
    model = LaneChangeModel(settings)
    most = 0
    for seed in range(6):
        streams = EpisodeStreams.from_seed(seed)
        st = model.initial_state(streams.scene)
        for _ in range(100):
            st = model.step(st, model.heuristic(st), streams.world).state
            most = max(most, int(st.present[1:].sum()))
            assert st.present[1:].sum() <= n_max
            assert st.capacity == n_max + 1
    assert most == n_max or n_max == 10  # a busy road reaches the cap when it is small
