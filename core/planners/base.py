"""The planner interface and its settings (SPEC §7 defaults)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from lanechange.core import params as P
from lanechange.core.bounds import UNVISITED_INF, check_unvisited
from lanechange.core.state import State


@dataclass(frozen=True)
class PlannerSettings:
    """Search budget and exploration constants shared by every search planner (SPEC §7), and the UCB rule for
    unvisited actions (core.bounds.UNVISITED_RULES)."""

    iterations: int = 1000
    depth: int = 40
    c: float = 8.0
    k: float = 4.5
    alpha: float = 0.1
    collect_tree: bool = True
    collect_rollouts: bool = False
    unvisited: str = UNVISITED_INF

    def __post_init__(self) -> None:
        check_unvisited(self.unvisited)
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        if self.depth < 1:
            raise ValueError(f"depth must be >= 1, got {self.depth}")


@dataclass
class Decision:
    """A planner's answer: the action index plus what the views and the API inspect."""

    action: int
    plan_ms: float
    iterations: int
    q: np.ndarray = field(default_factory=lambda: np.full(P.N_ACTIONS, np.nan))  # root action values (NaN: not legal)
    n: np.ndarray = field(default_factory=lambda: np.zeros(P.N_ACTIONS, dtype=np.int64))  # root action visit counts
    tree: dict[str, Any] | None = None  # flat arrays, see core.planners.tree


class Planner(Protocol):
    """What the episode loop uses of a planner (SPEC §7): its belief kind, whether it plans on the true state, and
    `plan` on a (true or observed) state and the belief."""

    name: str
    belief_kind: str | None  # core.filters.BeliefKind the episode keeps for it, None: no belief
    needs_true_state: bool  # plan() gets the true state (behaviours included) instead of the observation

    def plan(self, obs: State, belief: Any, rng: np.random.Generator) -> Decision: ...
