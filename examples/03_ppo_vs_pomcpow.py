# %% [markdown]
# # PPO beside POMCPOW on the same seeds
#
# Stable-Baselines3's PPO trains on the Gymnasium env `lanechange/Freeway-v0` (no glue code: an illegal action is
# replaced by the nearest legal one, `core.gym_env`), then the trained policy and the POMCPOW planner drive the
# same episodes: `reset(seed=k)` builds episode k exactly as the planners' runs do (common random numbers), so
# the comparison is seed by seed.  A few thousand steps teach PPO little; the point is the loop, not the score.

# %%
import os

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO

import lanechange
from lanechange import PlannerPolicy, run_policy_episode

TINY = os.environ.get("EXAMPLE_SIZE") == "tiny"
TRAIN_STEPS, ROLLOUT, SEEDS = (1024, 256, range(2)) if TINY else (4096, 512, range(10))
ITERATIONS, DEPTH = (20, 6) if TINY else (1000, 40)
torch.set_num_threads(1)  # the network is tiny: one thread trains faster than many

# %%
env = gym.make(lanechange.ENV_ID, rho=1.0, lam=1.0)
model = PPO("MlpPolicy", env, n_steps=ROLLOUT, batch_size=128, n_epochs=2, seed=0, device="cpu", verbose=0)
model.learn(TRAIN_STEPS)
print(f"PPO trained for {model.num_timesteps} steps")


# %% [markdown]
# Any callable `policy(obs, info) -> action` runs through an episode into SPEC §8's record
# (`run_policy_episode`); `PlannerPolicy("pomcpow")` is the planner behind the same interface.


# %%
def ppo_policy(obs: np.ndarray, info: dict) -> int:
    return int(model.predict(obs, deterministic=True)[0])


pomcpow = PlannerPolicy("pomcpow", iterations=ITERATIONS, depth=DEPTH)
records = {
    "ppo": [run_policy_episode(ppo_policy, seed, "ppo", rho=1.0, lam=1.0) for seed in SEEDS],
    "pomcpow": [run_policy_episode(pomcpow, seed, "pomcpow", depth=DEPTH, rho=1.0, lam=1.0) for seed in SEEDS],
}
print(f"{'seed':>4} {'PPO':>22} {'POMCPOW':>22}")
for k, seed in enumerate(SEEDS):
    row = [f"{r[k]['terminal']:>8} {r[k]['distance']:6.0f} m {r[k]['hard_brakes']} hb" for r in records.values()]
    print(f"{seed:>4} {row[0]:>22} {row[1]:>22}")
for name, recs in records.items():
    success = np.mean([r["success"] for r in recs])
    unsafe = np.mean([r["unsafe"] for r in recs])
    print(f"{name:>8}: success {success:.2f}, unsafe {unsafe:.2f} over {len(recs)} seeds")
assert [r["seed"] for r in records["ppo"]] == [r["seed"] for r in records["pomcpow"]] == list(SEEDS)
