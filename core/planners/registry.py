"""Planners selectable by name."""

from __future__ import annotations

import time

import numpy as np

from core.model import LaneChangeModel
from core.planners.base import Decision, Planner, PlannerSettings
from core.state import State

PLANNER_DESCRIPTIONS = {
    "heuristic": "No search: the heuristic rollout policy of SPEC §7.",
}
PLANNER_NAMES = tuple(PLANNER_DESCRIPTIONS)


class HeuristicPlanner:
    """The rollout policy used as an ego policy on its own."""

    name = "heuristic"
    belief_kind = None

    def __init__(self, model: LaneChangeModel, settings: PlannerSettings) -> None:
        self.model = model

    def plan(self, obs: State, belief: object, rng: np.random.Generator) -> Decision:
        t0 = time.perf_counter()
        a = self.model.heuristic(obs)
        return Decision(action=a, plan_ms=(time.perf_counter() - t0) * 1e3, iterations=0)


def make_planner(name: str, model: LaneChangeModel, settings: PlannerSettings) -> Planner:
    """Build the planner `name` for the planning model."""
    if name == "heuristic":
        return HeuristicPlanner(model, settings)
    raise ValueError(f"unknown planner {name!r}; choose from {', '.join(PLANNER_NAMES)}")
