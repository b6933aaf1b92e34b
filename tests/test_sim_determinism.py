"""Seeding (issue 2 item 6): same seed, same trajectories; different seeds differ; common random numbers."""

from __future__ import annotations

import numpy as np
import pytest

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.model import LaneChangeModel
from lanechange.core.rng import STREAMS, EpisodeStreams
from lanechange.core.rollout import POLICY_HEURISTIC, R_DIST, R_NHARD, R_STEPS, R_TERM, run_policy_episode
from lanechange.core.scene import initial_state
from lanechange.core.settings import ModelSettings
from lanechange.core.step import draw_step_randoms


def trajectory(model: LaneChangeModel, seed: int, policy: str = "heuristic") -> list[np.ndarray]:
    streams = EpisodeStreams.from_seed(seed)
    st = model.initial_state(streams.scene)
    out = [st.data.copy()]
    for _ in range(model.settings.max_steps):
        if policy == "heuristic":
            a = model.heuristic(st)
        else:
            mask, _, _ = model.actions(st)
            a = 4 if mask[4] else P.BRAKE
        res = model.step(st, a, streams.world)
        st = res.state
        out.append(st.data.copy())
        if res.terminal:
            break
    return out


@pytest.mark.parametrize("rho", [0.0, 0.75, 1.0])
def test_same_seed_same_trajectory(rho):
    model = LaneChangeModel(ModelSettings(rho=rho))
    for seed in (0, 7):
        a, b = trajectory(model, seed), trajectory(LaneChangeModel(ModelSettings(rho=rho)), seed)
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


def test_different_seeds_differ():
    settings = ModelSettings(rho=0.75)
    scenes = [initial_state(settings, EpisodeStreams.from_seed(s).scene).data for s in range(20)]
    for i in range(20):
        for j in range(i + 1, 20):
            assert not np.array_equal(scenes[i], scenes[j])
    model = LaneChangeModel(settings)
    assert not np.array_equal(trajectory(model, 1)[-1], trajectory(model, 2)[-1])


def test_initial_scene_is_a_function_of_the_seed_only():
    settings = ModelSettings(rho=0.75)
    a = initial_state(settings, EpisodeStreams.from_seed(42).scene)
    streams = EpisodeStreams.from_seed(42)
    streams.world.random(1000)  # other streams' use does not matter
    streams.planner.random(10)
    b = initial_state(settings, streams.scene)
    np.testing.assert_array_equal(a.data, b.data)
    np.testing.assert_array_equal(a.meta, b.meta)
    assert a.distance == 0.0 and a.time == 0.0 and a.steps == 0
    assert a.x[0] == 50.0 and a.y[0] == 1.0
    # planners with a different world model (here: expansion) still get the same scene stream
    assert len(STREAMS) == 4 and STREAMS[0] == "scene"


def test_world_noise_is_common_to_every_ego_policy():
    """The world draws a fixed count per step, so after n steps its stream is at the same place whatever the ego."""
    model = LaneChangeModel(ModelSettings())
    positions = []
    for policy in ("heuristic", "keep"):
        streams = EpisodeStreams.from_seed(3)
        st = model.initial_state(streams.scene)
        for _ in range(15):
            mask, _, _ = model.actions(st)
            a = model.heuristic(st) if policy == "heuristic" else (4 if mask[4] else P.BRAKE)
            st = model.step(st, a, streams.world).state
        positions.append(streams.world.random())
    assert positions[0] == positions[1]


def test_python_draws_equal_the_compiled_draws():
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    rnd = np.empty(21)
    for _ in range(200):
        with pcg64.kernel_state(a) as rs:
            draw_step_randoms(rs, rnd, 11)
        np.testing.assert_array_equal(rnd, np.concatenate([b.random(11), b.standard_normal(10)]))


@pytest.mark.parametrize("seed", [0, 5, 11])
def test_compiled_episode_equals_python_stepped_episode(seed):
    """run_policy_episode (compiled draws) and LaneChangeModel.step (numpy draws) give the same episode."""
    settings = ModelSettings(rho=0.75)
    model = LaneChangeModel(settings)
    streams = EpisodeStreams.from_seed(seed)
    st = model.initial_state(streams.scene)
    hard = 0
    while True:
        res = model.step(st, model.heuristic(st), streams.world)
        hard += res.hard_brakes
        st = res.state
        if res.terminal:
            break
    rec = np.empty(10)
    streams = EpisodeStreams.from_seed(seed)
    s0 = initial_state(settings, streams.scene)
    run_policy_episode(s0.data, s0.meta, settings.vector(), streams.world, POLICY_HEURISTIC, rec)
    assert rec[R_STEPS] == st.steps and rec[R_NHARD] == hard
    assert rec[R_DIST] == pytest.approx(st.distance, abs=1e-9)
    assert P.TERMINAL_NAMES[int(rec[R_TERM])] == res.terminal
