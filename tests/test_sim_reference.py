"""The compiled step against the pure-Python oracle core.testing.reference (issue 2 item 4): every field within 1e-9."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import kernel_step, random_scene, step_randoms

from lanechange.core import params as P
from lanechange.core.model import LaneChangeModel
from lanechange.core.scene import initial_state
from lanechange.core.settings import ModelSettings
from lanechange.core.testing.reference import reference_heuristic, reference_legal_actions, reference_step

TOL = dict(atol=1e-9, rtol=0.0)


def assert_same(st, ego_acc, ego_lat, ego_idm, rnd, pv):
    nxt, info = kernel_step(st, pv, ego_acc, ego_lat, ego_idm, rnd)
    s2, m2, i2 = reference_step(st.data, st.meta, ego_acc, ego_lat, ego_idm, rnd, pv)
    np.testing.assert_allclose(nxt.data, s2, **TOL)
    np.testing.assert_allclose(nxt.meta, m2, **TOL)
    np.testing.assert_allclose(info, i2, **TOL)
    return nxt, info


@pytest.mark.parametrize("rho", [0.0, 0.75, 1.0])
def test_oracle_agrees_along_episodes_with_random_legal_actions(rho):
    """From random initial scenes (200-step warm-up), random legal ego actions, 400+ compared steps per rho."""
    settings = ModelSettings(rho=rho)
    model = LaneChangeModel(settings)
    steps = 0
    seed = 0
    while steps < 400:
        rng = np.random.default_rng([seed, int(rho * 100)])
        st = initial_state(settings, rng)
        for _ in range(settings.max_steps):
            mask, acc, lat = model.actions(st)
            a = int(rng.choice(np.nonzero(mask)[0]))
            st, info = assert_same(st, acc[a], lat[a], False, step_randoms(rng, st.capacity), model.pv)
            steps += 1
            if info[P.I_TERM] != P.TERM_NONE:
                break
        seed += 1


@pytest.mark.parametrize(("rho", "expansion"), [(0.0, 1.0), (0.75, 1.0), (1.0, 1.0), (0.75, 1.8)])
def test_oracle_agrees_on_random_busy_scenes(rho, expansion):
    """Random scenes with cars mid-change, crowded lanes, arbitrary ego accelerations and the warm-up mode."""
    settings = ModelSettings(rho=rho, expansion=expansion, terminate_unsafe=expansion > 1.0, lam=2.0)
    model = LaneChangeModel(settings)
    rng = np.random.default_rng(int(100 * rho + 10 * expansion))
    starts = entries = 0
    for _ in range(300):
        st = random_scene(settings, rng)
        mask, acc, lat = model.actions(st)
        ego_idm = bool(rng.random() < 0.15)
        if rng.random() < 0.8:
            a = int(rng.choice(np.nonzero(mask)[0]))
            ego_acc, ego_lat = float(acc[a]), int(lat[a])
        else:  # the kernel must follow any acceleration, braking beyond b_max is clipped
            ego_acc, ego_lat = float(rng.uniform(-10.0, 3.0)), int(lat[P.BRAKE])
        nxt, info = assert_same(st, ego_acc, ego_lat, ego_idm, step_randoms(rng, st.capacity), model.pv)
        starts += int(np.sum(st.present & (st.y % 1 == 0) & (nxt.data[P.Y] != st.y)))
        entries += info[P.I_ENTERED] >= 0
    assert starts > 100 and entries > 50  # the scenes exercised lane changes and entries


def test_oracle_agrees_in_the_warm_up():
    settings = ModelSettings(rho=0.75)
    pv = settings.vector()
    rng = np.random.default_rng(11)
    st = initial_state(settings.with_(warmup_steps=0), rng)
    for _ in range(200):
        st, _ = assert_same(st, 0.0, 0, True, step_randoms(rng, st.capacity), pv)
    assert st.present.sum() > 2


@pytest.mark.parametrize("rho", [0.0, 1.0])
def test_ego_actions_and_heuristic_match_the_oracle(rho):
    settings = ModelSettings(rho=rho)
    model = LaneChangeModel(settings)
    rng = np.random.default_rng(5)
    for _ in range(300):
        st = random_scene(settings, rng)
        mask, acc, lat = model.actions(st)
        rmask, racc, rlat = reference_legal_actions(st.data, model.pv)
        np.testing.assert_array_equal(mask, rmask)
        np.testing.assert_allclose(acc, racc, **TOL)
        np.testing.assert_array_equal(lat, rlat)
        assert model.heuristic(st) == reference_heuristic(st.data, model.pv)
