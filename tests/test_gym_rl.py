"""RL libraries drive the default env with no glue code (issue 18 item 2): SB3's env checker, PPO (which samples
every action of the space, illegal ones included) and sb3-contrib's MaskablePPO (which reads action_masks())."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from sb3_contrib import MaskablePPO
from sb3_contrib.common.maskable.utils import get_action_masks
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_checker import check_env

from lanechange.core.gym_env import ENV_ID

TRAIN_STEPS = 2048  # "a few thousand steps": four rollouts of ROLLOUT steps
ROLLOUT = 512
PPO_ARGS = {"n_steps": ROLLOUT, "batch_size": 128, "n_epochs": 2, "seed": 0, "device": "cpu"}
TORCH_THREADS = 1  # the networks are tiny: on 2 shared cores one thread trains 2-3x faster than torch's default


@pytest.fixture(autouse=True)
def one_torch_thread():
    """torch's intra-op threads for these tests only (restored after)."""
    before = torch.get_num_threads()
    torch.set_num_threads(TORCH_THREADS)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True)
def sb3_logs_in_tmp(tmp_path, monkeypatch):
    """SB3's learn() makes a log folder, by default a new SB3-<time> folder in the system's temporary directory."""
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path))


@pytest.mark.parametrize("config", [{}, {"observation": "kinematics"}])
def test_sb3_check_env_passes_on_the_default_env(config: dict) -> None:
    with pytest.warns(UserWarning, match="unconventional shape"):  # (11, 5): SB3 flattens it, as highway-env's
        check_env(gym.make(ENV_ID, config=config))


class IllegalCounter(BaseCallback):
    """Counts the rollout steps whose sampled action the env substituted (info["illegal_action"])."""

    def __init__(self) -> None:
        super().__init__()
        self.illegal = 0

    def _on_step(self) -> bool:
        self.illegal += sum(bool(info["illegal_action"]) for info in self.locals["infos"])
        return True


def count_illegal(model: PPO | MaskablePPO, env: gym.Env, episodes: int, masked: bool) -> tuple[int, int]:
    """Run the trained policy greedily; (illegal actions asked, steps)."""
    illegal = steps = 0
    for seed in range(episodes):
        obs, info = env.reset(seed=seed)
        done = False
        while not done:
            kwargs = {"action_masks": env.unwrapped.action_masks()} if masked else {}
            action, _ = model.predict(obs, deterministic=True, **kwargs)
            obs, _, terminated, truncated, info = env.step(action)
            illegal += info["illegal_action"]
            steps += 1
            done = terminated or truncated
    return illegal, steps


def test_ppo_trains_on_the_default_env() -> None:
    """Plain PPO crashed on its first rollout step (issue 18 D1); now every sampled action is accepted."""
    env = gym.make(ENV_ID)
    counter = IllegalCounter()
    model = PPO("MlpPolicy", env, **PPO_ARGS).learn(TRAIN_STEPS, callback=counter)
    assert model.num_timesteps >= TRAIN_STEPS
    assert counter.illegal > 0  # the rollouts did ask for illegal actions, and each got its substitute
    _, steps = count_illegal(model, env, 2, masked=False)
    assert steps > 0


def test_maskable_ppo_trains_and_asks_only_legal_actions() -> None:
    env = gym.make(ENV_ID, observation="kinematics")
    model = MaskablePPO("MlpPolicy", env, **PPO_ARGS).learn(TRAIN_STEPS)
    assert model.num_timesteps >= TRAIN_STEPS
    masks = get_action_masks(model.get_env())  # found through gym.make's wrappers, no glue code
    assert masks.shape == (1, env.action_space.n) and masks[0, -1]
    illegal, steps = count_illegal(model, env, 2, masked=True)
    assert steps > 0 and illegal == 0
    assert np.all(env.observation_space.low <= 0) and np.all(env.observation_space.high == 1)
