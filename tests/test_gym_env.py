"""The Gymnasium environment (issue 11 §2, issue 18 items 2 and 3): checker, spaces, masks, illegal-action
substitutes, config, argument bounds, both observation types, copies, SPEC §5 semantics, common random numbers with
Episode and `lanechange simulate`, the planners as policies, rendering."""

from __future__ import annotations

import copy
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lanechange.cli.simulate import simulate
from lanechange.core import params as P
from lanechange.core.bounds import ConfigError
from lanechange.core.episode import Episode, EpisodeConfig
from lanechange.core.gym_env import (
    DEFAULTS,
    ENV_ID,
    TERMINATED,
    TRUNCATED,
    FreewayEnv,
    core_observation,
    core_true_state,
    nearest_legal,
)
from lanechange.core.gym_observations import SPEED_SCALE
from lanechange.core.gym_policies import PlannerPolicy, heuristic, random_legal, run_policy_episode
from lanechange.core.model import LaneChangeModel
from lanechange.core.record import RECORD_KEYS
from lanechange.core.rng import EpisodeStreams
from lanechange.core.settings import ModelSettings
from lanechange.core.topdown import EGO_COLOR, PIXELS_PER_M, frame_shape, render_rgb

SEEDS = range(5)


def same_state(a, b) -> bool:
    return np.array_equal(a.data, b.data, equal_nan=True) and np.array_equal(a.meta, b.meta)


@pytest.mark.parametrize(
    "kwargs", [{}, {"info_hidden": True, "render_mode": "rgb_array"}, {"observation": "kinematics"}], ids=str
)
def test_check_env_passes(kwargs: dict) -> None:
    """Gymnasium's checker samples actions without the mask: the default env accepts every one (issue 18 D1)."""
    env = gym.make(ENV_ID, **kwargs)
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


def test_illegal_action_raises_brakes_or_gets_the_nearest_legal() -> None:
    env = gym.make(ENV_ID, rho=0.0, illegal_action="raise")
    obs, info = env.reset(seed=1)
    illegal = int(np.flatnonzero(~info["action_mask"])[0])
    with pytest.raises(ValueError, match=f"action {illegal} .* is not legal"):
        env.step(illegal)
    with pytest.raises(ValueError, match="integer in"):
        env.step(10)
    for mode, substitute in (("brake", P.BRAKE), ("nearest", nearest_legal(illegal, info["action_mask"]))):
        subst = gym.make(ENV_ID, rho=0.0, illegal_action=mode)
        twin = gym.make(ENV_ID, rho=0.0)
        subst.reset(seed=1)
        twin.reset(seed=1)
        obs_s, r_s, *_, info_s = subst.step(illegal)
        obs_t, r_t, *_, info_t = twin.step(substitute)
        assert info_s["illegal_action"] and info_s["action"] == substitute and info_s["requested_action"] == illegal
        assert not info_t["illegal_action"] and info_t["requested_action"] == info_t["action"] == substitute
        assert np.array_equal(obs_s, obs_t) and r_s == r_t
    with pytest.raises(ValueError, match="illegal_action"):
        gym.make(ENV_ID, illegal_action="ignore")


def test_nearest_legal_is_the_documented_substitute() -> None:
    """Over every mask (the brake always legal): the asked action when legal; else the same lateral part with the
    largest legal acceleration not above the asked one; else keeping the lane likewise; else the brake."""
    keep = P.ACTION_LAT[P.COAST_KEEP]
    for bits in range(2**P.BRAKE):
        mask = np.array([(bits >> k) & 1 for k in range(P.BRAKE)] + [1], dtype=np.bool_)
        for a in range(P.N_ACTIONS):
            got = nearest_legal(a, mask)
            if mask[a]:
                assert got == a
                continue
            want = P.BRAKE
            for lat in (P.ACTION_LAT[a], keep):
                ok = [b for b in range(P.BRAKE) if mask[b] and P.ACTION_LAT[b] == lat]
                ok = [b for b in ok if P.ACTION_ACC[b] <= P.ACTION_ACC[a]]
                if ok:
                    want = max(ok, key=lambda b: P.ACTION_ACC[b])
                    break
            assert got == want, (bits, a)


def test_the_default_env_accepts_every_action_of_its_space() -> None:
    """action_space.sample() episodes crashed at step 0 (issue 18 D1); now each illegal sample is substituted."""
    env = gym.make(ENV_ID)
    env.action_space.seed(0)
    substituted = 0
    for seed in SEEDS:
        obs, info = env.reset(seed=seed)
        done = False
        while not done:
            mask = info["action_mask"]
            a = int(env.action_space.sample())
            obs, _, terminated, truncated, info = env.step(a)
            assert info["requested_action"] == a and info["action"] == nearest_legal(a, mask)
            assert info["illegal_action"] == (not mask[a]) and mask[info["action"]]
            substituted += info["illegal_action"]
            done = terminated or truncated
    assert substituted > 0


def kinematics_to_rows(obs: np.ndarray, settings: ModelSettings) -> np.ndarray:
    """The cars of a kinematics observation back in the world's units (x, y, v, ydot), ego first."""
    p = obs[:, 0] > 0.5
    span = settings.n_lanes - 1.0
    ego = obs[0]
    x0, y0, v0 = settings.ego_x, 1.0 + ego[2] * span, ego[3] * SPEED_SCALE
    rows = np.column_stack(
        [x0 + obs[:, 1] * settings.scene_length, y0 + obs[:, 2] * span, v0 + obs[:, 3] * SPEED_SCALE, obs[:, 4]]
    )
    rows[0] = (x0, y0, v0, ego[4] * settings.ydot_lc)
    rows[1:, 3] *= settings.ydot_lc
    return rows[p]


def test_kinematics_observation_is_ego_relative_sorted_and_bounded() -> None:
    kin = gym.make(ENV_ID, config={"observation": "kinematics"})
    absolute = gym.make(ENV_ID)
    space = kin.observation_space
    assert space.shape == (11, 5) and np.all(space.low[:, 0] == 0) and np.all(space.low[:, 1:] == -1)
    assert np.all(space.high == 1)
    settings = kin.unwrapped.settings
    for seed in SEEDS:
        obs_k, info = kin.reset(seed=seed)
        obs_a, _ = absolute.reset(seed=seed)
        done = False
        while not done:
            assert space.contains(obs_k)
            present = obs_k[:, 0] > 0.5
            n = int(present.sum())
            assert present[:n].all() and not present[n:].any() and not obs_k[n:].any()  # cars first, then zeros
            dist = np.abs(obs_k[1:n, 1])
            assert np.all(np.diff(dist) >= 0)  # sorted by distance to the ego
            cars = kinematics_to_rows(obs_k, settings)
            want = obs_a[obs_a[:, 4] > 0.5, :4]
            assert len(cars) == len(want)
            np.testing.assert_allclose(cars[0], want[0], atol=1e-4)  # the ego's own row
            np.testing.assert_allclose(
                cars[np.lexsort(cars.T[::-1])], want[np.lexsort(want.T[::-1])], atol=1e-4
            )  # the same cars
            a = random_legal(obs_k, info)
            obs_k, _, terminated, truncated, info = kin.step(a)
            obs_a, *_ = absolute.step(a)
            done = terminated or truncated


def test_config_takes_the_keyword_arguments_keys() -> None:
    by_config = gym.make(ENV_ID, config={"lam": 2.0, "rho": 0.0, "terminate_unsafe": True, "info_hidden": True})
    by_kwargs = gym.make(ENV_ID, lam=2.0, rho=0.0, terminate_unsafe=True, info_hidden=True)
    both = gym.make(ENV_ID, config={"lam": 2.0, "rho": 0.0}, lam=2, terminate_unsafe=True, info_hidden=True)
    for env in (by_config, both):
        assert env.unwrapped.settings == by_kwargs.unwrapped.settings
        assert env.unwrapped.config == by_kwargs.unwrapped.config
    assert by_config.unwrapped.config == {
        **DEFAULTS,
        "lam": 2.0,
        "rho": 0.0,
        "terminate_unsafe": True,
        "info_hidden": True,
    }
    assert "theta" in by_config.reset(seed=0)[1]
    with pytest.raises(ConfigError, match=r"lam: given both as an argument \(3\.0\) and in config \(2\.0\)"):
        gym.make(ENV_ID, config={"lam": 2.0}, lam=3.0)
    with pytest.raises(ConfigError, match="speed: unknown env argument"):
        gym.make(ENV_ID, config={"speed": 1})
    with pytest.raises(ConfigError, match="config: must be a dict"):
        gym.make(ENV_ID, config=[("lam", 1.0)])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"lam": -1}, r"lam: must be in \[0, 1e\+06\], got -1"),
        ({"lam": float("nan")}, "lam: must be a finite number, got nan"),
        ({"expansion": 1e300}, r"expansion: must be in \[0.01, 10\], got 1e\+300"),
        ({"rho": 1.5}, r"rho: must be in \[0, 1\]"),
        ({"lam": "1"}, "lam: must be a number"),
        ({"config": {"expansion": float("inf")}}, "expansion: must be a finite number"),
        ({"lc_follow_acc": -2.1}, "lc_follow_acc: must be in"),
        ({"terminate_unsafe": 1}, "terminate_unsafe: must be True or False"),
        ({"observation": "pixels"}, "observation: must be one of 'absolute', 'kinematics' or a dict"),
        ({"config": {"render_mode": "window"}}, "render_mode: must be one of None, 'rgb_array', 'human'"),
        ({"observation": {"type": "OccupancyGrid"}}, "observation.type: must be one of 'Absolute', 'Kinematics'"),
        ({"observation": {"type": "Kinematics", "vehicles_count": 5}}, "observation.vehicles_count: this env's"),
        ({"observation": {"type": "Kinematics", "see_behind": True}}, "observation.see_behind: not offered"),
        ({"observation": 3}, "observation: must be one of 'absolute', 'kinematics' or a dict"),
    ],
)
def test_every_argument_goes_through_the_bounds(kwargs: dict, message: str) -> None:
    """issue 18 D7: λ = -1 rewarded unsafe transitions, λ = NaN gave NaN rewards, f = 1e300 put inf in obs."""
    with pytest.raises(ConfigError, match=message):
        gym.make(ENV_ID, **kwargs)


def test_reset_seed_goes_through_the_bounds() -> None:
    env = gym.make(ENV_ID)
    for seed in (-1, 2**63, 1.5):
        with pytest.raises(ConfigError, match="seed: must be"):
            env.reset(seed=seed)


def same_future(a: gym.Env, b: gym.Env, actions: list[int]) -> None:
    """Step `a` through all of `actions`, then `b`: the obs, rewards, ends and infos are exactly equal."""
    runs = []
    for env in (a, b):
        runs.append([env.step(act) for act in actions])
    for step_a, step_b in zip(*runs, strict=True):
        obs_a, r_a, term_a, trunc_a, info_a = step_a
        obs_b, r_b, term_b, trunc_b, info_b = step_b
        assert np.array_equal(obs_a, obs_b) and (r_a, term_a, trunc_a) == (r_b, term_b, trunc_b)
        assert infos_equal(info_a, info_b)


def infos_equal(a: object, b: object) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(infos_equal(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and np.array_equal(a, b, equal_nan=True)
    return a == b


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
@pytest.mark.parametrize("wrapped", [True, False])
def test_copies_of_the_env_have_the_same_future(how: str, wrapped: bool) -> None:
    """issue 18 D2: a copy's world stream and random views stay its own, so its future is the original's."""
    copier = copy.deepcopy if how == "deepcopy" else (lambda e: pickle.loads(pickle.dumps(e)))
    env = gym.make(ENV_ID, info_hidden=True)
    env = env if wrapped else env.unwrapped
    obs, info = env.reset(seed=4)
    for _ in range(3):
        obs, *_, info = env.step(random_legal(obs, info))
    twin = copier(env)
    actions = [P.COAST_LEFT, P.COAST_KEEP, 8, 0, P.COAST_LEFT, P.BRAKE]  # illegal ones are substituted alike
    same_future(env, twin, actions)
    fresh = copier(gym.make(ENV_ID))  # a copy made before reset resets like the original
    assert np.array_equal(fresh.reset(seed=4)[0], gym.make(ENV_ID).reset(seed=4)[0])


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copies_of_the_model_step_like_the_original(how: str) -> None:
    copier = copy.deepcopy if how == "deepcopy" else (lambda e: pickle.loads(pickle.dumps(e)))
    model = LaneChangeModel(ModelSettings(rho=0.75))
    streams = EpisodeStreams.from_seed(5)
    state = model.initial_state(streams.scene)
    model.step(state, P.BRAKE, copy.deepcopy(streams.world))  # the model's buffers hold a past step's randoms
    twin = copier(model)
    assert np.shares_memory(twin._rnd_u, twin._rnd) and np.shares_memory(twin._rnd_z, twin._rnd)
    rngs = [copy.deepcopy(streams.world), copy.deepcopy(streams.world)]
    states = [state, state.copy()]
    for _ in range(10):
        results = []
        for k, m in enumerate((model, twin)):
            a = m.heuristic(states[k])
            results.append(m.step(states[k], a, rngs[k]))
            states[k] = results[-1].state
        assert same_state(*states) and results[0][1:] == results[1][1:]
        if results[0].terminal:
            break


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


def test_config_edits_apply_at_the_next_reset() -> None:
    """issue 30 item 4: ``config["lam"] = 100`` and ``config["observation"] = "kinematics"`` were shown in the dict
    and ignored by the env; now, as in highway-env, they apply at the next reset."""
    env = gym.make(ENV_ID, rho=0.0, terminate_unsafe=False)
    want = gym.make(ENV_ID, rho=0.0, lam=100.0, observation="kinematics")
    env.reset(seed=0)
    config = env.unwrapped.config
    config["lam"] = 100
    config["observation"] = "kinematics"
    assert env.unwrapped.settings.lam == 1.0  # not before the reset
    obs, info = env.reset(seed=3)
    assert env.unwrapped.config is config and config["lam"] == 100.0
    obs_w, _ = want.reset(seed=3)
    assert env.unwrapped.settings == want.unwrapped.settings and info["settings"].lam == 100.0
    assert np.array_equal(obs, obs_w) and env.observation_space == want.observation_space
    rewards, rewards_w = [], []
    for e, out in ((env, rewards), (want, rewards_w)):
        o, i = e.reset(seed=11)
        done = False
        while not done:
            o, r, term, trunc, i = e.step(P.BRAKE if i["steps"] % 2 else 0)
            out.append(r)
            done = term or trunc
    assert rewards == rewards_w and min(rewards) <= -100.0  # an unsafe transition costs the new λ


def test_configure_updates_config_and_applies_at_reset() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.unwrapped.configure({"lam": 5.0, "observation": {"type": "Kinematics"}, "info_hidden": True})
    assert env.unwrapped.config["observation"] == {"type": "Kinematics"} and env.unwrapped.config["lam"] == 5.0
    obs, info = env.reset(seed=2)
    kin = gym.make(ENV_ID, observation="kinematics")
    assert np.array_equal(obs, kin.reset(seed=2)[0]) and "theta" in info and env.unwrapped.settings.lam == 5.0
    with pytest.raises(ConfigError, match=r"lam: must be in \[0, 1e\+06\], got -1"):
        env.unwrapped.configure({"lam": -1})
    with pytest.raises(ConfigError, match="speed: unknown env argument"):
        env.unwrapped.configure({"speed": 1})
    with pytest.raises(ConfigError, match="render_mode: is fixed when the env is made"):
        env.unwrapped.configure({"render_mode": "rgb_array"})
    assert env.unwrapped.config["lam"] == 5.0  # a refused configure changes nothing


def test_a_bad_config_edit_is_refused_at_reset_with_the_same_error() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.unwrapped.config["expansion"] = 1e300
    with pytest.raises(ConfigError, match=r"expansion: must be in \[0.01, 10\], got 1e\+300"):
        env.reset(seed=1)
    env.unwrapped.config["expansion"] = 2.0
    env.unwrapped.config["observation"] = {"type": "kinematics", "features": ["x", "y"]}
    with pytest.raises(ConfigError, match="observation.features: this env's observation has"):
        env.reset(seed=1)
    env.unwrapped.config["observation"] = "absolute"
    env.unwrapped.config["render_mode"] = "rgb_array"
    with pytest.raises(ConfigError, match="render_mode: is fixed when the env is made"):
        env.reset(seed=1)
    env.unwrapped.config["render_mode"] = None
    env.reset(seed=1)
    assert env.unwrapped.settings.expansion == 2.0


@pytest.mark.parametrize("form", [{"type": "Kinematics"}, {"type": "kinematics", "vehicles_count": 11}])
def test_highway_envs_observation_dict_is_the_kinematics_observation(form: dict) -> None:
    full = {"type": "Kinematics", "features": ["presence", "x", "y", "vx", "vy"], "absolute": False}
    full |= {"order": "sorted", "normalize": True, "clip": True}
    envs = [gym.make(ENV_ID, observation=o) for o in (form, full, "kinematics")]
    obs = [e.reset(seed=5)[0] for e in envs]
    assert all(np.array_equal(o, obs[2]) for o in obs) and envs[0].unwrapped.observation == "kinematics"
    assert envs[0].unwrapped.config["observation"] == form
    absolute = gym.make(ENV_ID, config={"observation": {"type": "Absolute"}})
    assert np.array_equal(absolute.reset(seed=5)[0], gym.make(ENV_ID).reset(seed=5)[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(envs[0].unwrapped)


def test_action_masks_before_reset_raise_a_clear_error() -> None:
    """They were all False, the always-legal brake included (issue 30)."""
    env = gym.make(ENV_ID)
    with pytest.raises(RuntimeError, match=r"action_masks\(\): there is no state before the first reset"):
        env.unwrapped.action_masks()
    env.reset(seed=0)
    assert env.unwrapped.action_masks()[P.BRAKE]


def test_human_render_mode_shows_the_frames_in_a_window(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("pygame", reason="the human extra (pygame-ce) is part of the dev install")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = gym.make(ENV_ID, rho=0.0, render_mode="human")
    env.unwrapped.metadata = {**env.unwrapped.metadata, "render_fps": 1000.0}  # no real-time wait in a test
    obs, info = env.reset(seed=2)
    window, raw = env.unwrapped._window, env.unwrapped
    assert window is not None and np.array_equal(window.frame(), render_rgb(raw.state, raw.settings))
    env.step(P.BRAKE)
    assert np.array_equal(window.frame(), render_rgb(raw.state, raw.settings))
    assert env.render() is None
    twin = copy.deepcopy(env)  # a copy opens no second window until it renders
    assert twin.unwrapped._window is None
    env.close()
    assert env.unwrapped._window is None


def test_human_render_mode_without_pygame_names_the_extra() -> None:
    """In a fresh interpreter where pygame cannot be found: one line naming the extra to install."""
    code = (
        "import sys, importlib.util as u; real = u.find_spec\n"
        "u.find_spec = lambda name, *a: None if name == 'pygame' else real(name, *a)\n"
        "import gymnasium as gym, lanechange\n"
        "try:\n    gym.make(lanechange.ENV_ID, render_mode='human')\n"
        "except ValueError as exc:\n    print(exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == (
        "render_mode: 'human' needs pygame-ce: pip install 'lanechange[human]' (or use render_mode='rgb_array')"
    )
