"""Policies for the Gymnasium environment: the paper's planners as ``obs, info -> action`` callables, and the loop
that runs any such callable through one episode into SPEC §8's per-episode record.

A policy is any callable ``policy(obs, info) -> action`` (obs and info as ``core.gym_env`` documents them).  It may
also carry ``env_kwargs`` (a dict of extra ``FreewayEnv`` arguments it needs, e.g. ``info_hidden=True``) and
``last_decision`` (a ``core.planners.Decision`` whose ``plan_ms`` and ``iterations`` go into the record).

``PlannerPolicy(name)`` wraps ``core``'s planners: at each episode start (``info["steps"] == 0``) it builds the
planner and, where it has one, the belief from the episode's own filter and planner streams
(``core.rng.EpisodeStreams``, seeded by ``info["seed"]``), and updates the belief after every step with the action
the env applied; so through the env it takes exactly the decisions ``Episode`` takes for the same seed.  The module
attributes ``heuristic``, ``omniscient``, ``assume_normal``, ``naive_mdp``, ``mean_state_mdp``, ``qmdp``,
``pomcpow`` are such policies at the SPEC §7 budget (each keeps its episode's planner and belief, so drive one env
at a time with it, or make another with ``PlannerPolicy(name)``); ``random_legal`` picks uniformly among the legal
actions.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from lanechange.core.filters import Belief, make_belief
from lanechange.core.gym_env import ENV_ID, FreewayEnv, core_observation, core_true_state
from lanechange.core.model import LaneChangeModel
from lanechange.core.planners import Decision, PlannerSettings, make_planner
from lanechange.core.planners.registry import PLANNER_NAMES, planning_settings, variant
from lanechange.core.record import make_record
from lanechange.core.rng import EpisodeStreams
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State

Policy = Callable[[np.ndarray, dict[str, Any]], int]


class PlannerPolicy:
    """One of core's planners (SPEC §7) as a Gymnasium policy, with its belief (SPEC §6) where it has one."""

    def __init__(
        self,
        planner: str,
        iterations: int = 1000,
        depth: int = 40,
        plan_rho: float | None = None,
        plan_expansion: float = 1.0,
    ) -> None:
        if planner not in PLANNER_NAMES:
            raise ValueError(f"unknown planner {planner!r}; choose from {', '.join(PLANNER_NAMES)}")
        self.planner_name = planner
        self.settings = PlannerSettings(iterations=iterations, depth=depth, collect_tree=False)
        self.plan_rho = plan_rho
        self.plan_expansion = plan_expansion
        self.last_decision: Decision | None = None
        self._planner: Any = None
        self._model: LaneChangeModel | None = None
        self._belief: Belief | None = None
        self._streams: EpisodeStreams | None = None
        self._prev: State | None = None

    def __repr__(self) -> str:
        s = self.settings
        return f"PlannerPolicy({self.planner_name!r}, iterations={s.iterations}, depth={s.depth})"

    def with_budget(self, iterations: int, depth: int) -> PlannerPolicy:
        """A fresh copy with another search budget (SPEC §7: iterations per decision, depth)."""
        return PlannerPolicy(self.planner_name, iterations, depth, self.plan_rho, self.plan_expansion)

    def plan_model_settings(self, world: ModelSettings) -> ModelSettings:
        """The settings the planner searches with for a world (Episode's: ρ_plan, f_plan = 1, SPEC §7)."""
        rho = world.rho if self.plan_rho is None else self.plan_rho
        base = ModelSettings(
            lam=world.lam, rho=rho, expansion=self.plan_expansion, terminate_unsafe=world.terminate_unsafe
        )
        return planning_settings(self.planner_name, base)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """What the env must provide: the true parameters (a planner whose table row sees the true state, i.e.
        Omniscient), Assume normal's own pruning (SPEC §7)."""
        out: dict[str, Any] = {}
        if variant(self.planner_name).needs_true_state:
            out["info_hidden"] = True
        lc = self.plan_model_settings(ModelSettings()).lc_follow_acc
        if lc != ModelSettings().lc_follow_acc:
            out["lc_follow_acc"] = lc
        return out

    def _start(self, info: dict[str, Any], obs: State) -> None:
        self._model = LaneChangeModel(self.plan_model_settings(info["settings"]))
        self._streams = EpisodeStreams.from_seed(int(info["seed"]))
        self._planner = make_planner(self.planner_name, self._model, self.settings)
        kind = self._planner.belief_kind
        self._belief = None
        if kind is not None:
            self._belief = make_belief(kind, self._model.settings, obs, self._streams.filter)

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """Plan on the observation (and the belief), as core.episode.Episode.step does."""
        state = core_observation(info)
        if info["steps"] == 0 or self._model is None:
            self._start(info, state)
        elif self._belief is not None and self._prev is not None:
            self._belief.update(self._prev, int(info["action"]), state, self._streams.filter)
        view = core_true_state(info) if self._planner.needs_true_state else state
        decision = self._planner.plan(view, self._belief, self._streams.planner)  # type: ignore[union-attr]
        self.last_decision = decision
        self._prev = state
        return int(decision.action)


def random_legal(obs: np.ndarray, info: dict[str, Any]) -> int:
    """A uniformly random legal action, from a generator seeded by the episode seed and step (reproducible)."""
    rng = np.random.default_rng([int(info["seed"]), int(info["steps"])])
    return int(rng.choice(np.flatnonzero(info["action_mask"])))


heuristic = PlannerPolicy("heuristic")
omniscient = PlannerPolicy("omniscient")
assume_normal = PlannerPolicy("assume-normal")
naive_mdp = PlannerPolicy("naive-mdp")
mean_state_mdp = PlannerPolicy("mean-state-mdp")
qmdp = PlannerPolicy("qmdp")
pomcpow = PlannerPolicy("pomcpow")


def make_env(policy: Any, **env_kwargs: Any) -> FreewayEnv:
    """``gymnasium.make(ENV_ID)`` with the cell's arguments plus what the policy needs (its ``env_kwargs``)."""
    kwargs = {**env_kwargs, **getattr(policy, "env_kwargs", {})}
    return gym.make(ENV_ID, disable_env_checker=True, **kwargs).unwrapped  # type: ignore[return-value]


def run_policy_episode(
    policy: Policy, seed: int, label: str, depth: int = 0, plan_rho: float | None = None, **env_kwargs: Any
) -> dict[str, Any]:
    """Run `policy` through episode `seed` of the env and return SPEC §8's per-episode record (Episode.record()'s
    fields; `label` is its planner name, `plan_ms` the policy's own time per call unless it reports a decision)."""
    env = make_env(policy, **env_kwargs)
    obs, info = env.reset(seed=seed)
    hard_brakes, unsafe, min_speed, steps = 0, False, float(info["min_speed"]), 0
    plan_ms: list[float] = []
    iterations: list[int] = []
    terminal = ""
    while not terminal:
        t0 = time.perf_counter()
        action = policy(obs, info)
        elapsed_ms = (time.perf_counter() - t0) * 1e3
        decision = getattr(policy, "last_decision", None)
        plan_ms.append(decision.plan_ms if decision is not None else elapsed_ms)
        iterations.append(decision.iterations if decision is not None else 0)
        obs, _, _, _, info = env.step(action)
        steps += 1
        hard_brakes += info["hard_brakes"]
        unsafe = unsafe or info["unsafe"]
        min_speed = min(min_speed, info["min_speed"])
        terminal = info["terminal"]
    s = env.settings
    pm = np.array(plan_ms)
    return make_record(
        {
            "planner": label,
            "lam": s.lam,
            "rho": s.rho,
            "plan_rho": s.rho if plan_rho is None else plan_rho,
            "expansion": s.expansion,
            "plan_expansion": getattr(policy, "plan_expansion", 1.0),  # what a PlannerPolicy plans with
            "seed": int(seed),
            "terminal": terminal,
            "success": terminal == "lane",
            "steps": steps,
            "distance": float(info["distance"]),
            "hard_brakes": int(hard_brakes),
            "unsafe": bool(unsafe),
            "min_speed": float(min_speed),
            "mean_plan_ms": float(pm.mean()),
            "max_plan_ms": float(pm.max()),
            "iterations": int(np.mean(iterations)),
            "depth": int(depth),
        }
    )
