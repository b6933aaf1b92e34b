"""The Gymnasium environment (issue 11 §2): checker, spaces, masks, SPEC §5 semantics, common random numbers with
Episode and `lanechange simulate`, the planners as policies, rendering."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lanechange.cli.simulate import simulate
from lanechange.core import params as P
from lanechange.core.episode import Episode, EpisodeConfig
from lanechange.core.gym_env import ENV_ID, TERMINATED, TRUNCATED, FreewayEnv, core_observation, core_true_state
from lanechange.core.gym_policies import PlannerPolicy, heuristic, random_legal, run_policy_episode
from lanechange.core.model import LaneChangeModel
from lanechange.core.record import RECORD_KEYS
from lanechange.core.settings import ModelSettings
from lanechange.core.topdown import EGO_COLOR, PIXELS_PER_M, frame_shape, render_rgb

SEEDS = range(5)


def same_state(a, b) -> bool:
    return np.array_equal(a.data, b.data, equal_nan=True) and np.array_equal(a.meta, b.meta)


@pytest.mark.parametrize("info_hidden", [False, True])
def test_check_env_passes(info_hidden: bool) -> None:
    # check_env samples actions without the mask, so the checked env turns illegal actions into the brake.
    env = gym.make(ENV_ID, rho=0.75, render_mode="rgb_array", illegal_action="brake", info_hidden=info_hidden)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)
        check_env(env)


def test_module_qualified_id_registers_on_make() -> None:
    env = gym.make("lanechange:Freeway-v0")
    assert isinstance(env.unwrapped, FreewayEnv)


def test_spaces_masks_and_semantics_over_random_episodes() -> None:
    env = gym.make(ENV_ID, rho=0.0, lam=1.0)
    model = LaneChangeModel(ModelSettings(rho=0.0, lam=1.0))
    assert env.action_space == gym.spaces.Discrete(10) and env.observation_space.shape == (11, 5)
    ends = set()
    for seed in SEEDS:
        obs, info = env.reset(seed=seed)
        while True:
            assert env.observation_space.contains(obs)
            state = env.unwrapped.state
            assert np.array_equal(env.unwrapped.action_masks(), model.actions(state)[0])
            assert np.array_equal(info["action_mask"], model.actions(state)[0]) and info["action_mask"][P.BRAKE]
            assert same_state(core_observation(info), state.observation())
            assert "theta" not in info  # the hidden parameters stay hidden
            obs, reward, terminated, truncated, info = env.step(random_legal(obs, info))
            unsafe_pen = -1.0 if info["unsafe"] else 0.0
            assert reward == pytest.approx(unsafe_pen + (1.0 if info["terminal"] == "lane" else 0.0))
            if info["terminal"]:
                assert terminated == (info["terminal"] in TERMINATED) and truncated == (info["terminal"] in TRUNCATED)
                assert terminated != truncated
                ends.add(info["terminal"])
                break
            assert not terminated and not truncated
        with pytest.raises(RuntimeError, match="reset"):
            env.step(P.BRAKE)
    assert ends <= {"lane", "distance"}
    assert set(TERMINATED) | set(TRUNCATED) == {t for t in P.TERMINAL_NAMES if t}


def test_terminate_unsafe_ends_on_brake_or_speed() -> None:
    env = gym.make(ENV_ID, rho=0.0, lam=0.0, terminate_unsafe=True)
    seen = []
    for seed in range(40):
        obs, info = env.reset(seed=seed)
        terminated = truncated = False
        while not (terminated or truncated):
            obs, _, terminated, truncated, info = env.step(random_legal(obs, info))
        seen.append(info["terminal"])
        if info["terminal"] in ("brake", "speed"):
            assert terminated and not truncated and info["unsafe"]
            return
    pytest.fail(f"no brake/speed terminal in 40 random-policy episodes: {seen}")


def test_illegal_action_raises_or_brakes() -> None:
    env = gym.make(ENV_ID, rho=0.0)
    obs, info = env.reset(seed=1)
    illegal = int(np.flatnonzero(~info["action_mask"])[0])
    with pytest.raises(ValueError, match=f"action {illegal} .* is not legal"):
        env.step(illegal)
    with pytest.raises(ValueError, match="integer in"):
        env.step(10)
    braking = gym.make(ENV_ID, rho=0.0, illegal_action="brake")
    twin = gym.make(ENV_ID, rho=0.0)
    braking.reset(seed=1)
    twin.reset(seed=1)
    obs_b, r_b, *_, info_b = braking.step(illegal)
    obs_t, r_t, *_, info_t = twin.step(P.BRAKE)
    assert info_b["illegal_action"] and info_b["action"] == P.BRAKE and not info_t["illegal_action"]
    assert np.array_equal(obs_b, obs_t) and r_b == r_t
    with pytest.raises(ValueError, match="illegal_action"):
        gym.make(ENV_ID, illegal_action="ignore")


@pytest.mark.parametrize("rho", [0.0, 0.75, 1.0])
def test_reset_seed_gives_the_episode_scene(rho: float) -> None:
    env = gym.make(ENV_ID, rho=rho, info_hidden=True)
    for seed in SEEDS:
        _, info = env.reset(seed=seed)
        ep = Episode(EpisodeConfig(planner="heuristic", rho=rho, seed=seed))
        assert same_state(env.unwrapped.state, ep.state)
        present = ep.state.present  # info_hidden: every present car's true parameters
        assert np.array_equal(core_true_state(info).data[:, present], ep.state.data[:, present])
    _, a = env.reset(seed=7)
    s7 = env.unwrapped.state.copy()
    env.reset()  # no seed: drawn from np_random, so it continues deterministically
    _, b = env.reset(seed=7)
    assert same_state(env.unwrapped.state, s7) and a["seed"] == b["seed"] == 7


@pytest.mark.parametrize("rho", [0.0, 1.0])
def test_heuristic_trajectory_equals_episode_and_simulate(rho: float) -> None:
    env = gym.make(ENV_ID, rho=rho, lam=1.0)
    for seed in SEEDS:
        obs, info = env.reset(seed=seed)
        ep = Episode(EpisodeConfig(planner="heuristic", rho=rho, lam=1.0, seed=seed))
        while not ep.done:
            rec = ep.step()
            obs, reward, terminated, truncated, info = env.step(heuristic(obs, info))
            assert info["action"] == rec.action and reward == rec.reward and info["terminal"] == rec.terminal
            assert same_state(env.unwrapped.state, ep.state)
        assert terminated or truncated
        record = run_policy_episode(heuristic, seed, "heuristic", rho=rho, lam=1.0)
        want = ep.record()
        assert tuple(record) == RECORD_KEYS and [type(v) for v in record.values()] == [type(v) for v in want.values()]
        for key in ("terminal", "success", "steps", "distance", "hard_brakes", "unsafe", "min_speed", "seed"):
            assert record[key] == want[key], key
        sim = simulate(ModelSettings(rho=rho, lam=1.0), "heuristic", 1, seed)
        assert sim["terminals"][record["terminal"]] == 1 and sim["mean_steps"] == record["steps"]
        assert sim["mean_distance"] == pytest.approx(record["distance"], abs=1e-9)
        assert sim["min_speed"] == pytest.approx(record["min_speed"], abs=1e-9)


@pytest.mark.parametrize("planner", ["qmdp", "pomcpow", "mean-state-mdp", "omniscient", "assume-normal"])
def test_planner_policies_take_the_episodes_decisions(planner: str) -> None:
    """Through the env, each planner (its belief fed by the env's observations) reproduces Episode's run."""
    policy = PlannerPolicy(planner, iterations=30, depth=6)
    for seed in (3, 4):
        want = Episode(EpisodeConfig(planner=planner, rho=0.75, lam=1.0, seed=seed, iterations=30, depth=6)).run()
        got = run_policy_episode(policy, seed, planner, depth=6, rho=0.75, lam=1.0)
        for key in ("terminal", "steps", "distance", "hard_brakes", "unsafe", "min_speed", "iterations", "depth"):
            assert got[key] == want[key], (seed, key)


def test_render_rgb_array_draws_the_scene() -> None:
    env = gym.make(ENV_ID, rho=0.0, render_mode="rgb_array")
    env.reset(seed=2)
    img = env.render()
    settings = env.unwrapped.settings
    assert img.shape == frame_shape(settings) and img.dtype == np.uint8
    assert np.array_equal(img, render_rgb(env.unwrapped.state, settings))
    ego_px = np.all(img == EGO_COLOR, axis=-1)
    rows, cols = np.nonzero(ego_px)
    assert len(cols) == int(settings.l_car * PIXELS_PER_M) * int(2.0 * PIXELS_PER_M)  # one 4 m x 2 m ego box
    plain = gym.make(ENV_ID)
    plain.reset(seed=2)
    assert plain.render() is None


def test_render_colours_are_the_views_scene() -> None:
    """The views draw with core.topdown's colours and road geometry (one home; core may not import server)."""
    import lanechange.core.topdown as top
    from lanechange.server.views import scene_colors, scene_road

    for name in ("EGO_COLOR", "TIMID_COLOR", "AGGRESSIVE_COLOR", "UNKNOWN_COLOR", "agg_colors"):
        assert getattr(top, name) is getattr(scene_colors, name), name
    for name in ("LANE_WIDTH", "CAR_WIDTH", "DASH_LENGTH", "DASH_PERIOD", "lane_to_m"):
        assert getattr(top, name) is getattr(scene_road, name), name
