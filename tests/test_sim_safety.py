"""No crash, no overlap, no reversal (SPEC §5: "a test must show it over many random episodes")."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import kernel_step, overlapping_pairs

from lanechange.core import params as P
from lanechange.core.model import LaneChangeModel
from lanechange.core.rng import EpisodeStreams
from lanechange.core.rollout import POLICY_HEURISTIC, R_CRASH, R_REVERSAL, R_STEPS, R_TERM, run_policy_episode
from lanechange.core.scene import initial_state
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State


@pytest.mark.parametrize("rho", [0.0, 0.75, 1.0])
def test_no_crash_in_heuristic_episodes(rho):
    """120 compiled heuristic episodes per rho (360 in all): the kernel's overlap and reversal counts stay 0, and
    stepping 100 of them from Python our own box check finds no overlap either."""
    settings = ModelSettings(rho=rho)
    pv = settings.vector()
    rec = np.empty(10)
    terms = set()
    model = LaneChangeModel(settings)
    for seed in range(120):
        streams = EpisodeStreams.from_seed(1000 + seed)
        st = initial_state(settings, streams.scene)
        assert not overlapping_pairs(st)
        run_policy_episode(st.data, st.meta, pv, streams.world, POLICY_HEURISTIC, rec)
        assert rec[R_CRASH] == 0 and rec[R_REVERSAL] == 0, (seed, rec)
        assert 1 <= rec[R_STEPS] <= settings.max_steps
        terms.add(int(rec[R_TERM]))
        if seed < 100:  # the same episode stepped from Python, with our own box check after every step
            streams = EpisodeStreams.from_seed(1000 + seed)
            st = model.initial_state(streams.scene)
            while True:
                res = model.step(st, model.heuristic(st), streams.world)
                st = res.state
                assert not overlapping_pairs(st), (seed, st.steps, overlapping_pairs(st))
                if res.terminal:
                    break
            assert st.steps == rec[R_STEPS]
    assert P.TERM_LANE in terms


@pytest.mark.parametrize("rho", [0.0, 0.75, 1.0])
def test_no_crash_with_an_expanded_domain(rho):
    """Domain expansion f = 2 (s0 down to 0, T to 0.5 s), unsafe termination on: still no overlap, no reversal."""
    settings = ModelSettings(rho=rho, expansion=2.0, terminate_unsafe=True, lam=0.0)
    pv = settings.vector()
    rec = np.empty(10)
    for seed in range(60):
        streams = EpisodeStreams.from_seed(5000 + seed)
        st = initial_state(settings, streams.scene)
        run_policy_episode(st.data, st.meta, pv, streams.world, POLICY_HEURISTIC, rec)
        assert rec[R_CRASH] == 0 and rec[R_REVERSAL] == 0, (seed, rec)


@pytest.mark.parametrize("rho", [0.0, 0.75, 1.0])
def test_no_overlap_stepping_warm_up_and_random_ego_from_python(rho):
    """Our own box check after every step, warm-up included, with the ego picking random legal actions."""
    settings = ModelSettings(rho=rho)
    model = LaneChangeModel(settings)
    pv = settings.vector()
    steps = 0
    ego_moves: set[float] = set()
    for seed in range(20):
        streams = EpisodeStreams.from_seed(seed)
        st = State.empty(settings)
        for _ in range(settings.warmup_steps if seed < 8 else 0):  # the warm-up step by step, scene-stream draws
            rnd = np.concatenate([streams.scene.random(st.capacity), streams.scene.standard_normal(10)])
            st, _ = kernel_step(st, pv, 0.0, 0, True, rnd)
            assert not overlapping_pairs(st)
        ref = initial_state(settings, EpisodeStreams.from_seed(seed).scene)
        if seed < 8:
            np.testing.assert_array_equal(st.data, ref.data)  # the same scene as the compiled warm-up
        st = ref
        for _ in range(settings.max_steps):
            mask, _, _ = model.actions(st)
            res = model.step(st, int(streams.planner.choice(np.nonzero(mask)[0])), streams.world)
            assert not overlapping_pairs(res.state), (seed, overlapping_pairs(res.state))
            for i in np.nonzero(st.present & res.state.present)[0]:
                if i > 0 and st.ids[i] == res.state.ids[i] and st.y[i] != round(st.y[i]):
                    assert np.sign(res.state.y[i] - st.y[i]) == np.sign(st.ydot[i])  # humans never reverse
                if i == 0 and st.y[0] != round(st.y[0]):
                    ego_moves.add(float(res.state.y[0] - st.y[0]))  # the ego continues, pauses or goes back
            st = res.state
            steps += 1
            if res.terminal:
                break
    assert steps > 200
    assert ego_moves == {-0.5, 0.0, 0.5}  # random legal actions used all three freedoms between lanes


@pytest.mark.parametrize("expansion", [1.0, 2.0])
def test_no_crash_when_lane_changes_are_pruned_for_assume_normals_single_driver(expansion):
    """Assume normal's world executes lane-change starts pruned with 2.1 instead of 3.0 (SPEC §7): the humans'
    crash-free cap still keeps every step free of overlaps, with random legal ego actions under that pruning."""
    settings = ModelSettings(rho=0.0, expansion=expansion, lc_follow_acc=2.1)
    model = LaneChangeModel(settings)
    strict = LaneChangeModel(settings.with_(lc_follow_acc=3.0))
    looser = 0
    for seed in range(40):
        streams = EpisodeStreams.from_seed(7000 + seed)
        st = model.initial_state(streams.scene)
        for _ in range(settings.max_steps):
            mask, _, _ = model.actions(st)
            looser += int(mask.sum() - strict.actions(st)[0].sum())
            res = model.step(st, int(streams.planner.choice(np.nonzero(mask)[0])), streams.world)
            assert not overlapping_pairs(res.state), (seed, overlapping_pairs(res.state))
            st = res.state
            if res.terminal:
                break
    assert looser > 0  # the 2.1 pruning did allow lane-change starts that 3.0 forbids
