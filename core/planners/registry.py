"""Planners selectable by name."""

from __future__ import annotations

import time

import numpy as np

from core import params as P
from core.model import LaneChangeModel
from core.planners.base import Decision, Planner, PlannerSettings
from core.settings import LC_FOLLOW_FACTOR, ModelSettings
from core.state import State

PLANNER_DESCRIPTIONS = {
    "omniscient": "Upper bound: MCTS-DPW on the true state with every driver's true parameters known.",
    "assume-normal": (
        "Overconfident baseline: MCTS-DPW with every driver assumed to be the original code's normal driver "
        "(politeness 0.6), pruning lane changes for that single driver."
    ),
    "naive-mdp": (
        "Conservative baseline: MCTS-DPW on physical states, behaviours redrawn from the prior every step; its "
        "planning model has no terminal states (the original's OutcomeMDP)."
    ),
    "naive-mdp-terminal": (
        "The Naive MDP whose planning model stops at terminal states like the other planners' (not the paper's)."
    ),
    "mean-state-mdp": "MCTS-DPW on the state built from each car's mean aggressiveness (aggressiveness filter).",
    "qmdp": "MCTS-DPW where each iteration starts from a full state sampled from the particle-filter belief.",
    "pomcpow": "POMCPOW: belief-space tree with observation widening and per-car weighted behaviour particles.",
    "heuristic": "No search: the heuristic rollout policy of SPEC §7.",
}
PLANNER_NAMES = tuple(PLANNER_DESCRIPTIONS)
NAIVE_PLANNERS = ("naive-mdp", "naive-mdp-terminal")


def planning_settings(name: str, settings: ModelSettings) -> ModelSettings:
    """The model settings planner `name` searches with, given the episode's planning settings (SPEC §7).

    The Naive MDP plans without terminal states (the original's OutcomeMDP defines none); Assume normal prunes
    lane-change starts for its single driver, 1.5 x a = 2.1 instead of 3.0 (the original's SingleBehaviorSolver).
    The episode's world checks the planner's action with the same pruning (core.episode).
    """
    if name == "naive-mdp":
        return settings.with_(terminal_states=False)
    if name == "assume-normal":
        return settings.with_(lc_follow_acc=LC_FOLLOW_FACTOR * float(P.ASSUMED_NORMAL[P.A_MAX]))
    return settings


class HeuristicPlanner:
    """The rollout policy used as an ego policy on its own."""

    name = "heuristic"
    belief_kind = None
    needs_true_state = False

    def __init__(self, model: LaneChangeModel) -> None:
        self.model = model

    def plan(self, obs: State, belief: object, rng: np.random.Generator) -> Decision:
        t0 = time.perf_counter()
        a = self.model.heuristic(obs)
        return Decision(action=a, plan_ms=(time.perf_counter() - t0) * 1e3, iterations=0)


def make_planner(name: str, model: LaneChangeModel, settings: PlannerSettings) -> Planner:
    """Build the planner `name` for the planning model."""
    if name == "heuristic":
        return HeuristicPlanner(model)
    if name == "pomcpow":
        from core.planners.pomcpow import POMCPOWPlanner

        return POMCPOWPlanner(model, settings)
    if name in PLANNER_DESCRIPTIONS:
        from core.planners.mdp import DPWPlanner

        return DPWPlanner(name, model, settings)
    raise ValueError(f"unknown planner {name!r}; choose from {', '.join(PLANNER_NAMES)}")
