"""The planners of SPEC §7 as data: one table row per planner, read by `make_planner`.

Like Multilane.jl's variants (`SingleBehaviorSolver`, `OutcomeSolver`, `QBSolver`: thin wrappers over one DPW solver),
every planner here is one of three searches (MCTS-DPW, POMCPOW, none) plus four choices: the belief it keeps, whether
it sees the true state, how its root state is made, and its planning behaviour model.  The Naive MDP is a model
variant whose transition redraws every car's behaviour (the original's `OutcomeMDP`), not a search mode.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum

import numpy as np

from lanechange.core import params as P
from lanechange.core.filters.belief import AGGRESSIVENESS, JOINT, BeliefKind
from lanechange.core.model import Model
from lanechange.core.planners.base import Decision, Planner, PlannerSettings
from lanechange.core.settings import LC_FOLLOW_FACTOR, ModelSettings
from lanechange.core.state import State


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


_WORLD = BehaviourModel()
VARIANTS: tuple[PlannerVariant, ...] = (
    PlannerVariant(
        "omniscient",
        "Omniscient",
        "Upper bound: MCTS-DPW on the true state with every driver's true parameters known.",
        Search.DPW,
        BeliefRule.NONE,
        needs_true_state=True,
        root=Root.TRUTH,
        model=_WORLD,
    ),
    PlannerVariant(
        "assume-normal",
        "Assume normal",
        "Overconfident baseline: MCTS-DPW with every driver assumed to be the original code's normal driver "
        "(politeness 0.6), pruning lane changes for that single driver.",
        Search.DPW,
        BeliefRule.NONE,
        needs_true_state=False,
        root=Root.ASSUMED_NORMAL,
        model=BehaviourModel(single_driver=True),
    ),
    PlannerVariant(
        "naive-mdp",
        "Naive MDP",
        "Conservative baseline: MCTS-DPW on physical states, behaviours redrawn from the prior every step; its "
        "planning model has no terminal states (the original's OutcomeMDP).",
        Search.DPW,
        BeliefRule.NONE,
        needs_true_state=False,
        root=Root.PRIOR_DRAW,
        model=BehaviourModel(redraw=True, terminal_states=False),
    ),
    PlannerVariant(
        "naive-mdp-terminal",
        "Naive MDP (terminal states)",
        "The Naive MDP whose planning model stops at terminal states like the other planners' (not the paper's).",
        Search.DPW,
        BeliefRule.NONE,
        needs_true_state=False,
        root=Root.PRIOR_DRAW,
        model=BehaviourModel(redraw=True),
    ),
    PlannerVariant(
        "mean-state-mdp",
        "Mean state MDP",
        "MCTS-DPW on the state built from each car's mean aggressiveness (aggressiveness filter).",
        Search.DPW,
        BeliefRule.AGGRESSIVENESS,
        needs_true_state=False,
        root=Root.BELIEF_MEAN,
        model=_WORLD,
    ),
    PlannerVariant(
        "qmdp",
        "QMDP",
        "MCTS-DPW where each iteration starts from a full state sampled from the particle-filter belief.",
        Search.DPW,
        BeliefRule.BY_RHO,
        needs_true_state=False,
        root=Root.BELIEF_DRAW,
        model=_WORLD,
    ),
    PlannerVariant(
        "pomcpow",
        "POMCPOW",
        "POMCPOW: belief-space tree with observation widening and per-car weighted behaviour particles.",
        Search.POMCPOW,
        BeliefRule.BY_RHO,
        needs_true_state=False,
        root=Root.OBSERVATION,
        model=_WORLD,
    ),
    PlannerVariant(
        "heuristic",
        "Heuristic",
        "No search: the heuristic rollout policy of SPEC §7.",
        Search.NONE,
        BeliefRule.NONE,
        needs_true_state=False,
        root=Root.OBSERVATION,
        model=_WORLD,
    ),
)
PLANNERS: dict[str, PlannerVariant] = {v.name: v for v in VARIANTS}
PLANNER_NAMES = tuple(PLANNERS)
PLANNER_DESCRIPTIONS = {v.name: v.description for v in VARIANTS}
PLANNER_LABELS = {v.name: v.label for v in VARIANTS}


def variant(name: str) -> PlannerVariant:
    """The table row of planner `name` (ValueError naming the choices when there is none)."""
    try:
        return PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; choose from {', '.join(PLANNER_NAMES)}") from None


def planning_settings(name: str, settings: ModelSettings) -> ModelSettings:
    """The model settings planner `name` searches with (PlannerVariant.planning_settings)."""
    return variant(name).planning_settings(settings)


class HeuristicPlanner:
    """The rollout policy used as an ego policy on its own."""

    belief_kind = None
    needs_true_state = False

    def __init__(self, spec: PlannerVariant, model: Model) -> None:
        self.name = spec.name
        self.model = model

    def plan(self, obs: State, belief: object, rng: np.random.Generator) -> Decision:
        t0 = time.perf_counter()
        a = self.model.heuristic(obs)
        return Decision(action=a, plan_ms=(time.perf_counter() - t0) * 1e3, iterations=0)


def make_planner(name: str, model: Model, settings: PlannerSettings) -> Planner:
    """Build the planner `name` for the planning model, as its table row says."""
    spec = variant(name)
    if spec.search is Search.NONE:
        return HeuristicPlanner(spec, model)
    if spec.search is Search.POMCPOW:
        from lanechange.core.planners.pomcpow import POMCPOWPlanner

        return POMCPOWPlanner(spec, model, settings)
    from lanechange.core.planners.mdp import DPWPlanner

    return DPWPlanner(spec, model, settings)
