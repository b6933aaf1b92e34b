"""MCTS with double progressive widening on states (SPEC §7), compiled; the tree lives in core.planners.search's
named arrays."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from lanechange.core import params as P
from lanechange.core.arrays import copy_matrix, copy_vector
from lanechange.core.jit import kernel
from lanechange.core.planners.common import draw_from_belief
from lanechange.core.planners.models import m_transition
from lanechange.core.planners.search import (
    alloc_actions,
    alloc_nodes,
    alloc_rollouts,
    alloc_walk,
    end_walk,
    expand,
    new_leaf,
    pick_child,
    start_walk,
    ucb_select,
    widen,
)


@kernel
def dpw_search(
    model: NamedTuple,
    root: np.ndarray,
    root_meta: np.ndarray,
    pv: np.ndarray,
    rs: np.ndarray,
    iterations: int,
    depth: int,
    c_ucb: float,
    original_ucb: bool,
    k_pw: float,
    alpha: float,
    root_from_belief: bool,
    bel_theta: np.ndarray,
    bel_cdf: np.ndarray,
    tracked: np.ndarray,
    collect: bool,
):
    """Run MCTS-DPW from the root (UCB with c_ucb, the original's rule for unvisited actions when original_ucb:
    search.ucb_select); returns ((states, actions, rollouts) counts, Nodes, Actions, Rollouts).

    At an action node a new child state is sampled while #children <= k N^alpha, otherwise an existing child is
    picked uniformly at random; every legal action is expanded at once and new leaves are valued by a rollout.
    With root_from_belief each iteration starts from the root with every car's behaviour drawn from the belief
    (QMDP: fully observable below the root); the model (core.planners.models) decides the transition (the Naive
    MDP's redraws).
    """
    NF, C = root.shape
    ns_cap = iterations + 1
    nodes = alloc_nodes(ns_cap, NF, C)
    acts = alloc_actions(P.N_ACTIONS * ns_cap)
    ro = alloc_rollouts(ns_cap if collect else 1, depth + 1 if collect else 1, C)
    S = nodes.state
    SM = nodes.meta
    copy_matrix(S[0], root)
    copy_vector(SM[0], root_meta)
    ns = 1
    na = 0
    nr = 0
    gamma = pv[P.P_GAMMA]
    w = alloc_walk(NF, C, depth)
    for _ in range(iterations):
        start_walk(nodes, w.cur, w.curm)
        if root_from_belief:
            draw_from_belief(w.cur, bel_theta, bel_cdf, tracked, pv, rs, w.th)
        node = 0
        d = 0
        plen = 0
        leaf = 0.0
        created = False
        while not nodes.terminal[node] and d < depth:
            if nodes.n_actions[node] < 0:
                na = expand(model, S[node], pv, node, na, nodes, acts)
            a = ucb_select(node, nodes, acts, c_ucb, original_ucb)
            w.path_a[plen] = a
            if widen(a, acts, k_pw, alpha):
                if ns >= ns_cap:
                    break
                j = ns
                ns += 1
                m_transition(
                    model,
                    w.cur,
                    w.curm,
                    acts.action[a],
                    acts.acc[a],
                    acts.lat[a],
                    pv,
                    rs,
                    S[j],
                    SM[j],
                    w.info,
                    w.work,
                    w.th,
                    w.rnd,
                )
                leaf, nr = new_leaf(model, j, a, d, plen, depth, pv, rs, w.info, w.path_r, nodes, acts, collect, ro, nr)
                plen += 1
                created = True
                break
            child = pick_child(a, nodes, acts, rs)
            w.path_r[plen] = nodes.reward[child]
            plen += 1
            node = child
            copy_matrix(w.cur, S[child])
            copy_vector(w.curm, SM[child])
            d += 1
        end_walk(node, created, plen, leaf, gamma, w.path_a, w.path_r, nodes, acts)
    return (ns, na, nr), nodes, acts, ro
