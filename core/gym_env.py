"""The freeway lane-change world as a Gymnasium environment, ``lanechange/Freeway-v0`` (SPEC §1–5).

``import lanechange`` registers the id (Gymnasium 1.x no longer loads entry-point plugins, so the package registers
it when imported, as ``import highway_env`` does; ``gymnasium.make("lanechange:Freeway-v0")`` imports it for you):

    env = gymnasium.make("lanechange/Freeway-v0", lam=1.0, rho=0.75, expansion=1.0, terminate_unsafe=False,
                         render_mode=None | "rgb_array", illegal_action="raise" | "brake", info_hidden=False)

- **Observation**: what the planners see, the physical state (SPEC §6: the behaviour parameters are hidden), as a
  ``float32`` Box of shape ``(N_max + 1, 5)``: one row per slot (slot 0 the ego at ``x = 50``), columns
  ``x, y, v, ydot, present``; an empty slot is all zeros.  The same observation as a ``core.state.State`` (theta
  NaN, with car ids, distance and time: what ``core``'s planners and filters take) is
  ``core_observation(info)``, rebuilt from the plain arrays in ``info["core"]``.
- **Action**: ``Discrete(10)``, SPEC §5's nine ``(acc, ydot)`` pairs then the brake.  ``action_masks()`` (the
  sb3-contrib ``MaskablePPO`` convention) and ``info["action_mask"]`` give the legal ones (SPEC §5 pruning); an
  illegal action raises ``ValueError``, or with ``illegal_action="brake"`` becomes the brake (always legal) and
  ``info["illegal_action"]`` is True.
- **Reward, termination**: SPEC §5's, unchanged: ``+1`` on entering the target lane, ``-λ`` on a transition with a
  hard brake or a too-slow car; ``terminated`` for ``lane``, ``distance``, ``brake``, ``speed``; ``truncated`` for
  the step cap (``steps``).  ``info`` carries ``terminal`` (the reason, ``""`` while running), ``hard_brakes`` and
  ``unsafe`` of the transition, ``min_speed``, ``distance``, ``time``, ``steps``, ``seed`` (the episode's) and
  ``action`` (the one applied); the reset info adds ``settings`` (the world's ``ModelSettings``).
- **Seeds**: ``reset(seed=k)`` builds episode k exactly as ``lanechange episode --seed k`` and ``lanechange
  simulate`` do (``core.rng.EpisodeStreams``: the scene stream builds the initial scene, the world stream drives
  every step, one fixed draw count per step whatever the action), so an agent meets the same scenes and world
  noise as every planner (common random numbers).  ``reset()`` without a seed draws one from ``np_random``.
- **Oracle baselines**: ``info_hidden=True`` adds ``info["theta"]`` (the ``(N_max + 1, 8)`` behaviour matrix, 0 in
  empty slots); ``core_true_state(info)`` is the full state.
- ``render_mode="rgb_array"`` draws the scene top-down (``core.topdown``: ego green, others blue to red).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lanechange import ENV_ID  # noqa: F401  (re-exported: the package registers it, lanechange/__init__.py)
from lanechange.core import params as P
from lanechange.core.model import LaneChangeModel
from lanechange.core.rng import EpisodeStreams
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State
from lanechange.core.topdown import render_rgb

OBS_FIELDS = ("x", "y", "v", "ydot", "present")
TERMINATED = ("lane", "distance", "brake", "speed")  # SPEC §5 terminal reasons that end the MDP
TRUNCATED = ("steps",)  # the step cap: a time limit, not a state of the task
ILLEGAL_ACTIONS = ("raise", "brake")
SEED_BOUND = 2**31  # reset() without a seed draws the episode seed below this from np_random


class FreewayEnv(gym.Env[np.ndarray, np.int64]):
    """SPEC §1–5's world behind the Gymnasium API (see the module docstring for the spaces and `info`)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1.0 / ModelSettings().dt}

    def __init__(
        self,
        lam: float = 1.0,
        rho: float = 0.75,
        expansion: float = 1.0,
        terminate_unsafe: bool = False,
        render_mode: str | None = None,
        illegal_action: str = "raise",
        info_hidden: bool = False,
        lc_follow_acc: float | None = None,
    ) -> None:
        """`lc_follow_acc` overrides SPEC §5's lane-change follower threshold (3.0): the Assume-normal planner's
        world prunes with its own 2.1 (SPEC §7, core.gym_policies); leave it None otherwise."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if illegal_action not in ILLEGAL_ACTIONS:
            raise ValueError(f"illegal_action must be 'raise' or 'brake', got {illegal_action!r}")
        settings = ModelSettings(lam=float(lam), rho=float(rho), expansion=float(expansion))
        settings = settings.with_(terminate_unsafe=bool(terminate_unsafe))
        if lc_follow_acc is not None:
            settings = settings.with_(lc_follow_acc=float(lc_follow_acc))
        self.world = LaneChangeModel(settings)
        self.render_mode = render_mode
        self.illegal_action = illegal_action
        self.info_hidden = bool(info_hidden)
        c = settings.capacity
        lo = np.zeros((c, len(OBS_FIELDS)), dtype=np.float32)
        hi = np.empty_like(lo)
        hi[:, 0] = settings.scene_length
        hi[:, 1] = settings.n_lanes
        hi[:, 2] = np.inf
        hi[:, 3] = settings.ydot_lc
        hi[:, 4] = 1.0
        lo[:, 3] = -settings.ydot_lc
        self.observation_space = spaces.Box(lo, hi, dtype=np.float32)
        self.action_space = spaces.Discrete(P.N_ACTIONS)
        self.state: State | None = None
        self.seed_used: int | None = None
        self._streams: EpisodeStreams | None = None
        self._mask = np.zeros(P.N_ACTIONS, dtype=np.bool_)
        self._done = False

    @property
    def settings(self) -> ModelSettings:
        """The world's settings (SPEC §1–5)."""
        return self.world.settings

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start episode `seed` (the same scene and world noise as `lanechange episode --seed seed`)."""
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(SEED_BOUND))
        if episode_seed < 0:
            raise ValueError(f"seed must be >= 0, got {episode_seed}")
        self.seed_used = episode_seed
        self._streams = EpisodeStreams.from_seed(episode_seed)
        self.state = self.world.initial_state(self._streams.scene)
        self._done = False
        self._mask = self.world.actions(self.state)[0]
        info = self._info(-1, 0.0, 0, False, "", False)
        info["settings"] = self.settings
        return self._observe(), info

    def step(self, action: int | np.integer) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply `action` (raises on an illegal one unless illegal_action="brake") and step the world once."""
        if self.state is None or self._streams is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode is over; call reset()")
        a = int(action)
        if not 0 <= a < P.N_ACTIONS:
            raise ValueError(f"action must be an integer in [0, {P.N_ACTIONS}), got {action!r}")
        illegal = not bool(self._mask[a])
        if illegal:
            if self.illegal_action == "raise":
                legal = ", ".join(f"{k} {P.ACTION_NAMES[k]}" for k in np.flatnonzero(self._mask))
                raise ValueError(
                    f"action {a} ({P.ACTION_NAMES[a]}) is not legal in this state (SPEC §5 pruning); legal: {legal} "
                    "(env.action_masks(), info['action_mask']; or make the env with illegal_action='brake')"
                )
            a = P.BRAKE
        res = self.world.step(self.state, a, self._streams.world)
        self.state = res.state
        self._done = bool(res.terminal)
        self._mask = self.world.actions(self.state)[0]
        info = self._info(a, res.min_speed, res.hard_brakes, res.unsafe, res.terminal, illegal)
        terminated = res.terminal in TERMINATED
        truncated = res.terminal in TRUNCATED
        return self._observe(), float(res.reward), terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """The legal actions now (SPEC §5 pruning), a bool array of 10; the brake (9) is always legal."""
        return self._mask.copy()

    def render(self) -> np.ndarray | None:
        """The scene top-down as an RGB array (render_mode="rgb_array"), else None."""
        if self.render_mode != "rgb_array" or self.state is None:
            return None
        return render_rgb(self.state, self.settings)

    def _observe(self) -> np.ndarray:
        assert self.state is not None
        s = self.state
        out = np.zeros(self.observation_space.shape, dtype=np.float32)
        p = s.present
        out[p, 0] = s.x[p]
        out[p, 1] = s.y[p]
        out[p, 2] = s.v[p]
        out[p, 3] = s.ydot[p]
        out[p, 4] = 1.0
        return out

    def _info(
        self, action: int, min_speed: float, hard_brakes: int, unsafe: bool, terminal: str, illegal: bool
    ) -> dict[str, Any]:
        assert self.state is not None
        s = self.state
        info: dict[str, Any] = {
            "action_mask": self._mask.copy(),
            "action": int(action),  # applied on the transition that led here (-1 after reset)
            "illegal_action": bool(illegal),
            "terminal": terminal,
            "hard_brakes": int(hard_brakes),
            "unsafe": bool(unsafe),
            "min_speed": float(min_speed if action >= 0 else s.v[s.present].min()),
            "distance": s.distance,
            "time": s.time,
            "steps": s.steps,
            "seed": self.seed_used,
            "core": {"physical": s.data[: P.TH0].copy(), "ego_theta": s.theta[0].copy(), "meta": s.meta.copy()},
        }
        if self.info_hidden:
            theta = s.theta.copy()
            theta[~s.present] = 0.0
            info["theta"] = theta
        return info


def core_observation(info: dict[str, Any]) -> State:
    """The observation as core's planners and filters take it (``State.observation()``: other cars' theta NaN),
    rebuilt from ``info["core"]`` (plain arrays, so Gymnasium's checker can compare infos exactly)."""
    core = info["core"]
    physical = np.asarray(core["physical"])
    data = np.full((P.NF, physical.shape[1]), np.nan)
    data[: P.TH0] = physical
    data[P.TH0 :, 0] = core["ego_theta"]
    return State(data, np.array(core["meta"], dtype=np.float64))


def core_true_state(info: dict[str, Any]) -> State:
    """The full state with every present car's behaviour, from an ``info_hidden=True`` env's info (Omniscient)."""
    if "theta" not in info:
        raise KeyError("info has no 'theta': make the env with info_hidden=True")
    s = core_observation(info)
    present = s.present
    s.theta[present] = np.asarray(info["theta"])[present]
    return s
