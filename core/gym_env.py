"""The freeway lane-change world as a Gymnasium environment, ``lanechange/Freeway-v0`` (SPEC §1–5, issues 11, 18).

``import lanechange`` registers the id (Gymnasium 1.x no longer loads entry-point plugins, so the package registers
it when imported, as ``import highway_env`` does; ``gymnasium.make("lanechange:Freeway-v0")`` imports it for you):

    env = gymnasium.make("lanechange/Freeway-v0", lam=1.0, rho=0.75, expansion=1.0, terminate_unsafe=False,
                         render_mode=None | "rgb_array", illegal_action="nearest" | "brake" | "raise",
                         info_hidden=False, observation="absolute" | "kinematics")
    env = gymnasium.make("lanechange/Freeway-v0", config={"lam": 2.0, "observation": "kinematics"})

- **Arguments**: the keyword arguments above, or the same keys in one ``config`` dict (highway-env's habit); a key
  given both ways must have the same value both times.  Every value is checked where it enters (issue 18 D7):
  λ, ρ and f by ``core.bounds`` as the episode fields they are, ``lc_follow_acc`` by ``core.bounds.ENV_BOUNDS``,
  the choices and flags here; a bad one raises ``core.bounds.ConfigError`` (a ``ValueError``) naming the argument.
  ``env.unwrapped.config`` is the resolved dict (DEFAULTS with what was given).
- **Reconfiguring** (issue 30 item 4, as highway-env does): edits of ``env.unwrapped.config`` and
  ``env.unwrapped.configure({...})`` (which updates it) take effect at the next ``reset()``, checked there by the
  same rules and one-line ``ConfigError``s as at construction (``configure`` also checks its keys and values at
  once, so a bad one is refused before it lands in ``config``).  ``render_mode`` is fixed when the env is made
  (Gymnasium's wrappers read it then): changing it raises ``ConfigError``.
- **Observation** (``core.gym_observations``): ``"absolute"`` (the default) is what the planners see, the physical
  state (SPEC §6: the behaviour parameters are hidden), a ``float32`` Box of shape ``(N_max + 1, 5)``: one row per
  slot (slot 0 the ego at ``x = 50``), columns ``x, y, v, ydot, present``, an empty slot all zeros.
  ``"kinematics"`` is highway-env's Kinematics convention: ``presence, x, y, vx, vy``, ego-relative, rows sorted by
  distance to the ego, scaled and clipped into a Box whose bounds are true.  The observation as a
  ``core.state.State`` (theta NaN, with car ids, distance and time: what ``core``'s planners and filters take) is
  ``core_observation(info)``, rebuilt from the plain arrays in ``info["core"]``, whichever the observation type.
  highway-env's ``{"type": "Kinematics"}`` form is accepted too (``core.gym_observations.observation_kind``).
- **Action**: ``Discrete(10)``, SPEC §5's nine ``(acc, ydot)`` pairs then the brake.  ``action_masks()`` (the
  sb3-contrib ``MaskablePPO`` convention) and ``info["action_mask"]`` give the legal ones (SPEC §5 pruning).  Every
  action of the space is accepted (issue 18 D1): with ``illegal_action="nearest"`` (the default) an illegal action
  becomes the legal action nearest to it and never bolder (``nearest_legal``: the same lateral part with the largest
  legal acceleration not above the asked one; else, as highway-env does with an unavailable lane change, keeping
  the lane (lateral part 0) with the largest legal acceleration not above the asked one; else the brake, which is
  always legal).  ``illegal_action="brake"`` substitutes the brake, ``illegal_action="raise"`` raises
  ``ValueError`` naming the legal ones.  ``info["illegal_action"]`` is True when the asked action was substituted,
  ``info["requested_action"]`` is the one asked and ``info["action"]`` the one applied.
- **Reward, termination**: SPEC §5's, unchanged: ``+1`` on entering the target lane, ``-λ`` on a transition with a
  hard brake or a too-slow car; ``terminated`` for ``lane``, ``distance``, ``brake``, ``speed``; ``truncated`` for
  the step cap (``steps``).  ``info`` carries ``terminal`` (the reason, ``""`` while running), ``hard_brakes`` and
  ``unsafe`` of the transition, ``min_speed``, ``distance``, ``time``, ``steps``, ``seed`` (the episode's) and
  ``action`` (the one applied); the reset info adds ``settings`` (the world's ``ModelSettings``).
- **Seeds**: ``reset(seed=k)`` builds episode k exactly as ``lanechange episode --seed k`` and ``lanechange
  simulate`` do (``core.rng.EpisodeStreams``: the scene stream builds the initial scene, the world stream drives
  every step, one fixed draw count per step whatever the action), so an agent meets the same scenes and world
  noise as every planner (common random numbers).  ``reset()`` without a seed draws one from ``np_random``.
- **Copies** (issue 18 item 3): ``copy.deepcopy`` and pickle give an env whose future equals the original's on the
  same actions (its world's random views are re-bound, ``LaneChangeModel.__setstate__``), so a tree search may copy
  the env as it copies highway-env's.
- **Oracle baselines**: ``info_hidden=True`` adds ``info["theta"]`` (the ``(N_max + 1, 8)`` behaviour matrix, 0 in
  empty slots); ``core_true_state(info)`` is the full state.
- ``render_mode="rgb_array"`` draws the scene top-down (``core.topdown``: ego green, others blue to red);
  ``render_mode="human"`` shows the same frames in a window (``core.gym_window``, pygame-ce: the optional extra
  ``lanechange[human]``; without it the env refuses the mode in one line naming the extra).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lanechange import ENV_ID  # noqa: F401  (re-exported: the package registers it, lanechange/__init__.py)
from lanechange.core import params as P
from lanechange.core.bounds import ENV_BOUNDS, ConfigError, check_value, short_repr
from lanechange.core.gym_observations import observation_kind, observation_space, observe
from lanechange.core.model import LaneChangeModel
from lanechange.core.rng import EpisodeStreams
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State
from lanechange.core.topdown import render_rgb
from lanechange.core.warmup import SIMULATOR, WARM_RHOS, WARM_STEPS, ensure

HUMAN_EXTRA = "human"
"""The optional extra that brings the human-mode window's library (pyproject.toml, lanechange.extras)."""


def require_window() -> None:
    """ConfigError in one line naming the extra to install when pygame (pygame-ce) is missing."""
    from lanechange.extras import missing

    if missing(HUMAN_EXTRA):
        raise ConfigError(
            "render_mode",
            f"'human' needs pygame-ce: pip install 'lanechange[{HUMAN_EXTRA}]' (or use render_mode='rgb_array')",
        )


TERMINATED = ("lane", "distance", "brake", "speed")  # SPEC §5 terminal reasons that end the MDP
TRUNCATED = ("steps",)  # the step cap: a time limit, not a state of the task
ILLEGAL_ACTIONS = ("nearest", "brake", "raise")
RENDER_MODES = ("rgb_array", "human")
FIXED_AT_MAKE = ("render_mode",)
"""Arguments a reconfiguration may not change (Gymnasium's wrappers read the render mode when the env is made)."""
FIRST_USE = (SIMULATOR,)
"""The warm-up groups the env needs (core.warmup: the world, the observation, reset / step / render)."""
SEED_BOUND = 2**31  # reset() without a seed draws the episode seed below this from np_random
DEFAULTS: dict[str, Any] = {
    "lam": 1.0,
    "rho": 0.75,
    "expansion": 1.0,
    "terminate_unsafe": False,
    "render_mode": None,
    "illegal_action": "nearest",
    "info_hidden": False,
    "observation": "absolute",
    "lc_follow_acc": None,
}
"""Every env argument with its default; ``config`` takes the same keys (see the module docstring)."""


def _substitutes(action: int) -> tuple[int, ...]:
    """The actions `nearest_legal` tries for `action`, best first: the asked lateral part, then keeping the lane,
    each from the asked acceleration down; the brake last (always legal, SPEC §5)."""
    acc = P.ACTION_ACC[action]
    lats = dict.fromkeys((int(P.ACTION_LAT[action]), int(P.ACTION_LAT[P.COAST_KEEP])))
    order: list[int] = []
    for lat in lats:
        same = [b for b in range(P.BRAKE) if P.ACTION_LAT[b] == lat and P.ACTION_ACC[b] <= acc]
        order += sorted(same, key=lambda b: -P.ACTION_ACC[b])
    return (*order, P.BRAKE)


SUBSTITUTES = tuple(_substitutes(a) for a in range(P.BRAKE)) + ((P.BRAKE,),)
"""SUBSTITUTES[a]: the candidates for action a in nearest_legal's order of preference."""


def nearest_legal(action: int, mask: np.ndarray) -> int:
    """The legal action nearest to `action` and never bolder (`action` itself when legal): the same lateral part
    with the largest legal acceleration not above the asked one, else keeping the lane with the largest legal
    acceleration not above the asked one, else the brake (issue 18 D1)."""
    return next(b for b in SUBSTITUTES[action] if mask[b])


def resolve_config(config: Mapping[str, Any] | None, given: dict[str, Any]) -> dict[str, Any]:
    """DEFAULTS overlaid with `config` and the keyword arguments `given` (None: not given), every value checked.

    A key in both must have the same value; an unknown key or a bad value raises ConfigError naming it."""
    config = _check_keys(config)
    out = dict(DEFAULTS)
    for key in DEFAULTS:
        arg, conf = given.get(key), config.get(key)
        if arg is not None and key in config and conf != arg:
            raise ConfigError(key, f"given both as an argument ({short_repr(arg)}) and in config ({short_repr(conf)})")
        value = arg if arg is not None else config.get(key, DEFAULTS[key])
        out[key] = _check_argument(key, value)
    return out


def _check_keys(config: Mapping[str, Any] | None) -> Mapping[str, Any]:
    """`config` (None: empty) when it is a dict of known env arguments; else ConfigError naming the key."""
    if config is None:
        return {}
    if not isinstance(config, Mapping):
        raise ConfigError("config", f"must be a dict of env arguments, got {short_repr(config)}")
    for key in config:
        if key not in DEFAULTS:
            raise ConfigError(str(key), f"unknown env argument; choose from {', '.join(DEFAULTS)}")
    return config


def _check_argument(key: str, value: Any) -> Any:
    """One env argument checked (the numbers by core.bounds); the value the env keeps."""
    if key in ("lam", "rho", "expansion"):
        return check_value(key, value)
    if key == "lc_follow_acc":
        return None if value is None else check_value(key, value, ENV_BOUNDS)
    if key in ("terminate_unsafe", "info_hidden"):
        if not isinstance(value, bool | np.bool_):
            raise ConfigError(key, f"must be True or False, got {short_repr(value)}")
        return bool(value)
    if key == "observation":
        observation_kind(value, ModelSettings().capacity)
        return value  # as given (highway-env's dict form stays a dict in config); the env keeps its kind
    choices = {"render_mode": (None, *RENDER_MODES), "illegal_action": ILLEGAL_ACTIONS}
    if value not in choices[key]:
        raise ConfigError(key, f"must be one of {', '.join(map(repr, choices[key]))}, got {short_repr(value)}")
    if key == "render_mode" and value == "human":
        require_window()
    return value


class FreewayEnv(gym.Env[np.ndarray, np.int64]):
    """SPEC §1–5's world behind the Gymnasium API (see the module docstring for the spaces and `info`)."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 1.0 / ModelSettings().dt}

    def __init__(
        self,
        config: Mapping[str, Any] | None = None,
        *,
        lam: float | None = None,
        rho: float | None = None,
        expansion: float | None = None,
        terminate_unsafe: bool | None = None,
        render_mode: str | None = None,
        illegal_action: str | None = None,
        info_hidden: bool | None = None,
        observation: str | None = None,
        lc_follow_acc: float | None = None,
    ) -> None:
        """Arguments as DEFAULTS lists them (None: the default, or config's value). `lc_follow_acc` overrides SPEC
        §5's lane-change follower threshold (3.0): the Assume-normal planner's world prunes with its own 2.1 (SPEC
        §7, core.gym_policies); leave it None otherwise."""
        given = {
            "lam": lam,
            "rho": rho,
            "expansion": expansion,
            "terminate_unsafe": terminate_unsafe,
            "render_mode": render_mode,
            "illegal_action": illegal_action,
            "info_hidden": info_hidden,
            "observation": observation,
            "lc_follow_acc": lc_follow_acc,
        }
        self.config = resolve_config(config, given)
        self.render_mode = self.config["render_mode"]
        self.action_space = spaces.Discrete(P.N_ACTIONS)
        self.state: State | None = None
        self.seed_used: int | None = None
        self._streams: EpisodeStreams | None = None
        self._mask = np.zeros(P.N_ACTIONS, dtype=np.bool_)
        self._done = False
        self._window: Any = None
        self._apply(copy.deepcopy(self.config))

    def _apply(self, cfg: dict[str, Any]) -> None:
        """Build the world, the spaces and the flags from a checked config (`resolve_config`'s)."""
        settings = ModelSettings(lam=cfg["lam"], rho=cfg["rho"], expansion=cfg["expansion"])
        settings = settings.with_(terminate_unsafe=cfg["terminate_unsafe"])
        if cfg["lc_follow_acc"] is not None:
            settings = settings.with_(lc_follow_acc=cfg["lc_follow_acc"])
        self.world = LaneChangeModel(settings)
        self.illegal_action = cfg["illegal_action"]
        self.info_hidden = cfg["info_hidden"]
        self.observation = observation_kind(cfg["observation"], settings.capacity)
        self.observation_space = observation_space(self.observation, settings)
        self._applied = cfg

    def configure(self, config: Mapping[str, Any]) -> None:
        """Update ``config`` with `config`'s keys (highway-env's ``configure``); applied at the next ``reset()``.

        Each key and value is checked now (ConfigError naming it; ``config`` is left as it was), and again, with
        every other edit of ``config``, at the next reset."""
        for key, value in _check_keys(config).items():
            _check_argument(key, value)
            self._check_fixed(key, value)
        self.config.update(config)

    def _check_fixed(self, key: str, value: Any) -> None:
        if key in FIXED_AT_MAKE and value != self._applied[key]:
            raise ConfigError(
                key,
                f"is fixed when the env is made (gymnasium.make(..., {key}={short_repr(value)})); "
                f"this env's is {short_repr(self._applied[key])}",
            )

    def _reconfigure(self) -> None:
        """Apply the edits of ``config`` since the last reset (checked as at construction)."""
        if self.config == self._applied:
            return
        cfg = resolve_config(self.config, {})
        for key in FIXED_AT_MAKE:
            self._check_fixed(key, cfg[key])
        self.config.update(cfg)  # in place: a reference to the dict stays the env's config
        self._apply(copy.deepcopy(cfg))

    @property
    def settings(self) -> ModelSettings:
        """The world's settings (SPEC §1–5)."""
        return self.world.settings

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start episode `seed` (the same scene and world noise as `lanechange episode --seed seed`)."""
        if seed is not None:
            seed = int(check_value("seed", seed))
        self._reconfigure()
        ensure(FIRST_USE, "the env's first reset()", warm_group)  # one line and a progress bar when the cache is cold
        super().reset(seed=seed)
        episode_seed = seed if seed is not None else int(self.np_random.integers(SEED_BOUND))
        self.seed_used = episode_seed
        self._streams = EpisodeStreams.from_seed(episode_seed)
        self.state = self.world.initial_state(self._streams.scene)
        self._done = False
        self._mask = self.world.actions(self.state)[0]
        info = self._info(-1, -1, 0.0, 0, False, "")
        info["settings"] = self.settings
        if self.render_mode == "human":
            self.render()
        return self._observe(), info

    def step(self, action: int | np.integer) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply `action`, an illegal one substituted as `illegal_action` says (module docstring), and step the
        world once."""
        if self.state is None or self._streams is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode is over; call reset()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in [0, {P.N_ACTIONS}), got {short_repr(action)}")
        asked = int(action)
        a = asked
        if not self._mask[a]:
            if self.illegal_action == "raise":
                legal = ", ".join(f"{k} {P.ACTION_NAMES[k]}" for k in np.flatnonzero(self._mask))
                raise ValueError(
                    f"action {a} ({P.ACTION_NAMES[a]}) is not legal in this state (SPEC §5 pruning); legal: {legal} "
                    "(env.action_masks(), info['action_mask']; or make the env with illegal_action='nearest')"
                )
            a = P.BRAKE if self.illegal_action == "brake" else nearest_legal(a, self._mask)
        res = self.world.step(self.state, a, self._streams.world)
        self.state = res.state
        self._done = bool(res.terminal)
        self._mask = self.world.actions(self.state)[0]
        info = self._info(asked, a, res.min_speed, res.hard_brakes, res.unsafe, res.terminal)
        terminated = res.terminal in TERMINATED
        truncated = res.terminal in TRUNCATED
        if self.render_mode == "human":
            self.render()
        return self._observe(), float(res.reward), terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """The legal actions now (SPEC §5 pruning), a bool array of 10; the brake (9) is always legal."""
        if self.state is None:
            raise RuntimeError("action_masks(): there is no state before the first reset(); call reset() first")
        return self._mask.copy()

    def render(self) -> np.ndarray | None:
        """The scene top-down as an RGB array (render_mode="rgb_array"); shown in the window (render_mode="human",
        which step() and reset() call, as Gymnasium's human mode does), returning None; else None."""
        if self.render_mode is None or self.state is None:
            return None
        frame = render_rgb(self.state, self.settings)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            from lanechange.core.gym_window import Window

            self._window = Window(frame.shape, self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def __getstate__(self) -> dict[str, Any]:
        """The env's state for copies and pickles, without the human-mode window (a copy opens its own)."""
        return {**self.__dict__, "_window": None}

    def close(self) -> None:
        """Close the human-mode window, if one is open."""
        if self._window is not None:
            self._window.close()
            self._window = None
        super().close()

    def _observe(self) -> np.ndarray:
        assert self.state is not None
        return observe(self.observation, self.state, self.settings)

    def _info(
        self, requested: int, action: int, min_speed: float, hard_brakes: int, unsafe: bool, terminal: str
    ) -> dict[str, Any]:
        assert self.state is not None
        s = self.state
        info: dict[str, Any] = {
            "action_mask": self._mask.copy(),
            "action": int(action),  # applied on the transition that led here (-1 after reset)
            "requested_action": int(requested),  # the one step() was given (-1 after reset)
            "illegal_action": requested != action,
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


def warm_env() -> None:
    """The simulator warm-up group (core.warmup): the world's step under the heuristic policy (core.actions.
    heuristic_action, what an Episode of the heuristic runs) at each of WARM_RHOS, the observations, and the env's
    reset, step and render."""
    for rho in WARM_RHOS:
        env = FreewayEnv(rho=rho, render_mode="rgb_array", observation="kinematics")
        env.reset(seed=0)
        for _ in range(WARM_STEPS):
            env.step(env.world.heuristic(env.state))  # type: ignore[arg-type]  (reset made the state)
        env.render()
        env.close()
    env = FreewayEnv()
    obs, info = env.reset(seed=0)
    env.step(int(np.flatnonzero(info["action_mask"])[0]))


def warm_group(name: str) -> None:
    """core.warmup's work for the env: the simulator group (the only one it needs)."""
    if name != SIMULATOR:
        raise ValueError(f"the env warms the {SIMULATOR} group only, not {name!r}")
    warm_env()
