"""Batch stepping (issue 2 item 5): shared-state particle batches and independent scenes, parallel or not."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from sim_helpers import kernel_step, random_scene

from lanechange.bench.sim import dense_scene
from lanechange.core import params as P
from lanechange.core.batch import draw_batch_randoms, step_independent, step_shared
from lanechange.core.copula import sample_theta
from lanechange.core.settings import ModelSettings
from lanechange.core.testing.reference import reference_step

SETTINGS = ModelSettings(rho=0.75)
PV = SETTINGS.vector()
C = SETTINGS.capacity


def particle_batch(k=300, seed=0):
    rng = np.random.default_rng(seed)
    st = dense_scene(SETTINGS, rng, n_cars=9)
    st.data[P.Y, 3] = 2.5  # one car mid-change
    st.data[P.YD, 3] = SETTINGS.ydot_lc
    thetas = np.full((k, C, 8), np.nan)  # slot 0 must be ignored
    thetas[:, 1:] = sample_theta(SETTINGS, k * (C - 1), rng).reshape(k, C - 1, 8)
    return st, thetas, draw_batch_randoms(rng, k, C)


def with_theta(st, theta):
    x = st.copy()
    x.data[P.TH0 :, 1:] = theta[1:].T
    return x


@pytest.mark.parametrize("parallel", [False, True])
def test_shared_batch_equals_one_step_per_scene(parallel):
    st, thetas, rnd = particle_batch()
    pv = PV.copy()
    pv[P.P_ENTRY] = 0.0
    out = step_shared(st.data, st.meta, thetas, 1.0, 0, rnd, PV, parallel=parallel)
    assert out.phys.shape == (len(thetas), P.TH0, C)
    changed = 0
    for k in range(len(thetas)):
        nxt, info = kernel_step(with_theta(st, thetas[k]), pv, 1.0, 0, False, rnd[k])
        np.testing.assert_allclose(out.phys[k], nxt.data[: P.TH0], atol=1e-12, rtol=0)
        np.testing.assert_allclose(out.meta[k], nxt.meta, atol=1e-12, rtol=0)
        np.testing.assert_allclose(out.info[k], info, atol=1e-12, rtol=0)
        changed += int(np.any(nxt.ydot[1:] != 0))
    assert np.ptp(out.phys[:, P.V, 1]) > 0.1  # the behaviours do make the scenes differ
    assert changed > 0


def test_shared_batch_agrees_with_the_oracle():
    st, thetas, rnd = particle_batch(k=20, seed=3)
    out = step_shared(st.data, st.meta, thetas, -1.0, 0, rnd, PV, parallel=False)
    pv = PV.copy()
    pv[P.P_ENTRY] = 0.0
    for k in range(20):
        s2, m2, i2 = reference_step(with_theta(st, thetas[k]).data, st.meta, -1.0, 0, False, rnd[k], pv)
        np.testing.assert_allclose(out.phys[k], s2[: P.TH0], atol=1e-9, rtol=0)
        np.testing.assert_allclose(out.info[k], i2, atol=1e-9, rtol=0)


def test_shared_batch_with_entries_writes_full_states():
    rng = np.random.default_rng(4)
    st = dense_scene(SETTINGS, rng, n_cars=4)
    k = 50
    thetas = np.zeros((k, C, 8))
    thetas[:, 1:] = sample_theta(SETTINGS, k * (C - 1), rng).reshape(k, C - 1, 8)
    rnd = draw_batch_randoms(rng, k, C)
    out = step_shared(st.data, st.meta, thetas, 0.0, 0, rnd, PV, entries=True, parallel=False)
    assert out.phys.shape == (k, P.NF, C)
    entered = 0
    for q in range(k):
        nxt, info = kernel_step(with_theta(st, thetas[q]), PV, 0.0, 0, False, rnd[q])
        np.testing.assert_allclose(out.phys[q], nxt.data, atol=1e-12, rtol=0)
        np.testing.assert_allclose(out.meta[q], nxt.meta, atol=1e-12, rtol=0)
        entered += info[P.I_ENTERED] >= 0
    assert entered > 0


def test_parallel_is_deterministic_whatever_the_threads():
    st, thetas, rnd = particle_batch(k=2000, seed=1)
    serial = step_shared(st.data, st.meta, thetas, 0.0, 1, rnd, PV, parallel=False)
    before = numba.get_num_threads()
    try:
        for threads in sorted({1, before}):
            numba.set_num_threads(threads)
            par = step_shared(st.data, st.meta, thetas, 0.0, 1, rnd, PV, parallel=True)
            for a, b in zip(serial, par, strict=True):
                np.testing.assert_array_equal(a, b)
    finally:
        numba.set_num_threads(before)


@pytest.mark.parametrize("parallel", [False, True])
def test_independent_batch_equals_one_step_per_scene(parallel):
    rng = np.random.default_rng(2)
    scenes = [random_scene(SETTINGS, rng) for _ in range(200)]
    states = np.stack([s.data for s in scenes])
    metas = np.stack([s.meta for s in scenes])
    acc = rng.uniform(-2.0, 1.0, len(scenes))
    lat = np.array([0 if s.y[0] % 1 else int(rng.integers(-1, 2)) for s in scenes])
    lat[[i for i, s in enumerate(scenes) if s.y[0] + lat[i] < 1 or s.y[0] + lat[i] > 4]] = 0
    rnd = draw_batch_randoms(rng, len(scenes), C)
    out = step_independent(states, metas, acc, lat, rnd, PV, parallel=parallel)
    for k, s in enumerate(scenes):
        nxt, info = kernel_step(s, PV, acc[k], lat[k], False, rnd[k])
        np.testing.assert_array_equal(out.states[k], nxt.data)
        np.testing.assert_array_equal(out.meta[k], nxt.meta)
        np.testing.assert_array_equal(out.info[k], info)
    other = step_independent(states, metas, acc, lat, rnd, PV, parallel=not parallel)
    for a, b in zip(out, other, strict=True):
        np.testing.assert_array_equal(a, b)


def test_batch_randoms_and_shape_checks():
    rnd = draw_batch_randoms(np.random.default_rng(0), 7, C)
    assert rnd.shape == (7, C + 10) and (rnd[:, :C] >= 0).all() and (rnd[:, :C] < 1).all()
    st, thetas, rnd = particle_batch(k=10)
    with pytest.raises(ValueError, match="rnd must have shape"):
        step_shared(st.data, st.meta, thetas, 0.0, 0, rnd[:5], PV)
    with pytest.raises(ValueError, match="thetas must have shape"):
        step_shared(st.data, st.meta, thetas[:, :, :7], 0.0, 0, rnd, PV)
    with pytest.raises(ValueError, match="states must have shape"):
        step_independent(st.data, st.meta, 0.0, 0, rnd[:1], PV)
