"""Tree storage and everything MCTS-DPW and POMCPOW share (SPEC §7), once: named node, action, rollout and walk
scratch arrays (NamedTuples numba accepts, read as ``nodes.visits[j]``, the layout of mctx's frozen ``Tree``),
starting a walk at the root, expansion, UCB selection, linking a new child, picking an existing one, valuing a new
leaf, ending a walk with its backup, and turning a finished search into a Decision and a tree record.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.arrays import copy_matrix, copy_vector
from lanechange.core.jit import internal_kernel, kernel
from lanechange.core.planners.base import Decision
from lanechange.core.planners.models import m_legal, m_rollout
from lanechange.core.planners.tree import assemble_tree, rollout_fields
from lanechange.core.step import N_WORK


class Nodes(NamedTuple):
    """State nodes (MCTS-DPW) or observation nodes (POMCPOW), node 0 the root."""

    state: np.ndarray  # (cap, NF, C) the node's state (observation)
    meta: np.ndarray  # (cap, N_META)
    visits: np.ndarray  # int64
    value_sum: np.ndarray  # sum of the returns backed up through the node
    reward: np.ndarray  # reward of the transition into the node
    terminal: np.ndarray  # bool
    depth: np.ndarray  # int64, steps below the root
    parent: np.ndarray  # int64, parent action node (-1: the root)
    next_sibling: np.ndarray  # int64, next child of the same action node (-1: none)
    first_action: np.ndarray  # int64, the node's first action node
    n_actions: np.ndarray  # int64, its action count (-1: not expanded yet)


class Actions(NamedTuple):
    """Action nodes: one per legal action of an expanded node (no action widening)."""

    action: np.ndarray  # int64, action index (core.params.ACTION_NAMES)
    acc: np.ndarray  # the ego's acceleration of that action in the parent's state
    lat: np.ndarray  # int64, its lateral direction
    parent: np.ndarray  # int64, parent node
    visits: np.ndarray  # int64
    q: np.ndarray  # mean return
    n_children: np.ndarray  # int64
    first_child: np.ndarray  # int64, first child node (-1: none)


class Rollouts(NamedTuple):
    """Recorded rollouts (collect_rollouts): the leaf each valued and the cars' positions per rollout step."""

    node: np.ndarray  # (n,) int64
    x: np.ndarray  # (n, D, C)
    y: np.ndarray  # (n, D, C)
    ids: np.ndarray  # (n, D, C) int64
    dist: np.ndarray  # (n, D)
    time: np.ndarray  # (n, D)


class Walk(NamedTuple):
    """Scratch of one search's walks from the root, allocated once per search and reused by every iteration."""

    cur: np.ndarray  # (NF, C) the state the walk is at
    curm: np.ndarray  # (N_META,) its meta vector
    nxt: np.ndarray  # (NF, C) a simulated successor of cur (POMCPOW's; MCTS-DPW writes into the new node)
    nxtm: np.ndarray  # (N_META,)
    rnd: np.ndarray  # (n_rand(C),) one step's random numbers
    info: np.ndarray  # (N_INFO,) one step's info vector
    work: np.ndarray  # (N_WORK, C) the step kernel's work rows
    th: np.ndarray  # (N_THETA,) a behaviour draw
    path_a: np.ndarray  # (depth + 1,) int64, the walk's action nodes
    path_r: np.ndarray  # (depth + 1,) the reward of each of its transitions


@internal_kernel
def alloc_walk(NF: int, C: int, depth: int) -> Walk:
    """Walk scratch for states of NF rows and C slots and walks of at most `depth` steps."""
    return Walk(
        np.empty((NF, C)),
        np.empty(P.N_META),
        np.empty((NF, C)),
        np.empty(P.N_META),
        np.empty(P.n_rand(C)),
        np.zeros(P.N_INFO),
        np.empty((N_WORK, C)),
        np.empty(P.N_THETA),
        np.empty(depth + 1, dtype=np.int64),
        np.empty(depth + 1),
    )


@kernel
def alloc_nodes(cap: int, NF: int, C: int) -> Nodes:
    """Storage for cap state (or observation) nodes; an unexpanded node has action count -1."""
    return Nodes(
        np.empty((cap, NF, C)),
        np.empty((cap, P.N_META)),
        np.zeros(cap, dtype=np.int64),
        np.zeros(cap),
        np.zeros(cap),
        np.zeros(cap, dtype=np.bool_),
        np.zeros(cap, dtype=np.int64),
        np.full(cap, -1, dtype=np.int64),
        np.full(cap, -1, dtype=np.int64),
        np.zeros(cap, dtype=np.int64),
        np.full(cap, -1, dtype=np.int64),
    )


@kernel
def alloc_actions(cap: int) -> Actions:
    """Storage for cap action nodes."""
    return Actions(
        np.zeros(cap, dtype=np.int64),
        np.zeros(cap),
        np.zeros(cap, dtype=np.int64),
        np.zeros(cap, dtype=np.int64),
        np.zeros(cap, dtype=np.int64),
        np.zeros(cap),
        np.zeros(cap, dtype=np.int64),
        np.full(cap, -1, dtype=np.int64),
    )


@internal_kernel
def alloc_rollouts(n: int, d: int, C: int) -> Rollouts:
    """Rollout records for n rollouts of d rows (NaN / -1 padding)."""
    return Rollouts(
        np.full(n, -1, dtype=np.int64),
        np.full((n, d, C), np.nan),
        np.full((n, d, C), np.nan),
        np.full((n, d, C), -1, dtype=np.int64),
        np.full((n, d), np.nan),
        np.full((n, d), np.nan),
    )


@internal_kernel
def start_walk(nodes: Nodes, cur: np.ndarray, curm: np.ndarray) -> None:
    """Put a new walk at the root: the root node's state and meta into cur and curm (a Walk's)."""
    copy_matrix(cur, nodes.state[0])
    copy_vector(curm, nodes.meta[0])


@internal_kernel
def expand(model: NamedTuple, s: np.ndarray, pv: np.ndarray, node: int, na: int, nodes: Nodes, acts: Actions) -> int:
    """Create one action node per legal action of state s under `node` (no action widening); returns new count."""
    mask = np.empty(P.N_ACTIONS, dtype=np.bool_)
    acc = np.empty(P.N_ACTIONS)
    lat = np.empty(P.N_ACTIONS, dtype=np.int64)
    m_legal(model, s, pv, mask, acc, lat)
    nodes.first_action[node] = na
    cnt = 0
    for k in range(P.N_ACTIONS):
        if mask[k]:
            acts.action[na] = k
            acts.acc[na] = acc[k]
            acts.lat[na] = lat[k]
            acts.parent[na] = node
            na += 1
            cnt += 1
    nodes.n_actions[node] = cnt
    return na


@kernel
def ucb_select(node: int, nodes: Nodes, acts: Actions, c: float, original: bool) -> int:
    """UCB1 over the node's action children.  By default (SPEC §7) an unvisited action has UCB +inf (the first
    one is taken); with `original` the original's rule instead (ucb_select_original)."""
    if original:
        return ucb_select_original(node, nodes, acts, c)
    start = nodes.first_action[node]
    best = start
    best_v = -math.inf
    logn = math.log(max(nodes.visits[node], 1))
    for a in range(start, start + nodes.n_actions[node]):
        if acts.visits[a] == 0:
            return a
        v = acts.q[a] + c * math.sqrt(logn / acts.visits[a])
        if v > best_v:
            best_v = v
            best = a
    return best


@internal_kernel
def ucb_select_original(node: int, nodes: Nodes, acts: Actions, c: float) -> int:
    """UCB1 as the original computes it (MCTS.jl's DPW, Multilane.jl's qbmcts.jl, POMCPOW.jl's MaxUCB):
    ``ltn = log(total_n)`` with total_n the sum of the node's action visits, and while ``ltn <= 0`` (the node's
    first two selections) an unvisited action scores its initial q, 0, not +inf; with c = 0 every action scores
    its q (MCTS.jl).  Afterwards an unvisited action scores +inf (``c sqrt(ltn / 0)``).  Children are compared in
    the original's action order (core.params.ORIGINAL_RANK) and a tie keeps the first in that order (POMCPOW.jl's
    MaxUCB breaks ties at random; here they never draw, so the search's random stream is the default's).
    Issue 22 item 6."""
    start = nodes.first_action[node]
    stop = start + nodes.n_actions[node]
    total_n = 0
    for a in range(start, stop):
        total_n += acts.visits[a]
    ltn = math.log(total_n) if total_n > 0 else -math.inf
    best = start
    best_v = -math.inf
    best_rank = P.N_ACTIONS
    for a in range(start, stop):
        n = acts.visits[a]
        if (ltn <= 0.0 and n == 0) or c == 0.0:
            v = acts.q[a]
        elif n == 0:
            v = math.inf
        else:
            v = acts.q[a] + c * math.sqrt(ltn / n)
        rank = P.ORIGINAL_RANK[acts.action[a]]
        if v > best_v or (v == best_v and rank < best_rank):
            best_v = v
            best = a
            best_rank = rank
    return best


@internal_kernel
def widen(a: int, acts: Actions, k_pw: float, alpha: float) -> bool:
    """Progressive widening: a new child of action node a while #children <= k N(a)^alpha."""
    return acts.n_children[a] <= k_pw * acts.visits[a] ** alpha


@internal_kernel
def link_child(j: int, a: int, depth: int, reward: float, term: bool, nodes: Nodes, acts: Actions) -> None:
    """Make node j a new child of action node a with its transition's reward and terminal flag."""
    nodes.reward[j] = reward
    nodes.terminal[j] = term
    nodes.depth[j] = depth
    nodes.parent[j] = a
    nodes.next_sibling[j] = acts.first_child[a]
    acts.first_child[a] = j
    acts.n_children[a] += 1


@internal_kernel
def pick_child(a: int, nodes: Nodes, acts: Actions, rs: np.ndarray) -> int:
    """A child of action node a chosen uniformly at random."""
    pick = pcg64.integers(rs, acts.n_children[a])
    child = acts.first_child[a]
    for _ in range(pick):
        child = nodes.next_sibling[child]
    return child


@internal_kernel
def leaf_value(
    model: NamedTuple,
    s: np.ndarray,
    meta: np.ndarray,
    pv: np.ndarray,
    rs: np.ndarray,
    remaining: int,
    term: bool,
    j: int,
    collect: bool,
    ro: Rollouts,
    nr: int,
) -> tuple[float, int]:
    """Value of new leaf j with state (s, meta): 0 when terminal or at the depth limit, else a rollout of the
    remaining depth (recorded as rollout nr when collecting); returns (value, rollouts recorded)."""
    if term or remaining <= 0:
        return 0.0, nr
    k = nr if collect else 0
    if collect:
        ro.node[nr] = j
        nr += 1
    v = m_rollout(model, s, meta, pv, rs, remaining, collect, ro.x[k], ro.y[k], ro.ids[k], ro.dist[k], ro.time[k])
    return v, nr


@internal_kernel
def new_leaf(
    model: NamedTuple,
    j: int,
    a: int,
    d: int,
    plen: int,
    depth: int,
    pv: np.ndarray,
    rs: np.ndarray,
    info: np.ndarray,
    path_r: np.ndarray,
    nodes: Nodes,
    acts: Actions,
    collect: bool,
    ro: Rollouts,
    nr: int,
) -> tuple[float, int]:
    """End a walk at new node j, whose state (nodes.state[j], nodes.meta[j]) the transition of `info` reached from
    the walk's node at depth d through action node a: link j under a with that reward and terminal flag, value it
    (leaf_value, the remaining depth - d - 1 steps), count its first visit and record the reward as the walk's step
    plen in path_r.  Returns (the leaf's value, rollouts recorded)."""
    r = info[P.I_REWARD]
    term = info[P.I_TERM] != P.TERM_NONE
    link_child(j, a, d + 1, r, term, nodes, acts)
    v, nr = leaf_value(model, nodes.state[j], nodes.meta[j], pv, rs, depth - d - 1, term, j, collect, ro, nr)
    nodes.visits[j] += 1
    nodes.value_sum[j] += v
    path_r[plen] = r
    return v, nr


@internal_kernel
def backup(
    plen: int, leaf: float, gamma: float, path_a: np.ndarray, path_r: np.ndarray, nodes: Nodes, acts: Actions
) -> None:
    """Back the discounted return of one walk up its actions and their parent nodes."""
    q = leaf
    for i in range(plen - 1, -1, -1):
        q = path_r[i] + gamma * q
        a = path_a[i]
        acts.visits[a] += 1
        acts.q[a] += (q - acts.q[a]) / acts.visits[a]
        sn = acts.parent[a]
        nodes.visits[sn] += 1
        nodes.value_sum[sn] += q


@internal_kernel
def end_walk(
    node: int,
    created: bool,
    plen: int,
    leaf: float,
    gamma: float,
    path_a: np.ndarray,
    path_r: np.ndarray,
    nodes: Nodes,
    acts: Actions,
) -> None:
    """Finish a walk of plen steps that stopped at `node`: count the visit there (new_leaf counted a new leaf's)
    and back up the leaf value along the walk."""
    if not created:
        nodes.visits[node] += 1
    backup(plen, leaf, gamma, path_a, path_r, nodes, acts)


def belief_arrays(belief: object | None, capacity: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(particles (C, M, 8), cumulative weights (C, M), tracked (C,)) of a core.filters Belief for the searches."""
    if belief is None:
        return np.zeros((capacity, 1, P.N_THETA)), np.ones((capacity, 1)), np.zeros(capacity, dtype=np.bool_)
    return belief.theta, belief.cdf(), belief.ids >= 0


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


def root_of(nodes: Nodes, acts: Actions) -> tuple[int, np.ndarray, np.ndarray]:
    """root_decision of a finished search's arrays."""
    sl = slice(nodes.first_action[0], nodes.first_action[0] + nodes.n_actions[0])
    return root_decision(acts.visits[sl], acts.q[sl], acts.action[sl])


def make_decision(nodes: Nodes, acts: Actions, iterations: int, t0: float, tree: dict | None) -> Decision:
    """The Decision of a finished search: the root's best child, its action values and visits, and the tree."""
    action, q, n = root_of(nodes, acts)
    plan_ms = (time.perf_counter() - t0) * 1e3
    return Decision(action=action, plan_ms=plan_ms, iterations=iterations, q=q, n=n, tree=tree)


def tree_record(
    counts: tuple, nodes: Nodes, acts: Actions, ro: Rollouts, agg: np.ndarray, rollouts: bool
) -> dict[str, np.ndarray]:
    """The flat tree record (core.planners.tree) of a search's node and action arrays."""
    ns, na, nr = counts
    tree = assemble_tree(
        ns,
        na,
        nodes.state,
        nodes.meta,
        nodes.visits,
        nodes.value_sum,
        nodes.reward,
        nodes.depth,
        nodes.parent,
        acts.action,
        acts.parent,
        acts.visits,
        acts.q,
        agg,
    )
    if rollouts:
        tree.update(rollout_fields(nr, *ro))
    return tree
