"""POMCPOW planner (SPEC §7) around the compiled search, with per-car particle summaries in its tree."""

from __future__ import annotations

import time

import numpy as np

from core.copula import theta_to_u
from core.filters.belief import AGGRESSIVENESS, JOINT, Belief
from core.model import LaneChangeModel
from core.planners.base import Decision, PlannerSettings
from core.planners.mdp import belief_arrays, root_decision
from core.planners.models import MODEL_LANECHANGE
from core.planners.pomcpow_kernel import pomcpow_search
from core.planners.tree import assemble_tree, rollout_fields
from core.state import State


class POMCPOWPlanner:
    """Partially observable Monte Carlo planning with observation widening over the particle-filter belief."""

    name = "pomcpow"
    needs_true_state = False

    def __init__(self, model: LaneChangeModel, settings: PlannerSettings) -> None:
        self.model = model
        self.settings = settings
        self.pv = model.pv
        self.belief_kind = AGGRESSIVENESS if model.settings.rho >= 1.0 else JOINT

    def plan(self, obs: State, belief: Belief | None, rng: np.random.Generator) -> Decision:
        t0 = time.perf_counter()
        st = self.settings
        bt, bc, tr = belief_arrays(belief, obs.capacity)
        out = pomcpow_search(
            MODEL_LANECHANGE,
            obs.data,
            obs.meta,
            self.pv,
            rng,
            st.iterations,
            st.depth,
            st.c,
            st.k,
            st.alpha,
            bt,
            bc,
            tr,
            st.collect_rollouts,
            st.iterations * 8,
        )
        (
            no,
            na,
            npart,
            nr,
            O,
            OM,
            o_N,
            o_V,
            o_reward,
            o_term,
            o_depth,
            o_parent,
            o_astart,
            o_acount,
            a_action,
            a_parent,
            a_N,
            a_Q,
            p_theta,
            p_w,
            p_node,
            ro_node,
            ro_x,
            ro_y,
            ro_id,
            ro_dist,
            ro_time,
        ) = out
        a0, cnt = o_astart[0], o_acount[0]
        action, q, n = root_decision(a_N[a0 : a0 + cnt], a_Q[a0 : a0 + cnt], a_action[a0 : a0 + cnt])
        plan_ms = (time.perf_counter() - t0) * 1e3
        tree = None
        if st.collect_tree:
            mean, std = particle_summary(no, npart, p_theta, p_w, p_node, self.model)
            tree = assemble_tree(
                no, na, O, OM, o_N, o_V, o_reward, o_depth, o_parent, a_action, a_parent, a_N, a_Q, mean
            )
            pad = np.full((na, O.shape[2]), np.nan)
            tree["particle_mean"] = np.concatenate([mean, pad])
            tree["particle_std"] = np.concatenate([std, pad])
            if st.collect_rollouts:
                tree.update(rollout_fields(nr, ro_node, ro_x, ro_y, ro_id, ro_dist, ro_time))
        return Decision(action=action, plan_ms=plan_ms, iterations=st.iterations, q=q, n=n, tree=tree)


def particle_summary(
    no: int, npart: int, p_theta: np.ndarray, p_w: np.ndarray, p_node: np.ndarray, model: LaneChangeModel
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean and standard deviation of each car's aggressiveness over each observation node's particles."""
    C = p_theta.shape[2]
    agg = theta_to_u(np.transpose(p_theta[:npart], (0, 2, 1)), model.settings).mean(axis=2)
    w = p_w[:npart]
    nodes = p_node[:npart]
    sw = np.zeros((no, C))
    s1 = np.zeros((no, C))
    s2 = np.zeros((no, C))
    np.add.at(sw, nodes, w)
    np.add.at(s1, nodes, w * agg)
    np.add.at(s2, nodes, w * agg * agg)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / sw
        std = np.sqrt(np.maximum(s2 / sw - mean * mean, 0.0))
    mean[sw <= 0] = np.nan
    std[sw <= 0] = np.nan
    return mean, std
