"""The vocabulary of the planner table (SPEC §7): the search a planner runs, the belief it keeps, how its root
state is made, its planning behaviour model, and `PlannerVariant`, one table row.

The table itself (`VARIANTS`) and `make_planner` are in core.planners.registry; the searches (core.planners.mdp,
core.planners.pomcpow) take their row's type from here, below the registry, so the registry may import them
without an import circle (issue 30 item 7).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from lanechange.core import params as P
from lanechange.core.filters.belief import AGGRESSIVENESS, JOINT, BeliefKind
from lanechange.core.settings import LC_FOLLOW_FACTOR, ModelSettings


class Search(Enum):
    """The search a planner runs."""

    DPW = "dpw"  # MCTS with double progressive widening on fully observable states (core.planners.dpw)
    POMCPOW = "pomcpow"  # belief-space tree with observation widening (core.planners.pomcpow_kernel)
    NONE = "none"  # the heuristic policy, no search


class BeliefRule(Enum):
    """Which filter (SPEC §6) a planner keeps."""

    NONE = "none"
    AGGRESSIVENESS = "aggressiveness"
    BY_RHO = "by-rho"  # the aggressiveness filter when the planning ρ is 1 (one common u), else the joint filter

    def kind(self, settings: ModelSettings) -> BeliefKind | None:
        if self is BeliefRule.NONE:
            return None
        if self is BeliefRule.AGGRESSIVENESS:
            return AGGRESSIVENESS
        return AGGRESSIVENESS if settings.rho >= 1.0 else JOINT


class Root(Enum):
    """How a DPW planner makes the behaviours of the other cars at its root."""

    TRUTH = "truth"  # the true behaviours (the planner sees the true state)
    ASSUMED_NORMAL = "assumed-normal"  # every car the original's normal driver
    BELIEF_MEAN = "belief-mean"  # each car's posterior mean aggressiveness
    PRIOR_DRAW = "prior-draw"  # one draw per car from the box of Θ
    BELIEF_DRAW = "belief-draw"  # a prior draw, replaced at every iteration by a draw from the belief (QMDP)
    OBSERVATION = "observation"  # no planning state (POMCPOW plans on the belief, the heuristic on the observation)


@dataclass(frozen=True)
class BehaviourModel:
    """The planning behaviour model: how the other cars behave in the planner's simulations (SPEC §7)."""

    redraw: bool = False  # every car's behaviour drawn afresh from Θ before each simulated step (OutcomeMDP)
    terminal_states: bool = True  # False: the planning model never terminates (the original's OutcomeMDP)
    single_driver: bool = False  # every car, entering ones too, is P.ASSUMED_NORMAL (SingleBehaviorSolver)


@dataclass(frozen=True)
class PlannerVariant:
    """One row of the planner table."""

    name: str
    label: str  # display name: the paper's for its six planners (plots, reports, the paper's reference series)
    description: str
    search: Search
    belief: BeliefRule
    needs_true_state: bool
    root: Root
    model: BehaviourModel

    def planning_settings(self, settings: ModelSettings) -> ModelSettings:
        """The model settings this planner searches with, given the episode's planning settings (SPEC §7).

        The Naive MDP plans without terminal states (the original's OutcomeMDP defines none); Assume normal prunes
        lane-change starts for its single driver, 1.5 x a = 2.1 instead of 3.0 (the original's
        SingleBehaviorSolver).  The episode's world checks the planner's action with the same pruning
        (core.episode).
        """
        if not self.model.terminal_states:
            settings = settings.with_(terminal_states=False)
        if self.model.single_driver:
            settings = settings.with_(lc_follow_acc=LC_FOLLOW_FACTOR * float(P.ASSUMED_NORMAL[P.A_MAX]))
        return settings

    def planning_vector(self, settings: ModelSettings) -> np.ndarray:
        """The kernels' settings vector of planning_settings; a single-driver model's Θ is that one driver."""
        pv = self.planning_settings(settings).vector()
        if self.model.single_driver:
            pv[P.P_TH_LO : P.P_TH_LO + P.N_THETA] = P.ASSUMED_NORMAL
            pv[P.P_TH_HI : P.P_TH_HI + P.N_THETA] = P.ASSUMED_NORMAL
        return pv
