"""The planners of SPEC §7 as data: one table row per planner, read by `make_planner`.

Like Multilane.jl's variants (`SingleBehaviorSolver`, `OutcomeSolver`, `QBSolver`: thin wrappers over one DPW solver),
every planner here is one of three searches (MCTS-DPW, POMCPOW, none) plus four choices: the belief it keeps, whether
it sees the true state, how its root state is made, and its planning behaviour model.  The Naive MDP is a model
variant whose transition redraws every car's behaviour (the original's `OutcomeMDP`), not a search mode.
"""

from __future__ import annotations

import time

import numpy as np

from lanechange.core.model import Model
from lanechange.core.planner_names import PLANNER_NAMES
from lanechange.core.planners.base import Decision, Planner, PlannerSettings
from lanechange.core.planners.variant import BehaviourModel, BeliefRule, PlannerVariant, Root, Search
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State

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
if tuple(PLANNERS) != PLANNER_NAMES:
    raise ImportError(f"core.planner_names lists {PLANNER_NAMES}, the planner table {tuple(PLANNERS)}: make them equal")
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
