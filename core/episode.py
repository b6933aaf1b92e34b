"""Closed-loop episodes (SPEC §8): world step -> observation -> belief update -> plan -> act."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from lanechange.core import params as P
from lanechange.core.bounds import UNVISITED_INF, check_episode, check_unvisited
from lanechange.core.filters import Belief, make_belief
from lanechange.core.model import LaneChangeModel, StepResult
from lanechange.core.planners import Decision, PlannerSettings, make_planner
from lanechange.core.planners.registry import planning_settings
from lanechange.core.record import make_record
from lanechange.core.rng import EpisodeStreams
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State
from lanechange.core.warmup import (
    SIMULATOR,
    WARM_DEPTH,
    WARM_ITERATIONS,
    WARM_RHOS,
    WARM_STEPS,
    ensure,
    group_names,
    groups_for,
)


@dataclass(frozen=True)
class EpisodeConfig:
    """One episode: planner, λ, world ρ and expansion, planning ρ and expansion, seed and search budget."""

    planner: str = "heuristic"
    lam: float = 1.0
    rho: float = 0.0
    plan_rho: float | None = None  # None: plan with the world's ρ
    expansion: float = 1.0
    plan_expansion: float = 1.0
    terminate_unsafe: bool = False
    seed: int = 0
    iterations: int = 1000
    depth: int = 40
    collect_tree: bool = False
    collect_rollouts: bool = False
    unvisited: str = UNVISITED_INF  # UCB of an unvisited action (core.bounds.UNVISITED_RULES)

    def __post_init__(self) -> None:
        """Refuse values outside the one range definition (core.bounds; ConfigError naming the field)."""
        check_episode(asdict(self))
        check_unvisited(self.unvisited)

    def world_settings(self) -> ModelSettings:
        return ModelSettings(
            lam=self.lam, rho=self.rho, expansion=self.expansion, terminate_unsafe=self.terminate_unsafe
        )

    def plan_settings(self) -> ModelSettings:
        rho = self.rho if self.plan_rho is None else self.plan_rho
        return ModelSettings(
            lam=self.lam, rho=rho, expansion=self.plan_expansion, terminate_unsafe=self.terminate_unsafe
        )

    def planner_settings(self) -> PlannerSettings:
        return PlannerSettings(
            iterations=self.iterations,
            depth=self.depth,
            collect_tree=self.collect_tree,
            collect_rollouts=self.collect_rollouts,
            unvisited=self.unvisited,
        )


@dataclass
class StepRecord:
    """What one closed-loop step did."""

    step: int
    action: int
    reward: float
    terminal: str
    hard_brakes: int
    unsafe: bool
    plan_ms: float

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["action_name"] = P.ACTION_NAMES[self.action]
        return d


class Episode:
    """A seeded closed loop that can be stepped by the service or run to the end."""

    def __init__(self, config: EpisodeConfig) -> None:
        ensure(groups_for(config.planner), f"the first {config.planner} episode", warm_group)  # a line, a bar if cold
        self.config = config
        self.plan_model = LaneChangeModel(planning_settings(config.planner, config.plan_settings()))
        # The world executes the planner's action under the planner's own pruning, as the original's world does
        # not re-check it (Assume normal, SPEC §7); the humans' crash-free cap keeps the world crash-free.
        self.world = LaneChangeModel(
            config.world_settings().with_(lc_follow_acc=self.plan_model.settings.lc_follow_acc)
        )
        self.streams = EpisodeStreams.from_seed(config.seed)
        self.planner = make_planner(config.planner, self.plan_model, config.planner_settings())
        self.state: State = self.world.initial_state(self.streams.scene)
        self.belief: Belief | None = None
        if self.planner.belief_kind is not None:
            self.belief = make_belief(
                self.planner.belief_kind, self.plan_model.settings, self.state, self.streams.filter
            )
        self.last_decision: Decision | None = None
        self.terminal = ""
        self.steps = 0
        self.hard_brakes = 0
        self.unsafe = False
        self.min_speed = float(self.state.v[self.state.present].min())
        self.plan_ms: list[float] = []
        self.iterations: list[int] = []
        self.history: list[StepRecord] = []

    @property
    def done(self) -> bool:
        return bool(self.terminal)

    def step(self) -> StepRecord:
        """Plan on the observation and the belief, act in the world, update the belief."""
        if self.done:
            raise RuntimeError("episode is over")
        prev = self.state
        obs = prev.observation()
        view = prev if self.planner.needs_true_state else obs
        decision = self.planner.plan(view, self.belief, self.streams.planner)
        self.last_decision = decision
        res: StepResult = self.world.step(prev, decision.action, self.streams.world)
        self.state = res.state
        if self.belief is not None and not res.terminal:
            self.belief.update(obs, decision.action, res.state.observation(), self.streams.filter)
        self.steps += 1
        self.hard_brakes += res.hard_brakes
        self.unsafe = self.unsafe or res.unsafe
        self.min_speed = min(self.min_speed, res.min_speed)
        self.plan_ms.append(decision.plan_ms)
        self.iterations.append(decision.iterations)
        self.terminal = res.terminal
        rec = StepRecord(
            self.steps, decision.action, res.reward, res.terminal, res.hard_brakes, res.unsafe, decision.plan_ms
        )
        self.history.append(rec)
        return rec

    def step_n(self, n: int) -> list[StepRecord]:
        """Up to n closed-loop steps (fewer when the episode ends)."""
        out = []
        for _ in range(n):
            if self.done:
                break
            out.append(self.step())
        return out

    def run(self) -> dict[str, Any]:
        while not self.done:
            self.step()
        return self.record()

    def record(self) -> dict[str, Any]:
        """The SPEC §8 per-episode record, its fields in core.record.EPISODE_RECORD's order."""
        c = self.config
        pm = np.array(self.plan_ms) if self.plan_ms else np.zeros(1)
        values = {
            "planner": c.planner,
            "lam": c.lam,
            "rho": c.rho,
            "plan_rho": c.rho if c.plan_rho is None else c.plan_rho,
            "expansion": c.expansion,
            "plan_expansion": c.plan_expansion,
            "seed": c.seed,
            "terminal": self.terminal,
            "success": self.terminal == "lane",
            "steps": self.steps,
            "distance": float(self.state.distance),
            "hard_brakes": int(self.hard_brakes),
            "unsafe": bool(self.unsafe),
            "min_speed": float(self.min_speed),
            "mean_plan_ms": float(pm.mean()),
            "max_plan_ms": float(pm.max()),
            "iterations": int(np.mean(self.iterations)) if self.iterations else 0,
            "depth": c.depth,
        }
        return make_record(values)


def run_episode(config: EpisodeConfig) -> dict[str, Any]:
    """Run one closed-loop episode to its end and return its SPEC §8 record."""
    return Episode(config).run()


def warm_planner(name: str) -> None:
    """Planner `name`'s warm-up group (core.warmup): a tiny episode at each of WARM_RHOS, keeping its tree and
    rollouts (what the service asks)."""
    for rho in WARM_RHOS:
        cfg = EpisodeConfig(
            planner=name,
            rho=rho,
            iterations=WARM_ITERATIONS,
            depth=WARM_DEPTH,
            collect_tree=True,
            collect_rollouts=True,
        )
        ep = Episode(cfg)
        for _ in range(WARM_STEPS):
            if not ep.done:
                ep.step()


def warm_fixed_policies() -> None:
    """Part of the simulator group: `lanechange simulate`'s compiled episode loop (core.rollout.run_policy_episode)
    for each of its fixed policies, one short episode each."""
    from lanechange.core.rollout import N_REC, POLICIES, run_policy_episode
    from lanechange.core.scene import initial_state

    settings = ModelSettings()
    for code in POLICIES.values():
        streams = EpisodeStreams.from_seed(0)
        state = initial_state(settings, streams.scene)
        run_policy_episode(state.data, state.meta, settings.vector(), streams.world, code, np.empty(N_REC))


def warm_group(name: str) -> None:
    """core.warmup's work for any group: the simulator's (core.gym_env.warm_env), else the planner's."""
    if name == SIMULATOR:
        from lanechange.core.gym_env import warm_env

        warm_env()
        warm_fixed_policies()
    else:
        warm_planner(name)


def groups() -> list[tuple[str, Callable[[], None]]]:
    """(name, work) of every warm-up group, simulator first (the service's warm-up, ``lanechange warmup``)."""
    return [(name, functools.partial(warm_group, name)) for name in group_names()]
