"""Compiled POMCPOW (SPEC §7): belief-space tree whose observation nodes hold per-car weighted behaviour particles."""

from __future__ import annotations

import numpy as np

from core import params as P
from core.copula import draw_theta
from core.jit import kernel
from core.planners.common import alloc_rollouts, draw_from_belief, ucb_select
from core.planners.models import expand, m_rollout, m_transition, m_weight
from core.planners.search import alloc_actions, alloc_nodes, backup, link_child, pick_child


@kernel
def draw_from_node(
    o: int,
    O: np.ndarray,
    p_head: np.ndarray,
    p_next: np.ndarray,
    p_theta: np.ndarray,
    p_w: np.ndarray,
    pv: np.ndarray,
    rng: np.random.Generator,
    cur: np.ndarray,
    th: np.ndarray,
) -> None:
    """State at observation node o: its physical state, each car's behaviour drawn from the node's particles."""
    cur[:, :] = O[o]
    for c in range(1, cur.shape[1]):
        if cur[P.PRES, c] < 0.5:
            continue
        total = 0.0
        p = p_head[o]
        while p >= 0:
            total += p_w[p, c]
            p = p_next[p]
        if total <= 0.0:
            draw_theta(rng, pv, th)
            for k in range(P.N_THETA):
                cur[P.TH0 + k, c] = th[k]
            continue
        u = rng.random() * total
        p = p_head[o]
        last = p
        while p >= 0:
            if p_w[p, c] > 0.0:
                last = p
                u -= p_w[p, c]
                if u <= 0.0:
                    break
            p = p_next[p]
        for k in range(P.N_THETA):
            cur[P.TH0 + k, c] = p_theta[last, k, c]


@kernel
def pomcpow_search(
    model: int,
    obs: np.ndarray,
    obs_meta: np.ndarray,
    pv: np.ndarray,
    rng: np.random.Generator,
    iterations: int,
    depth: int,
    c_ucb: float,
    k_pw: float,
    alpha: float,
    bel_theta: np.ndarray,
    bel_cdf: np.ndarray,
    tracked: np.ndarray,
    collect: bool,
    particle_cap: int,
):
    """Run POMCPOW from the filter belief at the root; returns counts, node, action, rollout and particle tuples.

    A new observation child is made while #children <= k N(ha)^alpha; otherwise a uniformly chosen child gets the
    fresh simulation appended to its per-car particles with the observation weight, and the search goes on from a
    state drawn from that child's particles with the child's stored reward.
    """
    NF, C = obs.shape
    no_cap = iterations + 1
    nodes = alloc_nodes(no_cap, NF, C)
    O, OM, o_N, o_V, o_reward, o_term, o_depth, o_parent, o_next, o_astart, o_acount = nodes
    acts = alloc_actions(P.N_ACTIONS * no_cap)
    a_action, a_acc, a_lat, a_parent, a_N, a_Q, a_nchild, a_head = acts
    p_head = np.full(no_cap, -1, dtype=np.int64)
    p_theta = np.empty((particle_cap, 8, C))
    p_w = np.zeros((particle_cap, C))
    p_node = np.full(particle_cap, -1, dtype=np.int64)
    p_next = np.full(particle_cap, -1, dtype=np.int64)
    ro = alloc_rollouts(no_cap if collect else 1, depth + 1 if collect else 1, C)
    ro_node, ro_x, ro_y, ro_id, ro_dist, ro_time = ro

    O[0] = obs
    OM[0] = obs_meta
    no = 1
    na = 0
    npart = 0
    nr = 0
    gamma = pv[P.P_GAMMA]
    cur = np.empty((NF, C))
    curm = np.empty(P.N_META)
    nxt = np.empty((NF, C))
    nxtm = np.empty(P.N_META)
    rnd = np.empty(P.n_rand(C))
    info = np.zeros(P.N_INFO)
    work = np.empty((3, C))
    th = np.empty(P.N_THETA)
    path_a = np.empty(depth + 1, dtype=np.int64)
    path_r = np.empty(depth + 1)
    for _ in range(iterations):
        node = 0
        cur[:, :] = O[0]
        curm[:] = OM[0]
        draw_from_belief(cur, bel_theta, bel_cdf, tracked, pv, rng, th)
        d = 0
        plen = 0
        leaf = 0.0
        created = False
        while not o_term[node] and d < depth:
            if o_acount[node] < 0:
                na = expand(model, O[node], pv, node, na, o_astart, o_acount, a_action, a_acc, a_lat, a_parent)
            a = ucb_select(node, o_N, o_astart, o_acount, a_N, a_Q, c_ucb)
            path_a[plen] = a
            m_transition(model, cur, curm, a_action[a], a_acc[a], a_lat[a], pv, rng, nxt, nxtm, info, work, th, rnd)
            if a_nchild[a] <= k_pw * a_N[a] ** alpha:
                if no >= no_cap:
                    break
                j = no
                no += 1
                O[j] = nxt
                OM[j] = nxtm
                r = info[P.I_REWARD]
                term = info[P.I_TERM] != P.TERM_NONE
                link_child(j, a, d + 1, r, term, o_reward, o_term, o_depth, o_parent, o_next, a_head, a_nchild)
                if npart < particle_cap:
                    p_theta[npart] = nxt[P.TH0 :]
                    for c in range(C):
                        p_w[npart, c] = 1.0 if nxt[P.PRES, c] > 0.5 else 0.0
                    p_node[npart] = j
                    p_next[npart] = p_head[j]
                    p_head[j] = npart
                    npart += 1
                v = 0.0
                if not term and depth - d - 1 > 0:
                    k = nr if collect else 0
                    if collect:
                        ro_node[nr] = j
                        nr += 1
                    v = m_rollout(
                        model,
                        nxt,
                        nxtm,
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
                o_N[j] += 1
                o_V[j] += v
                path_r[plen] = r
                plen += 1
                leaf = v
                created = True
                break
            child = pick_child(a, a_nchild, a_head, o_next, rng)
            if npart < particle_cap:
                p_theta[npart] = nxt[P.TH0 :]
                for c in range(C):
                    p_w[npart, c] = m_weight(model, nxt, O[child], c, pv)
                p_node[npart] = child
                p_next[npart] = p_head[child]
                p_head[child] = npart
                npart += 1
            path_r[plen] = o_reward[child]
            plen += 1
            node = child
            draw_from_node(child, O, p_head, p_next, p_theta, p_w, pv, rng, cur, th)
            curm[:] = OM[child]
            d += 1
        if not created:
            o_N[node] += 1
        backup(plen, leaf, gamma, path_a, path_r, a_N, a_Q, a_parent, o_N, o_V)
    return (no, na, nr), nodes, acts, ro, (npart, p_theta, p_w, p_node)
