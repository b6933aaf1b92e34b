"""The DPW-based planners of SPEC §7 (omniscient, assume-normal, naive-mdp, mean-state-mdp, qmdp) and the helpers
the two searches share to turn their arrays into a Decision."""

from __future__ import annotations

import time

import numpy as np

from core import params as P
from core.copula import aggressiveness_to_theta, theta_to_u
from core.filters.belief import Belief
from core.model import LaneChangeModel
from core.planners.base import Decision, PlannerSettings
from core.planners.dpw import dpw_search
from core.planners.models import MODEL_LANECHANGE, MODEL_LANECHANGE_REDRAW
from core.planners.registry import PlannerVariant, Root
from core.planners.search import (
    A_ACTION,
    A_N,
    A_PARENT,
    A_Q,
    N_ACOUNT,
    N_ASTART,
    N_DEPTH,
    N_M,
    N_N,
    N_PARENT,
    N_R,
    N_S,
    N_V,
)
from core.planners.tree import assemble_tree, rollout_fields
from core.state import State


def belief_arrays(belief: Belief | None, capacity: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(particles (C, M, 8), cumulative weights (C, M), tracked (C,)) for the compiled searches."""
    if belief is None:
        return np.zeros((capacity, 1, P.N_THETA)), np.ones((capacity, 1)), np.zeros(capacity, dtype=np.bool_)
    return belief.theta, belief.cdf(), belief.ids >= 0


def make_decision(nodes: tuple, acts: tuple, iterations: int, t0: float, tree: dict | None) -> Decision:
    """The Decision of a finished search: the root's best child, its action values and visits, and the tree."""
    a0, cnt = nodes[N_ASTART][0], nodes[N_ACOUNT][0]
    sl = slice(a0, a0 + cnt)
    action, q, n = root_decision(acts[A_N][sl], acts[A_Q][sl], acts[A_ACTION][sl])
    plan_ms = (time.perf_counter() - t0) * 1e3
    return Decision(action=action, plan_ms=plan_ms, iterations=iterations, q=q, n=n, tree=tree)


def tree_record(counts: tuple, nodes: tuple, acts: tuple, ro: tuple, agg: np.ndarray, rollouts: bool) -> dict:
    """The flat tree record (core.planners.tree) of a search's node and action tuples."""
    ns, na, nr = counts
    tree = assemble_tree(
        ns,
        na,
        nodes[N_S],
        nodes[N_M],
        nodes[N_N],
        nodes[N_V],
        nodes[N_R],
        nodes[N_DEPTH],
        nodes[N_PARENT],
        acts[A_ACTION],
        acts[A_PARENT],
        acts[A_N],
        acts[A_Q],
        agg,
    )
    if rollouts:
        tree.update(rollout_fields(nr, *ro))
    return tree


def root_decision(
    root_n: np.ndarray, root_q: np.ndarray, root_actions: np.ndarray
) -> tuple[int, np.ndarray, np.ndarray]:
    """The root child with the highest mean value, plus the 10-action Q and visit vectors."""
    q = np.full(P.N_ACTIONS, np.nan)
    n = np.zeros(P.N_ACTIONS, dtype=np.int64)
    q[root_actions] = root_q
    n[root_actions] = root_n
    visited = root_n > 0
    if not visited.any():
        return int(root_actions[0]), q, n
    best = np.flatnonzero(visited)[np.argmax(root_q[visited])]
    return int(root_actions[best]), q, n


class DPWPlanner:
    """MCTS-DPW on a fully observable planning state built from the observation and (maybe) the belief, as the
    planner's table row (core.planners.registry) says."""

    def __init__(self, spec: PlannerVariant, model: LaneChangeModel, settings: PlannerSettings) -> None:
        self.spec = spec
        self.name = spec.name
        self.model = model
        self.settings = settings
        self.pv = spec.planning_vector(model.settings)
        self.model_id = MODEL_LANECHANGE_REDRAW if spec.model.redraw else MODEL_LANECHANGE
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
        counts, nodes, acts, ro = dpw_search(
            self.model_id,
            root.data,
            root.meta,
            self.pv,
            rng,
            st.iterations,
            st.depth,
            st.c,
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
            states = nodes[N_S][:ns]
            agg = theta_to_u(np.transpose(states[:, P.TH0 :], (0, 2, 1)), self.model.settings).mean(axis=2)
            tree = tree_record(counts, nodes, acts, ro, agg, st.collect_rollouts)
        return make_decision(nodes, acts, st.iterations, t0, tree)
