"""The DPW-based planners of SPEC §7: omniscient, assume-normal, naive-mdp, mean-state-mdp and qmdp."""

from __future__ import annotations

import time

import numpy as np

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.bounds import UNVISITED_ORIGINAL
from lanechange.core.copula import aggressiveness_to_theta, theta_to_u
from lanechange.core.filters.belief import Belief
from lanechange.core.model import Model
from lanechange.core.planners.base import Decision, PlannerSettings
from lanechange.core.planners.dpw import dpw_search
from lanechange.core.planners.search import belief_arrays, make_decision, tree_record
from lanechange.core.planners.variant import PlannerVariant, Root
from lanechange.core.state import State


class DPWPlanner:
    """MCTS-DPW on a fully observable planning state built from the observation and (maybe) the belief, as the
    planner's table row (core.planners.registry) says."""

    def __init__(self, spec: PlannerVariant, model: Model, settings: PlannerSettings) -> None:
        self.spec = spec
        self.name = spec.name
        self.model = model
        self.settings = settings
        self.pv = spec.planning_vector(model.settings)
        self.search_model = model.search_model(spec.model.redraw)
        self.needs_true_state = spec.needs_true_state
        self.belief_kind = spec.belief.kind(model.settings)

    def root_state(self, obs: State, belief: Belief | None, rng: np.random.Generator) -> State:
        """The planning root: true behaviours, normal drivers, belief means, or prior draws."""
        root = obs.copy()
        others = root.others()
        how = self.spec.root
        if how is Root.ASSUMED_NORMAL:
            root.theta[others] = P.ASSUMED_NORMAL
        elif how is Root.BELIEF_MEAN and belief is not None:
            mu = belief.mean_u()
            root.theta[others] = aggressiveness_to_theta(mu[others], self.model.settings)
        elif how is not Root.TRUTH:
            lo, hi = self.model.settings.theta_bounds()
            root.theta[others] = lo + rng.random((len(others), P.N_THETA)) * (hi - lo)
        return root

    def plan(self, obs: State, belief: Belief | None, rng: np.random.Generator) -> Decision:
        t0 = time.perf_counter()
        st = self.settings
        root = self.root_state(obs, belief, rng)
        from_belief = self.spec.root is Root.BELIEF_DRAW
        bt, bc, tr = belief_arrays(belief if from_belief else None, root.capacity)
        with pcg64.kernel_state(rng) as rs:  # the search draws rng's own stream (core.pcg64)
            counts, nodes, acts, ro = dpw_search(
                self.search_model,
                root.data,
                root.meta,
                self.pv,
                rs,
                st.iterations,
                st.depth,
                st.c,
                st.unvisited == UNVISITED_ORIGINAL,
                st.k,
                st.alpha,
                from_belief,
                bt,
                bc,
                tr,
                st.collect_rollouts,
            )
        tree = None
        if st.collect_tree:
            ns = counts[0]
            states = nodes.state[:ns]
            agg = theta_to_u(np.transpose(states[:, P.TH0 :], (0, 2, 1)), self.model.settings).mean(axis=2)
            tree = tree_record(counts, nodes, acts, ro, agg, st.collect_rollouts)
        return make_decision(nodes, acts, st.iterations, t0, tree)
