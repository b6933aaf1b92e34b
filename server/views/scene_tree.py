"""The search tree a scene draws (the paper's Figure 1): every car's trajectory through the tree and the rollouts, in
the frame moving at the root ego speed, and value circles at the ego's action nodes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lanechange.core import params as P
from lanechange.core.planners.tree import KIND_ACTION, KIND_STATE
from lanechange.server.views.scene_colors import EGO_TREE_COLOR, agg_colors, value_colors
from lanechange.server.views.scene_road import lane_to_m

# Segment kinds (TreeDrawing.seg_kind).
SEG_TREE_EGO, SEG_TREE_OTHER, SEG_ROLLOUT_EGO, SEG_ROLLOUT_OTHER = range(4)
WEIGHT_MAX = 255  # seg_weight is uint8: the most visited tree edge of a tree gets this, a rollout 0


@dataclass
class TreeDrawing:
    """The lines and value circles of one tree."""

    seg_points: np.ndarray  # (S, 2, 2)
    seg_color: np.ndarray  # (S, 3) uint8
    seg_kind: np.ndarray  # (S,) int8, SEG_* constants
    value_points: np.ndarray  # (K, 2) ego action nodes
    value_color: np.ndarray  # (K, 3) uint8
    value: np.ndarray  # (K,) Q estimate
    value_visits: np.ndarray  # (K,)
    value_action: np.ndarray  # (K,) action index
    n_rollouts: int
    value_node: np.ndarray  # (K,) the tree node index of each value circle
    value_depth: np.ndarray  # (K,) its depth (root children: 0, in action steps from the root state)
    seg_weight: np.ndarray  # (S,) uint8: log visits of the action tried on a tree edge over the tree's most; 0 rollouts

    @classmethod
    def empty(cls) -> TreeDrawing:
        zi = np.zeros(0, dtype=np.int64)
        return cls(
            np.zeros((0, 2, 2)),
            np.zeros((0, 3), dtype=np.uint8),
            np.zeros(0, np.int8),
            np.zeros((0, 2)),
            np.zeros((0, 3), dtype=np.uint8),
            np.zeros(0),
            zi,
            zi,
            0,
            zi,
            zi,
            np.zeros(0, np.uint8),
        )


def tree_drawing(tree: dict[str, np.ndarray], max_segments: int) -> TreeDrawing:
    """Line segments of every car between consecutive state nodes and rollout steps, plus the value circles.

    `tree` is a flat tree record (core.planners.tree) with ``root_speed`` set (see :func:`tree_root_speed`)."""
    kind = np.asarray(tree["kind"])
    parent = np.asarray(tree["parent"]).astype(np.int64)
    x = np.asarray(tree["x"], dtype=np.float64)
    y = np.asarray(tree["y"], dtype=np.float64)
    ids = np.asarray(tree["ids"]).astype(np.int64)
    agg = np.asarray(tree.get("agg", np.full(x.shape, np.nan)), dtype=np.float64)
    dist = np.asarray(tree["dist"], dtype=np.float64)
    time = np.asarray(tree["time"], dtype=np.float64)
    n, C = x.shape
    v_e = float(tree["root_speed"]) if "root_speed" in tree else float("nan")
    d0, t0 = dist[0], time[0]

    def frame(xx: np.ndarray, dd: np.ndarray, tt: np.ndarray) -> np.ndarray:
        return xx + (dd - d0)[..., None] - v_e * (tt - t0)[..., None]

    xf = frame(x, dist, time)
    ym = lane_to_m(y)
    pts, cols, kinds, visits_of = [], [], [], []
    visits = np.asarray(tree["visits"])

    # Tree edges: state node s, its action parent a, the state grandparent g.
    s_nodes = np.nonzero((kind == KIND_STATE) & (parent >= 0))[0]
    if len(s_nodes):
        g_nodes = parent[parent[s_nodes]]
        ok = g_nodes >= 0
        s_nodes, g_nodes = s_nodes[ok], g_nodes[ok]
        same = (ids[s_nodes] == ids[g_nodes]) & (ids[s_nodes] >= 0)
        same &= np.isfinite(xf[s_nodes]) & np.isfinite(xf[g_nodes])
        ci, si = np.nonzero(same.T)  # car by car: close points in a row (compact_segments codes deltas)
        a = np.stack([xf[g_nodes[si], ci], ym[g_nodes[si], ci]], axis=-1)
        b = np.stack([xf[s_nodes[si], ci], ym[s_nodes[si], ci]], axis=-1)
        pts.append(np.stack([a, b], axis=1))
        col = agg_colors(agg[s_nodes[si], ci])
        col[ci == 0] = EGO_TREE_COLOR
        cols.append(col)
        kinds.append(np.where(ci == 0, SEG_TREE_EGO, SEG_TREE_OTHER).astype(np.int8))
        visits_of.append(visits[parent[s_nodes[si]]])  # N(h, a) of the action that led to the edge's end

    n_tree = sum(len(p) for p in pts)
    n_roll = 0
    if "rollout_node" in tree and len(tree["rollout_node"]) and max_segments > n_tree:
        rn = np.asarray(tree["rollout_node"]).astype(np.int64)
        rx = np.asarray(tree["rollout_x"], dtype=np.float64)
        ry = np.asarray(tree["rollout_y"], dtype=np.float64)
        rids = np.asarray(tree["rollout_ids"]).astype(np.int64)
        rxf = frame(rx, np.asarray(tree["rollout_dist"], dtype=np.float64), np.asarray(tree["rollout_time"]))
        px, py, pid = rxf, lane_to_m(ry), rids
        first = np.isfinite(rx[:, 0]) & np.isfinite(x[rn])
        if not np.allclose(rx[:, 0][first], x[rn][first]):
            # Rollouts start after their leaf: prepend the leaf so each line starts at its tree node.
            px = np.concatenate([xf[rn][:, None, :], rxf], axis=1)  # (r, D+1, C)
            py = np.concatenate([ym[rn][:, None, :], py], axis=1)
            pid = np.concatenate([ids[rn][:, None, :], rids], axis=1)
        ok = (pid[:, 1:] == pid[:, :-1]) & (pid[:, 1:] >= 0) & np.isfinite(px[:, 1:]) & np.isfinite(px[:, :-1])
        per = ok.reshape(len(rn), -1).sum(axis=1)
        budget = max_segments - n_tree
        keep = np.arange(len(rn))
        if per.sum() > budget and per.sum() > 0:
            # Evenly spaced rollouts, as many as fit.
            n_keep = max(1, int(len(rn) * budget / per.sum()))
            keep = np.unique(np.linspace(0, len(rn) - 1, n_keep).astype(np.int64))
        n_roll = len(keep)
        # Rollout by rollout, car by car, step by step: each trajectory's segments in a row (compact_segments codes
        # a point as the change from the one before).
        ri, ci, di = np.nonzero(ok[keep].transpose(0, 2, 1))
        ri = keep[ri]
        a = np.stack([px[ri, di, ci], py[ri, di, ci]], axis=-1)
        b = np.stack([px[ri, di + 1, ci], py[ri, di + 1, ci]], axis=-1)
        pts.append(np.stack([a, b], axis=1))
        # Colour: the behaviour sampled for the car at the leaf (grey for cars that entered during the rollout).
        leaf = rn[ri]
        leaf_agg = np.where(ids[leaf, ci] == pid[ri, di + 1, ci], agg[leaf, ci], np.nan)
        col = agg_colors(leaf_agg)
        col[ci == 0] = EGO_TREE_COLOR
        cols.append(col)
        kinds.append(np.where(ci == 0, SEG_ROLLOUT_EGO, SEG_ROLLOUT_OTHER).astype(np.int8))
        visits_of.append(np.zeros(len(ri)))

    if pts:
        seg_points = np.concatenate(pts)
        seg_color = np.concatenate(cols)
        seg_kind = np.concatenate(kinds)
        # Edge weight by visits (issue 29 item 1: the chosen path stands out), logarithmic as visits fall
        # geometrically with depth.
        lv = np.log1p(np.concatenate(visits_of).astype(np.float64))
        top = lv.max() if len(lv) else 0.0
        seg_weight = np.round(WEIGHT_MAX * lv / top).astype(np.uint8) if top > 0 else np.zeros(len(lv), np.uint8)
    else:
        seg_points = np.zeros((0, 2, 2))
        seg_color = np.zeros((0, 3), dtype=np.uint8)
        seg_kind = np.zeros(0, dtype=np.int8)
        seg_weight = np.zeros(0, dtype=np.uint8)

    # Value circles at ego action nodes: halfway between the parent state's ego and its children's mean ego.
    a_nodes = np.nonzero((kind == KIND_ACTION) & (parent >= 0))[0]
    value = np.asarray(tree["value"], dtype=np.float64)
    a_nodes = a_nodes[visits[a_nodes] > 0]
    vp = np.zeros((len(a_nodes), 2))
    if len(a_nodes):
        par = parent[a_nodes]
        start = np.stack([xf[par, 0], ym[par, 0]], axis=-1)
        child_sum = np.zeros((n, 2))
        child_cnt = np.zeros(n)
        ch = np.nonzero((kind == KIND_STATE) & (parent >= 0))[0]
        ch = ch[np.isfinite(xf[ch, 0])]
        np.add.at(child_sum, parent[ch], np.stack([xf[ch, 0], ym[ch, 0]], axis=-1))
        np.add.at(child_cnt, parent[ch], 1.0)
        has = child_cnt[a_nodes] > 0
        mean_child = np.where(has[:, None], child_sum[a_nodes] / np.maximum(child_cnt[a_nodes], 1)[:, None], start)
        vp = start + 0.5 * (mean_child - start)
        okp = np.all(np.isfinite(vp), axis=1)
        a_nodes, vp = a_nodes[okp], vp[okp]
    vals = value[a_nodes]
    if len(vals):
        lo, hi = np.nanmin(vals), np.nanmax(vals)
        t = (vals - lo) / (hi - lo) if hi > lo else np.full(len(vals), 0.5)
    else:
        t = vals
    vcol = value_colors(t)
    act = np.asarray(tree["action"]).astype(np.int64)[a_nodes]
    return TreeDrawing(
        seg_points,
        seg_color,
        seg_kind,
        vp,
        vcol,
        vals,
        visits[a_nodes].astype(np.int64),
        act,
        n_roll,
        a_nodes,
        np.asarray(tree["depth"]).astype(np.int64)[a_nodes],
        seg_weight,
    )


def tree_root_speed(tree: dict[str, np.ndarray]) -> float:
    """The ego speed at the tree's root, recovered exactly from a depth-1 child reached by a constant acceleration.

    The ego moves ``v dt + acc dt^2 / 2`` in a step, so ``v = (d_dist - acc dt^2 / 2) / dt`` for any non-brake action.
    NaN when the tree has no such child.
    """
    kind = np.asarray(tree["kind"])
    parent = np.asarray(tree["parent"]).astype(np.int64)
    depth = np.asarray(tree["depth"])
    s = np.nonzero((kind == KIND_STATE) & (depth == 1) & (parent >= 0))[0]
    if not len(s):
        return float("nan")
    a = np.asarray(tree["action"]).astype(np.int64)[parent[s]]
    ok = (a >= 0) & (a < P.BRAKE)
    if not ok.any():
        return float("nan")
    s, a = s[ok], a[ok]
    dt = np.asarray(tree["time"])[s] - tree["time"][0]
    dd = np.asarray(tree["dist"])[s] - tree["dist"][0]
    good = np.isfinite(dt) & (dt > 0) & np.isfinite(dd)
    if not good.any():
        return float("nan")
    v = (dd[good] - P.ACTION_ACC[a[good]] * dt[good] ** 2 / 2.0) / dt[good]
    return float(np.median(v))
