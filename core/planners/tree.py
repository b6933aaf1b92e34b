"""Search trees as flat arrays with integer node ids (the mctx layout), cheap to serialise and only read by views.

A tree record (``Decision.tree``) is a dict of numpy arrays, ``n`` nodes in all, node 0 the root:

- ``kind``   int8  (n,)  0 = state node (MDP) or observation node (POMCPOW), 1 = action node
- ``parent`` int32 (n,)  parent node id, -1 at the root
- ``action`` int8  (n,)  action index (core.params.ACTION_NAMES) of an action node; at a state node, its parent's
- ``visits`` int32 (n,)  visit count
- ``value``  float64 (n,) mean value estimate (Q at action nodes, mean return at state nodes)
- ``depth``  int16 (n,)  steps below the root (an action node has its parent state node's depth)
- ``reward`` float64 (n,) reward of the transition into a state node (0 at the root and action nodes)
- ``x``, ``y``, ``v`` float64 (n, C): the cars' section positions and speeds at state nodes (NaN where absent and
  at action nodes)
- ``ids``    int64 (n, C): car ids at state nodes (-1 where absent)
- ``agg``    float64 (n, C): aggressiveness in [0, 1] of the behaviour sampled for each car at that node
- ``dist``, ``time`` float64 (n,): ego distance travelled and time at state nodes

Rollouts (only when collect_rollouts): ``rollout_node`` int32 (r,) the new leaf each rollout valued, and per rollout
step ``rollout_x``, ``rollout_y`` (r, D, C), ``rollout_ids`` (r, D, C), ``rollout_dist``, ``rollout_time`` (r, D)
with NaN / -1 padding after a rollout ends.  POMCPOW trees add ``particle_mean`` and ``particle_std`` (n, C): the
mean and standard deviation of each car's aggressiveness over an observation node's weighted particles.

Positions in the frame moving at the root ego speed v_e (Figure 1 of the paper):
``x_frame = x + (dist - dist_root) - v_e * (time - time_root)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

CLEAN_CHUNK = 16384
"""Scalars per numpy-to-list conversion in tree_to_json (about a millisecond each)."""

KIND_STATE = 0
KIND_ACTION = 1


def tree_to_json(tree: dict[str, np.ndarray], max_nodes: int | None = None, max_depth: int | None = None) -> dict:
    """JSON-ready copy of a tree record, cut to the first max_nodes nodes and max_depth levels (ids stay valid)."""
    n = len(tree["kind"])
    keep = np.ones(n, dtype=bool)
    if max_depth is not None:
        keep &= tree["depth"] <= max_depth
    if max_nodes is not None:
        keep &= np.arange(n) < max_nodes
    out: dict[str, Any] = {"n_nodes": int(keep.sum()), "n_total": n}
    ids = np.nonzero(keep)[0]
    for key, arr in tree.items():
        if key.startswith("rollout"):
            continue
        a = np.asarray(arr)[ids]
        out[key] = _clean(a)
    out["node_id"] = ids.tolist()
    if "rollout_node" in tree:
        sel = np.isin(tree["rollout_node"], ids)
        for key, arr in tree.items():
            if key.startswith("rollout"):
                out[key] = _clean(np.asarray(arr)[sel])
    return out


def _clean(a: np.ndarray) -> list:
    """Lists with NaN / inf replaced by None (valid JSON), converted CLEAN_CHUNK scalars at a time: one call on a
    decision's rollouts (450 000 floats) held the GIL for up to 140 ms, while the service's event loop waited."""
    if a.ndim == 0 or a.size <= CLEAN_CHUNK:
        return _clean_block(a)
    rows = max(1, CLEAN_CHUNK // max(1, a.size // len(a)))
    return [row for i in range(0, len(a), rows) for row in _clean_block(a[i : i + rows])]


def _clean_block(a: np.ndarray) -> list:
    """_clean of one block, in one numpy call."""
    if a.dtype.kind == "f":
        obj = a.astype(object)
        obj[~np.isfinite(a)] = None
        return obj.tolist()
    return a.tolist()


def assemble_tree(
    ns: int,
    na: int,
    S: np.ndarray,
    SM: np.ndarray,
    s_N: np.ndarray,
    s_V: np.ndarray,
    s_reward: np.ndarray,
    s_depth: np.ndarray,
    s_parent: np.ndarray,
    a_action: np.ndarray,
    a_parent: np.ndarray,
    a_N: np.ndarray,
    a_Q: np.ndarray,
    agg: np.ndarray,
) -> dict[str, np.ndarray]:
    """Flat tree record from a search's node arrays: state nodes keep ids 0..ns-1, action node i becomes ns + i."""
    from lanechange.core import params as P

    n = ns + na
    C = S.shape[2]
    kind = np.concatenate([np.full(ns, KIND_STATE, np.int8), np.full(na, KIND_ACTION, np.int8)])
    sp = s_parent[:ns].astype(np.int64)
    parent = np.concatenate([np.where(sp >= 0, sp + ns, -1), a_parent[:na]]).astype(np.int32)
    act = np.concatenate([np.where(sp >= 0, a_action[np.maximum(sp, 0)], -1), a_action[:na]]).astype(np.int8)
    visits = np.concatenate([s_N[:ns], a_N[:na]]).astype(np.int32)
    value = np.concatenate([s_V[:ns] / np.maximum(s_N[:ns], 1), a_Q[:na]])
    depth = np.concatenate([s_depth[:ns], s_depth[a_parent[:na]]]).astype(np.int16)
    reward = np.concatenate([s_reward[:ns], np.zeros(na)])
    pres = S[:ns, P.PRES] > 0.5
    x = np.full((n, C), np.nan)
    y = np.full((n, C), np.nan)
    v = np.full((n, C), np.nan)
    ids = np.full((n, C), -1, dtype=np.int64)
    ag = np.full((n, C), np.nan)
    x[:ns] = np.where(pres, S[:ns, P.X], np.nan)
    y[:ns] = np.where(pres, S[:ns, P.Y], np.nan)
    v[:ns] = np.where(pres, S[:ns, P.V], np.nan)
    ids[:ns] = np.where(pres, S[:ns, P.ID], -1).astype(np.int64)
    ag[:ns] = np.where(pres, agg, np.nan)
    dist = np.concatenate([SM[:ns, P.M_DIST], np.full(na, np.nan)])
    time = np.concatenate([SM[:ns, P.M_TIME], np.full(na, np.nan)])
    return {
        "kind": kind,
        "parent": parent,
        "action": act,
        "visits": visits,
        "value": value,
        "depth": depth,
        "reward": reward,
        "x": x,
        "y": y,
        "v": v,
        "ids": ids,
        "agg": ag,
        "dist": dist,
        "time": time,
    }


def rollout_fields(
    nr: int,
    ro_node: np.ndarray,
    ro_x: np.ndarray,
    ro_y: np.ndarray,
    ro_id: np.ndarray,
    ro_dist: np.ndarray,
    ro_time: np.ndarray,
) -> dict[str, np.ndarray]:
    """The rollout_* entries of a tree record from a search's first nr rollout rows."""
    return {
        "rollout_node": ro_node[:nr].astype(np.int32),
        "rollout_x": ro_x[:nr],
        "rollout_y": ro_y[:nr],
        "rollout_ids": ro_id[:nr],
        "rollout_dist": ro_dist[:nr],
        "rollout_time": ro_time[:nr],
    }
