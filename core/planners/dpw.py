"""MCTS with double progressive widening on states (SPEC §7), compiled; the tree lives in flat arrays."""

from __future__ import annotations

import numpy as np

from core import params as P
from core.jit import kernel
from core.planners.common import alloc_rollouts, draw_from_belief, ucb_select
from core.planners.models import expand, m_rollout, m_transition
from core.planners.search import alloc_actions, alloc_nodes, backup, link_child, pick_child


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
    """Run MCTS-DPW from the root; returns ((states, actions, rollouts) counts, node, action and rollout tuples).

    At an action node a new child state is sampled while #children <= k N^alpha, otherwise an existing child is
    picked uniformly at random; every legal action is expanded at once and new leaves are valued by a rollout.
    With root_from_belief each iteration starts from the root with every car's behaviour drawn from the belief
    (QMDP: fully observable below the root); the model id decides the transition (the Naive MDP's redraws).
    """
    NF, C = root.shape
    ns_cap = iterations + 1
    nodes = alloc_nodes(ns_cap, NF, C)
    S, SM, s_N, s_V, s_reward, s_term, s_depth, s_parent, s_next, s_astart, s_acount = nodes
    acts = alloc_actions(P.N_ACTIONS * ns_cap)
    a_action, a_acc, a_lat, a_parent, a_N, a_Q, a_nchild, a_head = acts
    ro = alloc_rollouts(ns_cap if collect else 1, depth + 1 if collect else 1, C)
    ro_node, ro_x, ro_y, ro_id, ro_dist, ro_time = ro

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
        while not s_term[node] and d < depth:
            if s_acount[node] < 0:
                na = expand(model, S[node], pv, node, na, s_astart, s_acount, a_action, a_acc, a_lat, a_parent)
            a = ucb_select(node, s_N, s_astart, s_acount, a_N, a_Q, c_ucb)
            path_a[plen] = a
            if a_nchild[a] <= k_pw * a_N[a] ** alpha:
                if ns >= ns_cap:
                    break
                j = ns
                ns += 1
                m_transition(
                    model, cur, curm, a_action[a], a_acc[a], a_lat[a], pv, rng, S[j], SM[j], info, work, th, rnd
                )
                r = info[P.I_REWARD]
                term = info[P.I_TERM] != P.TERM_NONE
                link_child(j, a, d + 1, r, term, s_reward, s_term, s_depth, s_parent, s_next, a_head, a_nchild)
                v = 0.0
                if not term and depth - d - 1 > 0:
                    k = nr if collect else 0
                    if collect:
                        ro_node[nr] = j
                        nr += 1
                    v = m_rollout(
                        model,
                        S[j],
                        SM[j],
                        pv,
                        rng,
                        depth - d - 1,
                        collect,
                        ro_x[k],
                        ro_y[k],
                        ro_id[k],
                        ro_dist[k],
                        ro_time[k],
                    )
                s_N[j] += 1
                s_V[j] += v
                path_r[plen] = r
                plen += 1
                leaf = v
                created = True
                break
            child = pick_child(a, a_nchild, a_head, s_next, rng)
            path_r[plen] = s_reward[child]
            plen += 1
            node = child
            cur[:, :] = S[child]
            curm[:] = SM[child]
            d += 1
        if not created:
            s_N[node] += 1
        backup(plen, leaf, gamma, path_a, path_r, a_N, a_Q, a_parent, s_N, s_V)
    return (ns, na, nr), nodes, acts, ro
