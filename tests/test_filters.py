"""The particle filters (SPEC §6): the two belief types behind one protocol, their accuracy and their bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import kernel_step

from lanechange.core import params as P
from lanechange.core.batch import step_particles, step_shared
from lanechange.core.copula import aggressiveness
from lanechange.core.filters import AggressivenessBelief, FilterSettings, JointBelief, make_belief
from lanechange.core.filters.belief import AGGRESSIVENESS, HISTOGRAM_PARAMS, JOINT
from lanechange.core.filters.kernels import resample_cars, resample_cars_parallel
from lanechange.core.model import LaneChangeModel
from lanechange.core.observation import car_likelihood
from lanechange.core.rng import EpisodeStreams
from lanechange.core.settings import ModelSettings


def busy_state(seed: int = 5, rho: float = 0.0):
    model = LaneChangeModel(ModelSettings(rho=rho))
    streams = EpisodeStreams.from_seed(seed)
    return model, model.initial_state(streams.scene), streams


def follow_filter(kind: str, rho: float, seed: int, steps: int = 20):
    model = LaneChangeModel(ModelSettings(rho=rho))
    streams = EpisodeStreams.from_seed(seed)
    s = model.initial_state(streams.scene)
    b = make_belief(kind, model.settings, s, streams.filter)
    c = int(s.others()[0])
    cid = s.ids[c]
    for _ in range(steps):
        a = model.heuristic(s)
        r = model.step(s, a, streams.world)
        b.update(s.observation(), a, r.state.observation(), streams.filter)
        assert np.isfinite(b.weights).all()
        s = r.state
        if r.terminal or not s.present[c] or s.ids[c] != cid:
            break
    return b, s, c, model


def test_aggressiveness_filter_concentrates_near_truth() -> None:
    errs = []
    for seed in range(4):
        b, s, c, model = follow_filter(AGGRESSIVENESS, 1.0, seed)
        if b.ids[c] != s.ids[c]:
            continue
        truth = aggressiveness(s.theta[c], model.settings)
        sd = np.sqrt(b.weights[c] @ (b.u[c] - b.mean_u()[c]) ** 2)
        assert sd < 0.2, "narrower than the uniform prior (0.29)"
        errs.append(abs(b.mean_u()[c] - truth))
    assert errs and np.mean(errs) < 0.12


def test_joint_filter_v0_near_truth() -> None:
    errs = []
    for seed in range(4):
        b, s, c, _ = follow_filter(JOINT, 0.0, seed)
        if b.ids[c] != s.ids[c]:
            continue
        assert b.std_theta()[c, P.V0] < 2.5, "narrower than the prior's 3.25 m/s"
        errs.append(abs(b.mean_theta()[c, P.V0] - s.theta[c, P.V0]))
    assert errs and np.mean(errs) < 1.5


def test_new_car_gets_prior_belief() -> None:
    model, s, streams = busy_state(seed=2)
    b = make_belief(JOINT, model.settings, s, streams.filter)
    for _ in range(40):
        a = model.heuristic(s)
        r = model.step(s, a, streams.world)
        b.update(s.observation(), a, r.state.observation(), streams.filter)
        if r.entered_slot >= 0:
            c = r.entered_slot
            assert b.ids[c] == r.state.ids[c]
            assert np.allclose(b.weights[c], 1.0 / b.m)
            assert abs(b.mean_theta()[c, P.V0] - 33.3) < 0.5
            return
        s = r.state
        if r.terminal:
            break
    pytest.skip("no car entered in this scene")


@pytest.mark.parametrize(("kind", "cls"), [(JOINT, JointBelief), (AGGRESSIVENESS, AggressivenessBelief)])
def test_belief_protocol_summaries_agree_with_the_particles(kind: str, cls: type) -> None:
    """car_stats, histogram and sample read the same weighted particles; untracked slots give nothing."""
    b, s, c, model = follow_filter(kind, 0.5, seed=1, steps=8)
    assert isinstance(b, cls) and b.kind == kind
    c = int(b.tracked_slots()[0])
    st = b.car_stats(c)
    assert st is not None and st.car_id == b.ids[c] and st.n_particles == b.m
    np.testing.assert_allclose(st.mean_theta, b.mean_theta()[c])
    np.testing.assert_allclose(st.std_theta, b.std_theta()[c], atol=1e-9)
    assert st.mean_aggressiveness == pytest.approx(b.mean_u()[c])
    agg = b.car_aggressiveness(c)
    assert agg.shape == (b.m,)
    if kind == JOINT:
        np.testing.assert_allclose(agg, aggressiveness(b.theta[c], model.settings))
    else:
        np.testing.assert_array_equal(agg, b.u[c])
    for param in HISTOGRAM_PARAMS:
        counts, edges = b.histogram(c, param, 10)
        assert counts.shape == (10,) and edges.shape == (11,)
        assert counts.sum() == pytest.approx(1.0), f"{param}: every particle falls in the parameter's range"
    counts, edges = b.histogram(c, "v0", 5)
    lo, hi = model.settings.theta_bounds()
    assert edges[0] == pytest.approx(min(lo[P.V0], hi[P.V0])) and edges[-1] == pytest.approx(max(lo[P.V0], hi[P.V0]))
    with pytest.raises(ValueError, match="unknown parameter"):
        b.histogram(c, "colour", 5)
    pick = b.sample(c, 50, np.random.default_rng(0))
    assert pick.shape == (50,) and (b.weights[c][pick] > 0).all()
    free = int(np.flatnonzero(b.ids < 0)[-1]) if (b.ids < 0).any() else None
    if free is not None:
        assert b.car_stats(free) is None and not b.tracks(free)
        assert b.histogram(free, "aggressiveness", 4)[0].sum() == 0
        assert len(b.sample(free, 5, np.random.default_rng(0))) == 0


@pytest.mark.parametrize("kind", [JOINT, AGGRESSIVENESS])
def test_histograms_are_numpys_to_the_bit(kind: str) -> None:
    """Belief.histograms bins all parameters in one bincount: the counts and edges equal numpy.histogram's of the
    same clipped values and weights, including values on the edges (the last edge into the last bin) and a
    NaN (counted nowhere)."""
    model, s, streams = busy_state(rho=0.5)
    b = make_belief(kind, model.settings, s, streams.filter)
    c = int(b.tracked_slots()[0])
    rng = np.random.default_rng(3)
    b.weights[c] = rng.random(b.m)
    b.weights[c] /= b.weights[c].sum()
    lo, hi = model.settings.theta_bounds()
    b.theta[c, :5] = lo  # on the first edge ...
    b.theta[c, 5:10] = hi  # ... and on the last
    edges_at = np.linspace(np.minimum(lo, hi), np.maximum(lo, hi), 8)  # on inner edges of 7 bins
    b.theta[c, 10:18] = edges_at
    b.theta[c, 18, 0] = np.nan  # a broken particle: numpy drops it from the histogram
    for bins in (7, 20):
        got = b.histograms(c, bins)
        assert list(got) == list(HISTOGRAM_PARAMS)
        w = b.weights[c] / b.weights[c].sum()
        for param, (counts, edges) in got.items():
            if param == "aggressiveness":
                values, rng_ = b.shown_aggressiveness(c), (0.0, 1.0)
            else:
                k = P.THETA_NAMES.index(param)
                a, z = sorted((float(lo[k]), float(hi[k])))
                values, rng_ = np.clip(b.theta[c, :, k], a, z), (a, z)
            want_counts, want_edges = np.histogram(values, bins=bins, range=rng_, weights=w)
            np.testing.assert_array_equal(counts, want_counts, err_msg=param)
            np.testing.assert_array_equal(edges, want_edges, err_msg=param)
            assert b.histogram(c, param, bins)[0].tolist() == counts.tolist()
    with pytest.raises(ValueError, match="unknown parameter 'colour'"):
        b.histograms(c, 5, ("v0", "colour"))


def test_unknown_filter_kind_is_refused() -> None:
    model, s, streams = busy_state()
    with pytest.raises(ValueError, match="unknown filter kind"):
        make_belief("bogus", model.settings, s, streams.filter)


@pytest.mark.parametrize("kind", [JOINT, AGGRESSIVENESS])
def test_batch_propagation_equals_the_per_particle_path(kind: str) -> None:
    """The update's one core.batch.step_particles pass gives each particle scene what step_shared and step_core give
    it alone, on the same random numbers, and so the same SPEC §6 weights."""
    model, s, streams = busy_state(seed=3, rho=0.5)
    b = make_belief(kind, model.settings, s, streams.filter)
    a = model.heuristic(s)
    nxt = model.step(s, a, streams.world).state.observation()
    obs = s.observation()
    C = s.capacity
    tracked = b.ids >= 0
    weigh = tracked & nxt.present & (nxt.ids == obs.ids)
    rnd = b.scene_randoms(C, np.random.default_rng(9))
    assert rnd.shape == (b.m, C) and np.isfinite(rnd).all(), "a noise uniform per car and scene"
    np.testing.assert_array_equal(rnd, np.random.default_rng(9).random((b.m, C)))
    step_rnd = np.hstack([rnd, np.zeros((b.m, P.N_STEP_NORMALS))])  # what step_shared and step_core take
    acc, lat = b.action_inputs(obs, a)
    args = (obs.data, obs.meta, b.theta, tracked, weigh, acc, lat, rnd, b.pv, nxt.data)
    w = step_particles(*args, parallel=False)
    thetas = np.broadcast_to(obs.theta, (b.m, C, P.N_THETA)).copy()  # scene m's behaviour matrix
    for c in np.flatnonzero(tracked):
        thetas[:, c] = b.theta[c]
    shared = step_shared(obs.data, obs.meta, thetas, acc, lat, step_rnd, b.pv, parallel=True)
    for c in np.flatnonzero(weigh):  # the weights of step_shared's scenes, exactly
        x_obs, y_obs, v_obs = nxt.data[[P.X, P.Y, P.V], c]
        for m in range(b.m):
            x, y, v = shared.phys[m, [P.X, P.Y, P.V], c]
            assert w[c, m] == car_likelihood(x, y, v, thetas[m, c, P.A_MAX], x_obs, y_obs, v_obs, b.pv)
    for m in range(0, b.m, 97):
        scene = obs.copy()
        scene.data[P.TH0 :, 1:] = thetas[m, 1:].T
        one, _ = kernel_step(scene, b.pv, acc, lat, False, step_rnd[m])
        np.testing.assert_allclose(shared.phys[m], one.data[: P.TH0], atol=1e-12, rtol=0)
        for c in np.flatnonzero(weigh):
            want = car_likelihood(
                one.x[c], one.y[c], one.v[c], thetas[m, c, P.A_MAX], nxt.x[c], nxt.y[c], nxt.v[c], b.pv
            )
            assert w[c, m] == pytest.approx(want, rel=1e-9, abs=1e-12)
    assert (w[weigh] > 0).any(), "some particles explain the observed step"
    np.testing.assert_array_equal(step_particles(*args, parallel=True)[weigh], w[weigh])  # on all threads too


def test_parallel_propagation_gives_the_same_belief() -> None:
    """FilterSettings.parallel only moves the propagation onto numba's threads: same particles, same weights."""
    out = []
    for parallel in (False, True):
        model, s, streams = busy_state(seed=4)
        b = make_belief(JOINT, model.settings, s, streams.filter, FilterSettings(parallel=parallel))
        for _ in range(3):
            a = model.heuristic(s)
            r = model.step(s, a, streams.world)
            b.update(s.observation(), a, r.state.observation(), streams.filter)
            s = r.state
        out.append((b.theta.copy(), b.weights.copy()))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])


def low_variance_numpy(w: np.ndarray, u0: float) -> np.ndarray:
    """Systematic resampling in numpy: the first index whose running weight reaches each of the M points
    u0 * step, u0 * step + step, ... (accumulated as the kernel does, so the points have its bits)."""
    m = len(w)
    step = w.sum() / m
    points = np.cumsum(np.r_[u0 * step, np.full(m - 1, step)])
    return np.minimum(np.searchsorted(np.cumsum(w), points, side="left"), m - 1)


def test_resample_kernel_equals_the_numpy_gather() -> None:
    """resample_cars picks each listed car's low-variance indices in the order of numpy's permutation and gathers its
    particles accordingly, as the numpy expression idx[perm] / theta[pick] does: same indices, same particles, the
    other cars' rows of the output and of pick not written; the parallel twin gives the same arrays."""
    rng = np.random.default_rng(11)
    C, m = 4, 257
    w = rng.random((C, m)) ** 6  # uneven, unnormalised weights: many particles copied, many dropped
    theta = rng.random((C, m, P.N_THETA))
    u0 = rng.random(C)
    perms = np.array([rng.permutation(m) for _ in range(C)])
    cars = np.array([1, 3])
    want = theta.copy()
    want_pick = {}
    for c in cars:
        want_pick[c] = low_variance_numpy(w[c], u0[c])[perms[c]]
        want[c] = theta[c][want_pick[c]]
    for fn in (resample_cars, resample_cars_parallel):
        got = np.full_like(theta, np.nan)
        got[[0, 2]] = theta[[0, 2]]
        pick = np.full((C, m), -1, dtype=np.int64)
        fn(w, u0, perms, cars, theta, got, pick, np.empty((C, m), dtype=np.int64))
        for c in cars:
            np.testing.assert_array_equal(pick[c], want_pick[c])
            assert len(np.unique(pick[c])) < m, "the uneven weights duplicate some particles"
        np.testing.assert_array_equal(got, want)
        assert (pick[[0, 2]] == -1).all()


def test_the_joint_update_draws_what_numpy_drew() -> None:
    """The joint filter's draws come from core.pcg64 kernels; the Generator must end where numpy's own calls would
    have left it (u0 and the permutation per resampled car, then the scenes' uniforms), and the particles must be
    the numpy expression's: low-variance picks from the weights, in the permutation's order."""
    model, s, streams = busy_state(seed=6)
    b = make_belief(JOINT, model.settings, s, streams.filter)
    a = model.heuristic(s)
    nxt = model.step(s, a, streams.world).state.observation()
    obs = s.observation()
    cars = np.flatnonzero(b.ids >= 0)
    theta, weights = b.theta.copy(), b.weights.copy()
    twin = np.random.default_rng()
    twin.bit_generator.state = streams.filter.bit_generator.state
    b.update(obs, a, nxt, streams.filter)
    for c in cars:  # what the update drew, drawn again with numpy
        u0, perm = twin.random(), twin.permutation(b.m)
        pick = low_variance_numpy(weights[c], u0)[perm]
        still = b.ids[c] == obs.ids[c] and nxt.present[c]
        if still:
            assert np.array_equal(b.theta[c], theta[c][pick]), f"slot {c}: the numpy resampling"
    twin.random((b.m, obs.capacity))
    assert twin.bit_generator.state == streams.filter.bit_generator.state


def test_other_bit_generators_take_numpy_draws() -> None:
    """A Generator core.pcg64 cannot continue (MT19937) still updates the joint filter, through numpy's calls."""
    model, s, streams = busy_state(seed=6)
    rng = np.random.Generator(np.random.MT19937(6))
    b = make_belief(JOINT, model.settings, s, rng)
    for _ in range(3):
        a = model.heuristic(s)
        r = model.step(s, a, streams.world)
        b.update(s.observation(), a, r.state.observation(), rng)
        s = r.state
    tracked = b.ids >= 0
    assert tracked.any()
    np.testing.assert_allclose(b.weights[tracked].sum(axis=1), 1.0, rtol=1e-12)
