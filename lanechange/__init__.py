"""lanechange: POMDP planning with hidden human driver states (the freeway lane-change study of SPEC §1–8).

One import name for the whole project (issue 18 item 1): the repository's folders ``core/``, ``jobs/``, ``server/``,
``cli/``, ``bench/`` and ``static/`` install as ``lanechange.core``, ``lanechange.jobs``, ... (pyproject.toml maps
them), so a user's own ``core`` or ``server`` package can never shadow ours or be overwritten by it.

``import lanechange`` registers the Gymnasium environment, as ``import highway_env`` does, under ``ENV_ID``
(``lanechange/Freeway-v0``) and ``Freeway-v0``, so ``gymnasium.make("lanechange:Freeway-v0")`` (Gymnasium imports the
module named before the colon) works with no import of ours.  The public names below load on first use: importing
``lanechange`` alone compiles nothing.
"""

from __future__ import annotations

import importlib
from importlib import metadata
from pathlib import Path
from typing import Any

import gymnasium as gym

try:
    __version__ = metadata.version("lanechange")
except metadata.PackageNotFoundError:  # a source checkout that was never installed
    __version__ = "0+unknown"

_HERE = Path(__file__).resolve().parent
if not (_HERE / "core").is_dir() and (_HERE.parent / "core" / "__init__.py").is_file():
    # A source checkout on sys.path (a worktree run with PYTHONPATH, no install): the sub-packages are the folders
    # beside this one.  An installed wheel has them inside this folder and never takes this branch.
    __path__.append(str(_HERE.parent))

ENV_ID = "lanechange/Freeway-v0"
"""The Gymnasium id of the freeway environment (lanechange.core.gym_env.FreewayEnv)."""
SHORT_ENV_ID = "Freeway-v0"
"""The same environment under the name ``gymnasium.make("lanechange:Freeway-v0")`` looks up."""
ENTRY_POINT = "lanechange.core.gym_env:FreewayEnv"


def register_envs() -> None:
    """Register ENV_ID and SHORT_ENV_ID (idempotent). No TimeLimit: the SPEC's step cap is the world's own."""
    for env_id in (ENV_ID, SHORT_ENV_ID):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=ENTRY_POINT, disable_env_checker=False)


register_envs()

_EXPORTS = {
    "FreewayEnv": "lanechange.core.gym_env",
    "core_observation": "lanechange.core.gym_env",
    "core_true_state": "lanechange.core.gym_env",
    "PlannerPolicy": "lanechange.core.gym_policies",
    "random_legal": "lanechange.core.gym_policies",
    "make_env": "lanechange.core.gym_policies",
    "run_policy_episode": "lanechange.core.gym_policies",
    "LaneChangeModel": "lanechange.core.model",
    "ModelSettings": "lanechange.core.settings",
    "Episode": "lanechange.core.episode",
    "EpisodeConfig": "lanechange.core.episode",
    "make_planner": "lanechange.core.planners",
    "PlannerSettings": "lanechange.core.planners",
}
__all__ = ["ENV_ID", "SHORT_ENV_ID", "register_envs", "__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    """The public names, imported on first use (PEP 562)."""
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'lanechange' has no attribute {name!r}")
