"""Compiled POMCPOW (SPEC §7): belief-space tree whose observation nodes hold per-car weighted behaviour particles;
the tree lives in core.planners.search's named arrays, the particles in `Particles`."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.arrays import copy_matrix, copy_vector
from lanechange.core.copula import draw_theta
from lanechange.core.jit import internal_kernel, kernel
from lanechange.core.planners.common import draw_from_belief
from lanechange.core.planners.models import m_transition, m_weight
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


class Particles(NamedTuple):
    """Behaviour particles of the observation nodes, one linked list per node."""

    theta: np.ndarray  # (cap, 8, C) the simulated state's behaviour rows
    weight: np.ndarray  # (cap, C) each car's weight given the node's observation
    node: np.ndarray  # (cap,) int64, the node a particle belongs to
    next: np.ndarray  # (cap,) int64, the node's next particle (-1: none)
    head: np.ndarray  # (nodes,) int64, a node's first particle (-1: none)


@internal_kernel
def alloc_particles(cap: int, n_nodes: int, C: int) -> Particles:
    """Storage for cap particles over n_nodes observation nodes."""
    return Particles(
        np.empty((cap, P.N_THETA, C)),
        np.zeros((cap, C)),
        np.full(cap, -1, dtype=np.int64),
        np.full(cap, -1, dtype=np.int64),
        np.full(n_nodes, -1, dtype=np.int64),
    )


@internal_kernel
def add_particle(
    model: NamedTuple, parts: Particles, npart: int, nxt: np.ndarray, o: int, O: np.ndarray, pv: np.ndarray, new: bool
) -> int:
    """Add the behaviours of simulated state nxt as particle npart of observation node o; returns the new particle
    count (unchanged when the storage is full).

    Each car's weight is the likelihood of o's observation O[o] given nxt (m_weight); at a node just made from nxt
    itself (`new`) it is 1 for every present car and 0 for an empty slot.
    """
    if npart >= parts.node.shape[0]:
        return npart
    copy_matrix(parts.theta[npart], nxt[P.TH0 :])
    parts.node[npart] = o
    parts.next[npart] = parts.head[o]
    parts.head[o] = npart
    obs = O[o]
    for c in range(nxt.shape[1]):
        if new:
            parts.weight[npart, c] = 1.0 if nxt[P.PRES, c] > 0.5 else 0.0
        else:
            parts.weight[npart, c] = m_weight(model, nxt, obs, c, pv)
    return npart + 1


@internal_kernel
def draw_from_node(
    o: int, O: np.ndarray, parts: Particles, pv: np.ndarray, rs: np.ndarray, cur: np.ndarray, th: np.ndarray
) -> None:
    """State at observation node o: its physical state, each car's behaviour drawn from the node's particles."""
    copy_matrix(cur, O[o])
    for c in range(1, cur.shape[1]):
        if cur[P.PRES, c] < 0.5:
            continue
        total = 0.0
        p = parts.head[o]
        while p >= 0:
            total += parts.weight[p, c]
            p = parts.next[p]
        if total <= 0.0:
            draw_theta(rs, pv, th)
            for k in range(P.N_THETA):
                cur[P.TH0 + k, c] = th[k]
            continue
        u = pcg64.random(rs) * total
        p = parts.head[o]
        last = p
        while p >= 0:
            if parts.weight[p, c] > 0.0:
                last = p
                u -= parts.weight[p, c]
                if u <= 0.0:
                    break
            p = parts.next[p]
        for k in range(P.N_THETA):
            cur[P.TH0 + k, c] = parts.theta[last, k, c]


@kernel
def pomcpow_search(
    model: NamedTuple,
    obs: np.ndarray,
    obs_meta: np.ndarray,
    pv: np.ndarray,
    rs: np.ndarray,
    iterations: int,
    depth: int,
    c_ucb: float,
    original_ucb: bool,
    k_pw: float,
    alpha: float,
    bel_theta: np.ndarray,
    bel_cdf: np.ndarray,
    tracked: np.ndarray,
    collect: bool,
    particle_cap: int,
):
    """Run POMCPOW from the filter belief at the root (UCB with c_ucb, the original's rule for unvisited actions
    when original_ucb: search.ucb_select); returns counts, Nodes, Actions, Rollouts and the particles
    (count, theta, weights, node).

    A new observation child is made while #children <= k N(ha)^alpha; otherwise a uniformly chosen child gets the
    fresh simulation appended to its per-car particles with the observation weight, and the search goes on from a
    state drawn from that child's particles with the child's stored reward.
    """
    NF, C = obs.shape
    no_cap = iterations + 1
    nodes = alloc_nodes(no_cap, NF, C)
    acts = alloc_actions(P.N_ACTIONS * no_cap)
    parts = alloc_particles(particle_cap, no_cap, C)
    ro = alloc_rollouts(no_cap if collect else 1, depth + 1 if collect else 1, C)
    O = nodes.state
    OM = nodes.meta
    copy_matrix(O[0], obs)
    copy_vector(OM[0], obs_meta)
    no = 1
    na = 0
    npart = 0
    nr = 0
    gamma = pv[P.P_GAMMA]
    w = alloc_walk(NF, C, depth)
    for _ in range(iterations):
        start_walk(nodes, w.cur, w.curm)
        draw_from_belief(w.cur, bel_theta, bel_cdf, tracked, pv, rs, w.th)
        node = 0
        d = 0
        plen = 0
        leaf = 0.0
        created = False
        while not nodes.terminal[node] and d < depth:
            if nodes.n_actions[node] < 0:
                na = expand(model, O[node], pv, node, na, nodes, acts)
            a = ucb_select(node, nodes, acts, c_ucb, original_ucb)
            w.path_a[plen] = a
            m_transition(
                model,
                w.cur,
                w.curm,
                acts.action[a],
                acts.acc[a],
                acts.lat[a],
                pv,
                rs,
                w.nxt,
                w.nxtm,
                w.info,
                w.work,
                w.th,
                w.rnd,
            )
            if widen(a, acts, k_pw, alpha):
                if no >= no_cap:
                    break
                j = no
                no += 1
                copy_matrix(O[j], w.nxt)
                copy_vector(OM[j], w.nxtm)
                npart = add_particle(model, parts, npart, w.nxt, j, O, pv, True)
                leaf, nr = new_leaf(model, j, a, d, plen, depth, pv, rs, w.info, w.path_r, nodes, acts, collect, ro, nr)
                plen += 1
                created = True
                break
            child = pick_child(a, nodes, acts, rs)
            npart = add_particle(model, parts, npart, w.nxt, child, O, pv, False)
            w.path_r[plen] = nodes.reward[child]
            plen += 1
            node = child
            draw_from_node(child, O, parts, pv, rs, w.cur, w.th)
            copy_vector(w.curm, OM[child])
            d += 1
        end_walk(node, created, plen, leaf, gamma, w.path_a, w.path_r, nodes, acts)
    return (no, na, nr), nodes, acts, ro, (npart, parts.theta, parts.weight, parts.node)
