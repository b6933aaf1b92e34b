"""POMCPOW planner (SPEC §7) around the compiled search, with per-car particle summaries in its tree."""

from __future__ import annotations

import time

import numpy as np

from lanechange.core import pcg64
from lanechange.core.bounds import UNVISITED_ORIGINAL
from lanechange.core.copula import theta_to_u
from lanechange.core.filters.belief import Belief
from lanechange.core.model import Model
from lanechange.core.planners.base import Decision, PlannerSettings
from lanechange.core.planners.pomcpow_kernel import pomcpow_search
from lanechange.core.planners.search import belief_arrays, make_decision, tree_record
from lanechange.core.planners.variant import PlannerVariant
from lanechange.core.state import State

PARTICLES_PER_ITERATION = 8
"""Particle storage of a search per iteration: a walk appends one particle at each observation node it passes
(few on average); appends stop when the storage is full."""


class POMCPOWPlanner:
    """Partially observable Monte Carlo planning with observation widening over the particle-filter belief."""

    def __init__(self, spec: PlannerVariant, model: Model, settings: PlannerSettings) -> None:
        self.name = spec.name
        self.model = model
        self.settings = settings
        self.pv = spec.planning_vector(model.settings)
        self.search_model = model.search_model(spec.model.redraw)
        self.needs_true_state = spec.needs_true_state
        self.belief_kind = spec.belief.kind(model.settings)

    def plan(self, obs: State, belief: Belief | None, rng: np.random.Generator) -> Decision:
        t0 = time.perf_counter()
        st = self.settings
        bt, bc, tr = belief_arrays(belief, obs.capacity)
        with pcg64.kernel_state(rng) as rs:  # the search draws rng's own stream (core.pcg64)
            counts, nodes, acts, ro, parts = pomcpow_search(
                self.search_model,
                obs.data,
                obs.meta,
                self.pv,
                rs,
                st.iterations,
                st.depth,
                st.c,
                st.unvisited == UNVISITED_ORIGINAL,
                st.k,
                st.alpha,
                bt,
                bc,
                tr,
                st.collect_rollouts,
                st.iterations * PARTICLES_PER_ITERATION,
            )
        tree = None
        if st.collect_tree:
            mean, std = particle_summary(counts[0], *parts, self.model)
            tree = tree_record(counts, nodes, acts, ro, mean, st.collect_rollouts)
            pad = np.full((counts[1], obs.capacity), np.nan)
            tree["particle_mean"] = np.concatenate([mean, pad])
            tree["particle_std"] = np.concatenate([std, pad])
        return make_decision(nodes, acts, st.iterations, t0, tree)


def particle_summary(
    no: int, npart: int, p_theta: np.ndarray, p_w: np.ndarray, p_node: np.ndarray, model: Model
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
