"""One scene description, built from a state, a decision record and a belief, that feeds every view.

The viser live view, the rerun recordings and the browser canvas all draw a :class:`Scene`, so they never disagree.
A scene holds plain numpy arrays only, in metres:

- ``x`` along the road in the 100 m section frame (the ego sits at ``x = 50``);
- ``y`` across the road, ``y = (lane - 1) * LANE_WIDTH`` (lane 1, the ego's start, at ``y = 0``; lane 4 at 12 m);
- ``z`` up (only the 3-D particle columns use it).

Tree trajectories (the paper's Figure 1) are drawn in the frame moving at the root ego speed ``v_e``:
``x_frame = x + (dist - dist_root) - v_e * (time - time_root)`` (see core.planners.tree), so a trajectory that goes
backwards is a car that will be slower than the ego is now.  White lines are ego trajectories; other cars' lines take
the colour of the behaviour sampled for that car at that node (blue timid, red aggressive); small circles at the ego's
action nodes go from red (low value) to green (high value).

The step index ``k`` of a scene means: the state ``s_k`` the planner saw, the decision it made there (with its tree)
and the belief it planned with.  Use :func:`step_with_scene` to advance an episode and get the scene of the step that
was just taken.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core import params as P
from core.copula import aggressiveness, theta_to_u
from core.planners.tree import KIND_ACTION, KIND_STATE
from core.settings import ModelSettings
from core.state import State

LANE_WIDTH = 4.0
CAR_WIDTH = 2.0
DASH_LENGTH = 3.0
DASH_PERIOD = 12.0
ROAD_MARGIN = 60.0  # the road is drawn this far before and after the 100 m section
PARTICLE_BASE_Z = 2.5  # particle columns start this high above a car (metres) ...
PARTICLE_HEIGHT = 6.0  # ... and aggressiveness 1 sits this much higher
DEFAULT_PARTICLES_PER_CAR = 64
DEFAULT_MAX_SEGMENTS = 20_000

EGO_COLOR = np.array([40, 200, 80], dtype=np.uint8)
EGO_TREE_COLOR = np.array([255, 255, 255], dtype=np.uint8)
UNKNOWN_COLOR = np.array([150, 150, 150], dtype=np.uint8)
TIMID_COLOR = np.array([40, 110, 255], dtype=np.float64)
AGGRESSIVE_COLOR = np.array([235, 40, 40], dtype=np.float64)

# Segment kinds (Scene.seg_kind).
SEG_TREE_EGO, SEG_TREE_OTHER, SEG_ROLLOUT_EGO, SEG_ROLLOUT_OTHER = range(4)


def agg_colors(agg: np.ndarray) -> np.ndarray:
    """Blue (timid, 0) to red (aggressive, 1) as uint8 RGB; NaN gives grey."""
    a = np.asarray(agg, dtype=np.float64)
    t = np.clip(np.nan_to_num(a, nan=0.5), 0.0, 1.0)[..., None]
    rgb = (1.0 - t) * TIMID_COLOR + t * AGGRESSIVE_COLOR
    out = np.round(rgb).astype(np.uint8)
    out[~np.isfinite(a)] = UNKNOWN_COLOR
    return out


def value_colors(t: np.ndarray) -> np.ndarray:
    """Red (0) through yellow (0.5) to green (1) as uint8 RGB."""
    t = np.clip(np.nan_to_num(np.asarray(t, dtype=np.float64), nan=0.0), 0.0, 1.0)
    r = np.where(t < 0.5, 230.0, 230.0 * (1.0 - t) * 2.0)
    g = np.where(t < 0.5, 200.0 * t * 2.0, 200.0)
    b = np.full_like(t, 40.0)
    return np.round(np.stack([r, g, b], axis=-1)).astype(np.uint8)


def lane_to_m(lane: np.ndarray | float) -> np.ndarray:
    """Lateral position in metres of a (fractional) lane index."""
    return (np.asarray(lane, dtype=np.float64) - 1.0) * LANE_WIDTH


@dataclass
class ParticleSet:
    """Per-car belief particles, subsampled for drawing: aggressiveness samples and the true value per car."""

    slot: np.ndarray  # (P,) int: state slot of each particle
    agg: np.ndarray  # (P,) aggressiveness of the particle in [0, 1]
    weight: np.ndarray  # (P,) weight within its car (each car's weights sum to 1)
    car_slot: np.ndarray  # (K,) slots with a belief
    car_mean: np.ndarray  # (K,) posterior mean aggressiveness
    car_std: np.ndarray  # (K,) posterior standard deviation
    car_true: np.ndarray  # (K,) true aggressiveness (NaN when unknown)
    kind: str = ""

    @classmethod
    def empty(cls) -> ParticleSet:
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return cls(zi, z, z, zi, z, z, z)

    def __len__(self) -> int:
        return len(self.slot)


def belief_particles(
    belief: Any, state: State, settings: ModelSettings, per_car: int = DEFAULT_PARTICLES_PER_CAR
) -> ParticleSet:
    """Subsample each tracked car's weighted particles (systematic resampling with a fixed offset: deterministic).

    `belief` is a core.filters.Belief (``ids``, ``weights`` (C, M), ``theta`` (C, M, 8), ``u`` (C, M) for the
    aggressiveness filter, ``kind``) or None.  Cars whose filter tracks another id than the state's are skipped.
    """
    if belief is None or not hasattr(belief, "weights") or not hasattr(belief, "ids"):
        return ParticleSet.empty()
    ids = np.asarray(belief.ids)
    weights = np.asarray(belief.weights)
    kind = str(getattr(belief, "kind", ""))
    b_settings = getattr(belief, "settings", settings)
    slots, aggs, ws = [], [], []
    car_slot, car_mean, car_std, car_true = [], [], [], []
    state_ids = state.ids
    present = state.present
    true_agg = aggressiveness(state.theta, settings)
    for c in range(1, min(len(ids), state.capacity)):
        if ids[c] < 0 or not present[c] or ids[c] != state_ids[c]:
            continue
        w = weights[c]
        total = float(w.sum())
        if not np.isfinite(total) or total <= 0.0:
            continue
        w = w / total
        if kind == "aggressiveness" and hasattr(belief, "u"):
            a = np.asarray(belief.u[c], dtype=np.float64)
        else:
            a = theta_to_u(np.asarray(belief.theta[c]), b_settings).mean(axis=-1)
        a = np.clip(a, 0.0, 1.0)
        mean = float(w @ a)
        std = float(np.sqrt(max(float(w @ (a - mean) ** 2), 0.0)))
        cdf = np.cumsum(w)
        cdf[-1] = 1.0
        pick = np.searchsorted(cdf, (np.arange(per_car) + 0.5) / per_car)
        slots.append(np.full(per_car, c, dtype=np.int64))
        aggs.append(a[pick])
        ws.append(np.full(per_car, 1.0 / per_car))
        car_slot.append(c)
        car_mean.append(mean)
        car_std.append(std)
        t = float(true_agg[c])
        car_true.append(t if np.isfinite(t) else np.nan)
    if not slots:
        return ParticleSet.empty()
    return ParticleSet(
        np.concatenate(slots),
        np.concatenate(aggs),
        np.concatenate(ws),
        np.array(car_slot, dtype=np.int64),
        np.array(car_mean),
        np.array(car_std),
        np.array(car_true),
        kind,
    )


@dataclass
class Scene:
    """Everything a view draws for one step, as plain arrays (units: metres, see the module docstring)."""

    step: int
    time: float
    distance: float
    ego_speed: float
    # Road: solid edges, lane lines (dashed, offset by the distance travelled so they move past the ego).
    road_x: tuple[float, float]
    road_edges: np.ndarray  # (2, 2, 2) two solid edge lines
    lane_dashes: np.ndarray  # (D, 2, 2)
    target_lane_y: float
    # Cars (index 0 is the ego).
    car_slot: np.ndarray  # (N,)
    car_id: np.ndarray  # (N,)
    car_center: np.ndarray  # (N, 2)
    car_size: np.ndarray  # (N, 2)
    car_color: np.ndarray  # (N, 3) uint8
    car_agg: np.ndarray  # (N,) true aggressiveness (NaN for the ego)
    car_speed: np.ndarray  # (N,)
    car_label: list[str]
    # Search tree and rollouts in the ego-speed frame.
    seg_points: np.ndarray  # (S, 2, 2)
    seg_color: np.ndarray  # (S, 3) uint8
    seg_kind: np.ndarray  # (S,) int8, SEG_* constants
    value_points: np.ndarray  # (K, 2) ego action nodes
    value_color: np.ndarray  # (K, 3) uint8
    value: np.ndarray  # (K,) Q estimate
    value_visits: np.ndarray  # (K,)
    value_action: np.ndarray  # (K,) action index
    # Belief particles: 3-D columns above the cars and a 2-D strip along each car (x = agg over the car's length).
    particles: ParticleSet
    part_points3: np.ndarray  # (P, 3)
    part_points2: np.ndarray  # (P, 2)
    part_color: np.ndarray  # (P, 3) uint8
    true_points3: np.ndarray  # (K, 3) the true aggressiveness in each column
    true_points2: np.ndarray  # (K, 2)
    true_color: np.ndarray  # (K, 3)
    # Decision and step outcome.
    action: int = -1
    action_name: str = ""
    plan_ms: float = float("nan")
    iterations: int = 0
    q: np.ndarray = field(default_factory=lambda: np.full(P.N_ACTIONS, np.nan))
    reward: float = 0.0
    unsafe: bool = False
    hard_brakes: int = 0
    terminal: str = ""
    n_nodes: int = 0
    n_rollouts: int = 0
    # The cars at the tree's root; `tree_from_previous` when they are not `state` (the tree was planned one step ago).
    ghost_center: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    ghost_slot: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    tree_from_previous: bool = False

    @property
    def n_cars(self) -> int:
        return len(self.car_slot)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready copy (lists; NaN becomes None)."""
        out: dict[str, Any] = {}
        for key, val in self.__dict__.items():
            if isinstance(val, ParticleSet):
                out[key] = {k: _jsonable(v) for k, v in val.__dict__.items()}
            else:
                out[key] = _jsonable(val)
        return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        if v.dtype.kind == "f":
            obj = np.round(v, 3).astype(object)
            obj[~np.isfinite(v)] = None
            return obj.tolist()
        return v.tolist()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def road_geometry(settings: ModelSettings, distance: float) -> tuple[tuple[float, float], np.ndarray, np.ndarray]:
    """Solid road edges and dashed lane lines; dashes are fixed on the ground, so they slide back as the ego drives."""
    x0, x1 = -ROAD_MARGIN, settings.scene_length + ROAD_MARGIN
    y_lo = -LANE_WIDTH / 2
    y_hi = (settings.n_lanes - 0.5) * LANE_WIDTH
    edges = np.array([[[x0, y_lo], [x1, y_lo]], [[x0, y_hi], [x1, y_hi]]])
    # Ground coordinate of section x is x + distance - ego_x; dashes start at ground multiples of DASH_PERIOD.
    offset = -((distance - settings.ego_x) % DASH_PERIOD)
    starts = np.arange(x0 + offset, x1, DASH_PERIOD)
    dashes = []
    for k in range(1, settings.n_lanes):
        yk = (k - 0.5) * LANE_WIDTH
        for s in starts:
            a, b = max(s, x0), min(s + DASH_LENGTH, x1)
            if b > a:
                dashes.append([[a, yk], [b, yk]])
    return (x0, x1), edges, np.array(dashes).reshape(-1, 2, 2)


def _tree_segments(
    tree: dict[str, np.ndarray], max_segments: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Line segments of every car between consecutive state nodes and rollout steps, plus the value circles."""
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
    pts, cols, kinds = [], [], []

    # Tree edges: state node s, its action parent a, the state grandparent g.
    s_nodes = np.nonzero((kind == KIND_STATE) & (parent >= 0))[0]
    if len(s_nodes):
        g_nodes = parent[parent[s_nodes]]
        ok = g_nodes >= 0
        s_nodes, g_nodes = s_nodes[ok], g_nodes[ok]
        same = (ids[s_nodes] == ids[g_nodes]) & (ids[s_nodes] >= 0)
        same &= np.isfinite(xf[s_nodes]) & np.isfinite(xf[g_nodes])
        si, ci = np.nonzero(same)
        a = np.stack([xf[g_nodes[si], ci], ym[g_nodes[si], ci]], axis=-1)
        b = np.stack([xf[s_nodes[si], ci], ym[s_nodes[si], ci]], axis=-1)
        pts.append(np.stack([a, b], axis=1))
        col = agg_colors(agg[s_nodes[si], ci])
        col[ci == 0] = EGO_TREE_COLOR
        cols.append(col)
        kinds.append(np.where(ci == 0, SEG_TREE_EGO, SEG_TREE_OTHER).astype(np.int8))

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
        ri, di, ci = np.nonzero(ok[keep])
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

    if pts:
        seg_points = np.concatenate(pts)
        seg_color = np.concatenate(cols)
        seg_kind = np.concatenate(kinds)
    else:
        seg_points = np.zeros((0, 2, 2))
        seg_color = np.zeros((0, 3), dtype=np.uint8)
        seg_kind = np.zeros(0, dtype=np.int8)

    # Value circles at ego action nodes: halfway between the parent state's ego and its children's mean ego.
    a_nodes = np.nonzero((kind == KIND_ACTION) & (parent >= 0))[0]
    visits = np.asarray(tree["visits"])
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
    return seg_points, seg_color, seg_kind, vp, vcol, vals, visits[a_nodes].astype(np.int64), act, n_roll


def build_scene(
    state: State,
    decision: Any = None,
    belief: Any = None,
    settings: ModelSettings | None = None,
    *,
    step: int | None = None,
    record: Any = None,
    max_segments: int = DEFAULT_MAX_SEGMENTS,
    particles_per_car: int = DEFAULT_PARTICLES_PER_CAR,
) -> Scene:
    """The scene of state `state` with the decision made there, the belief it used and the step outcome `record`.

    `decision` is a core.planners.Decision or None; its ``tree`` (flat arrays, core.planners.tree) may be None.
    `belief` is a core.filters.Belief, an already extracted :class:`ParticleSet`, or None.
    `record` is the core.episode.StepRecord of the step taken from `state` (reward, unsafe, terminal) or None.
    """
    settings = settings or ModelSettings()
    idx = np.nonzero(state.present)[0]
    xs, ys, vs = state.x[idx], state.y[idx], state.v[idx]
    true_agg = aggressiveness(state.theta[idx], settings)
    true_agg[idx == 0] = np.nan
    car_color = agg_colors(true_agg)
    car_color[idx == 0] = EGO_COLOR
    ids = state.ids[idx]
    labels = ["ego" if s == 0 else f"#{i}" for s, i in zip(idx, ids, strict=True)]
    road_x, edges, dashes = road_geometry(settings, state.distance)

    empty2 = np.zeros((0, 2))
    seg_points, seg_color, seg_kind = np.zeros((0, 2, 2)), np.zeros((0, 3), dtype=np.uint8), np.zeros(0, np.int8)
    vp, vcol, vals = empty2, np.zeros((0, 3), dtype=np.uint8), np.zeros(0)
    vvis, vact = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    n_nodes = n_roll = 0
    ghost_center, ghost_slot = empty2, np.zeros(0, dtype=np.int64)
    tree_from_previous = False
    tree = getattr(decision, "tree", None) if decision is not None else None
    if tree is not None and len(tree.get("kind", ())) > 0:
        tree = dict(tree)
        tree.setdefault("root_speed", _root_speed(tree, state))
        seg_points, seg_color, seg_kind, vp, vcol, vals, vvis, vact, n_roll = _tree_segments(tree, max_segments)
        n_nodes = len(tree["kind"])
        # The cars where the tree starts (its root state); they differ from `state` when it is the next state.
        rx, ry, rid = np.asarray(tree["x"])[0], np.asarray(tree["y"])[0], np.asarray(tree["ids"])[0]
        gs = np.nonzero((rid >= 0) & np.isfinite(rx))[0]
        ghost_slot = gs.astype(np.int64)
        ghost_center = np.column_stack([rx[gs], lane_to_m(ry[gs])])
        same = len(gs) == len(idx) and np.array_equal(rid[gs], ids) and np.allclose(ghost_center[:, 0], xs)
        tree_from_previous = not same

    ps = belief if isinstance(belief, ParticleSet) else belief_particles(belief, state, settings, particles_per_car)
    slot_pos = {int(s): (float(state.x[s]), float(lane_to_m(state.y[s]))) for s in idx}
    if len(ps):
        base = np.array([slot_pos.get(int(s), (np.nan, np.nan)) for s in ps.slot]).reshape(-1, 2)
        p3 = np.column_stack([base, PARTICLE_BASE_Z + PARTICLE_HEIGHT * ps.agg])
        p2 = np.column_stack([base[:, 0] + settings.l_car * (ps.agg - 0.5), base[:, 1] + 0.75 * CAR_WIDTH])
        cbase = np.array([slot_pos.get(int(s), (np.nan, np.nan)) for s in ps.car_slot]).reshape(-1, 2)
        t3 = np.column_stack([cbase, PARTICLE_BASE_Z + PARTICLE_HEIGHT * np.nan_to_num(ps.car_true, nan=0.5)])
        t2 = np.column_stack(
            [cbase[:, 0] + settings.l_car * (np.nan_to_num(ps.car_true, nan=0.5) - 0.5), cbase[:, 1] + 0.75 * CAR_WIDTH]
        )
        pcol = agg_colors(ps.agg)
        tcol = np.full((len(ps.car_slot), 3), 255, dtype=np.uint8)
    else:
        p3, p2, t3, t2 = np.zeros((0, 3)), empty2, np.zeros((0, 3)), empty2
        pcol, tcol = np.zeros((0, 3), dtype=np.uint8), np.zeros((0, 3), dtype=np.uint8)

    scene = Scene(
        step=state.steps if step is None else int(step),
        time=state.time,
        distance=state.distance,
        ego_speed=float(state.v[0]),
        road_x=road_x,
        road_edges=edges,
        lane_dashes=dashes,
        target_lane_y=float(lane_to_m(settings.target_lane)),
        car_slot=idx.astype(np.int64),
        car_id=ids,
        car_center=np.column_stack([xs, lane_to_m(ys)]),
        car_size=np.tile([settings.l_car, CAR_WIDTH], (len(idx), 1)).astype(np.float64),
        car_color=car_color,
        car_agg=true_agg,
        car_speed=vs.copy(),
        car_label=labels,
        seg_points=seg_points,
        seg_color=seg_color,
        seg_kind=seg_kind,
        value_points=vp,
        value_color=vcol,
        value=vals,
        value_visits=vvis,
        value_action=vact,
        particles=ps,
        part_points3=p3,
        part_points2=p2,
        part_color=pcol,
        true_points3=t3,
        true_points2=t2,
        true_color=tcol,
        n_nodes=n_nodes,
        n_rollouts=n_roll,
        ghost_center=ghost_center,
        ghost_slot=ghost_slot,
        tree_from_previous=tree_from_previous,
    )
    if decision is not None:
        scene.action = int(decision.action)
        scene.action_name = P.ACTION_NAMES[int(decision.action)]
        scene.plan_ms = float(decision.plan_ms)
        scene.iterations = int(decision.iterations)
        scene.q = np.asarray(decision.q, dtype=np.float64).copy()
    if record is not None:
        scene.reward = float(record.reward)
        scene.unsafe = bool(record.unsafe)
        scene.hard_brakes = int(record.hard_brakes)
        scene.terminal = str(record.terminal)
    return scene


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


def _root_speed(tree: dict[str, np.ndarray], state: State) -> float:
    """The ego speed at the tree's root (the state the decision was made in); the state's when not recoverable."""
    v = tree_root_speed(tree)
    return v if np.isfinite(v) else float(state.v[0])


def step_with_scene(episode: Any, **kwargs: Any) -> tuple[Any, Scene]:
    """Advance `episode` (core.episode.Episode) one step; return the step record and the scene of that step.

    The scene shows the state the planner saw, its decision and tree, and the belief it planned with (particles are
    extracted before the step, because the filter updates in place).
    """
    pre = episode.state.copy()
    settings = episode.world.settings
    ps = belief_particles(episode.belief, pre, settings, kwargs.pop("particles_per_car", DEFAULT_PARTICLES_PER_CAR))
    k = episode.steps
    rec = episode.step()
    scene = build_scene(pre, episode.last_decision, ps, settings, step=k, record=rec, **kwargs)
    return rec, scene


def final_scene(episode: Any, **kwargs: Any) -> Scene:
    """The scene of the episode's current state with no decision yet (e.g. the terminal state or before step 0)."""
    settings = episode.world.settings
    return build_scene(episode.state, None, episode.belief, settings, step=episode.steps, **kwargs)
