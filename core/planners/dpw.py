"""MCTS with double progressive widening on states (SPEC §7), compiled; the tree lives in core.planners.search's
named arrays."""

from __future__ import annotations

import numpy as np

from core import params as P
from core.jit import kernel
from core.planners.common import draw_from_belief
from core.planners.models import m_transition
from core.planners.search import (
    alloc_actions,
    alloc_nodes,
    alloc_rollouts,
    backup,
    expand,
    leaf_value,
    link_child,
    pick_child,
    ucb_select,
    widen,
)


@kernel
def dpw_search(
    model: int,
    root: np.ndarray,
    root_meta: np.ndarray,
    pv: np.ndarray,
    rng: np.random.Generator,
    iterations: int,
    depth: int,
    c_ucb: float,
    k_pw: float,
    alpha: float,
    root_from_belief: bool,
    bel_theta: np.ndarray,
    bel_cdf: np.ndarray,
    tracked: np.ndarray,
    collect: bool,
):
    """Run MCTS-DPW from the root; returns ((states, actions, rollouts) counts, Nodes, Actions, Rollouts).

    At an action node a new child state is sampled while #children <= k N^alpha, otherwise an existing child is
    picked uniformly at random; every legal action is expanded at once and new leaves are valued by a rollout.
    With root_from_belief each iteration starts from the root with every car's behaviour drawn from the belief
    (QMDP: fully observable below the root); the model id decides the transition (the Naive MDP's redraws).
    """
    NF, C = root.shape
    ns_cap = iterations + 1
    nodes = alloc_nodes(ns_cap, NF, C)
    acts = alloc_actions(P.N_ACTIONS * ns_cap)
    ro = alloc_rollouts(ns_cap if collect else 1, depth + 1 if collect else 1, C)
    S = nodes.state
    SM = nodes.meta
    S[0] = root
    SM[0] = root_meta
    ns = 1
    na = 0
    nr = 0
    gamma = pv[P.P_GAMMA]
    cur = np.empty((NF, C))
    curm = np.empty(P.N_META)
    rnd = np.empty(P.n_rand(C))
    info = np.zeros(P.N_INFO)
    work = np.empty((3, C))
    th = np.empty(P.N_THETA)
    path_a = np.empty(depth + 1, dtype=np.int64)
    path_r = np.empty(depth + 1)
    for _ in range(iterations):
        node = 0
        cur[:, :] = S[0]
        curm[:] = SM[0]
        if root_from_belief:
            draw_from_belief(cur, bel_theta, bel_cdf, tracked, pv, rng, th)
        d = 0
        plen = 0
        leaf = 0.0
        created = False
        while not nodes.terminal[node] and d < depth:
            if nodes.n_actions[node] < 0:
                na = expand(model, S[node], pv, node, na, nodes, acts)
            a = ucb_select(node, nodes, acts, c_ucb)
            path_a[plen] = a
            if widen(a, acts, k_pw, alpha):
                if ns >= ns_cap:
                    break
                j = ns
                ns += 1
                m_transition(
                    model,
                    cur,
                    curm,
                    acts.action[a],
                    acts.acc[a],
                    acts.lat[a],
                    pv,
                    rng,
                    S[j],
                    SM[j],
                    info,
                    work,
                    th,
                    rnd,
                )
                r = info[P.I_REWARD]
                term = info[P.I_TERM] != P.TERM_NONE
                link_child(j, a, d + 1, r, term, nodes, acts)
                v, nr = leaf_value(model, S[j], SM[j], pv, rng, depth - d - 1, term, j, collect, ro, nr)
                nodes.visits[j] += 1
                nodes.value_sum[j] += v
                path_r[plen] = r
                plen += 1
                leaf = v
                created = True
                break
            child = pick_child(a, nodes, acts, rng)
            path_r[plen] = nodes.reward[child]
            plen += 1
            node = child
            cur[:, :] = S[child]
            curm[:] = SM[child]
            d += 1
        if not created:
            nodes.visits[node] += 1
        backup(plen, leaf, gamma, path_a, path_r, nodes, acts)
    return (ns, na, nr), nodes, acts, ro
