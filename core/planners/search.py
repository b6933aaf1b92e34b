"""Tree storage and bookkeeping shared by MCTS-DPW and POMCPOW: flat node and action arrays, linking a new child,
picking an existing one, backing up a walk (SPEC §7)."""

from __future__ import annotations

import numpy as np

from core import params as P
from core.jit import kernel

# Node tuple: states (cap, NF, C), metas, visits, value sums, edge rewards, terminal flags, depths, parent action,
# next sibling, first action, action count.
N_S, N_M, N_N, N_V, N_R, N_TERM, N_DEPTH, N_PARENT, N_NEXT, N_ASTART, N_ACOUNT = range(11)
# Action tuple: action index, acceleration, lateral, parent node, visits, mean value, child count, first child.
A_ACTION, A_ACC, A_LAT, A_PARENT, A_N, A_Q, A_NCHILD, A_HEAD = range(8)


@kernel
def alloc_nodes(cap: int, NF: int, C: int):
    """Storage for cap state (or observation) nodes; an unexpanded node has action count -1."""
    return (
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
def alloc_actions(cap: int):
    """Storage for cap action nodes."""
    return (
        np.zeros(cap, dtype=np.int64),
        np.zeros(cap),
        np.zeros(cap, dtype=np.int64),
        np.zeros(cap, dtype=np.int64),
        np.zeros(cap, dtype=np.int64),
        np.zeros(cap),
        np.zeros(cap, dtype=np.int64),
        np.full(cap, -1, dtype=np.int64),
    )


@kernel
def link_child(
    j: int,
    a: int,
    depth: int,
    reward: float,
    term: bool,
    s_reward: np.ndarray,
    s_term: np.ndarray,
    s_depth: np.ndarray,
    s_parent: np.ndarray,
    s_next: np.ndarray,
    a_head: np.ndarray,
    a_nchild: np.ndarray,
) -> None:
    """Make node j a new child of action node a with its transition's reward and terminal flag."""
    s_reward[j] = reward
    s_term[j] = term
    s_depth[j] = depth
    s_parent[j] = a
    s_next[j] = a_head[a]
    a_head[a] = j
    a_nchild[a] += 1


@kernel
def pick_child(a: int, a_nchild: np.ndarray, a_head: np.ndarray, s_next: np.ndarray, rng: np.random.Generator) -> int:
    """A child of action node a chosen uniformly at random."""
    pick = rng.integers(0, a_nchild[a])
    child = a_head[a]
    for _ in range(pick):
        child = s_next[child]
    return child


@kernel
def backup(
    plen: int,
    leaf: float,
    gamma: float,
    path_a: np.ndarray,
    path_r: np.ndarray,
    a_N: np.ndarray,
    a_Q: np.ndarray,
    a_parent: np.ndarray,
    s_N: np.ndarray,
    s_V: np.ndarray,
) -> None:
    """Back the discounted return of one walk up its actions and their parent nodes."""
    q = leaf
    for i in range(plen - 1, -1, -1):
        q = path_r[i] + gamma * q
        a = path_a[i]
        a_N[a] += 1
        a_Q[a] += (q - a_Q[a]) / a_N[a]
        sn = a_parent[a]
        s_N[sn] += 1
        s_V[sn] += q
