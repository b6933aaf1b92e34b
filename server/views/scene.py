"""One scene description, built from a state, a decision record and a belief, that feeds every view.

What it draws lives beside it: the road in :mod:`server.views.scene_road`, the search tree in
:mod:`server.views.scene_tree`, the belief particles in :mod:`server.views.scene_belief` and the colours in
:mod:`server.views.scene_colors`; this module assembles them into a :class:`Scene`.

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

import base64
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lanechange.core import params as P
from lanechange.core.copula import aggressiveness
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State
from lanechange.server.views.scene_belief import (
    DEFAULT_PARTICLES_PER_CAR,
    PARTICLE_BASE_Z,
    PARTICLE_HEIGHT,
    ParticleSet,
    belief_particles,
    place_particles,
)
from lanechange.server.views.scene_colors import EGO_COLOR, EGO_TREE_COLOR, agg_colors, value_colors
from lanechange.server.views.scene_road import CAR_WIDTH, LANE_WIDTH, lane_to_m, road_geometry
from lanechange.server.views.scene_tree import (
    SEG_ROLLOUT_EGO,
    SEG_ROLLOUT_OTHER,
    SEG_TREE_EGO,
    SEG_TREE_OTHER,
    TreeDrawing,
    tree_drawing,
    tree_root_speed,
)

# The names the views and tests draw with, importable from this one module.
__all__ = [
    "CAR_WIDTH",
    "DEFAULT_MAX_SEGMENTS",
    "DEFAULT_PARTICLES_PER_CAR",
    "EGO_COLOR",
    "EGO_TREE_COLOR",
    "LANE_WIDTH",
    "PARTICLE_BASE_Z",
    "PARTICLE_HEIGHT",
    "SEG_ROLLOUT_EGO",
    "SEG_ROLLOUT_OTHER",
    "SEG_TREE_EGO",
    "SEG_TREE_OTHER",
    "ParticleSet",
    "Scene",
    "agg_colors",
    "belief_particles",
    "build_scene",
    "final_scene",
    "lane_to_m",
    "road_geometry",
    "step_with_scene",
    "tree_root_speed",
    "value_colors",
]

DEFAULT_MAX_SEGMENTS = 20_000
SEGMENT_SCALE = 0.1  # metres per unit of the compact segment points
SEGMENT_FIELDS = ("seg_points", "seg_color", "seg_kind", "seg_weight")  # one array each, cut and packed together
DELTA_ESCAPE = int(np.iinfo(np.int8).min)  # a point delta that does not fit int8 (see compact_segments)
JSON_DECIMALS = 2  # metres and m/s to the centimetre: finer than a pixel at any drawn range, and lean JSON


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
    seg_weight: np.ndarray  # (S,) uint8, a tree edge's visits (scene_tree.WEIGHT_MAX: the most visited), 0 rollouts
    value_points: np.ndarray  # (K, 2) ego action nodes
    value_color: np.ndarray  # (K, 3) uint8
    value: np.ndarray  # (K,) Q estimate
    value_visits: np.ndarray  # (K,)
    value_action: np.ndarray  # (K,) action index
    value_node: np.ndarray  # (K,) tree node index of each value circle
    value_depth: np.ndarray  # (K,) depth of that node in the tree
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

    def to_json(self, max_segments: int | None = None, compact: bool = False) -> dict[str, Any]:
        """JSON-ready copy (lists; NaN becomes None), with at most `max_segments` segments (tree segments first,
        then evenly spaced rollout segments).

        `compact` sends the segments, by far the largest part, as one ``segments`` object of base64 typed arrays
        instead of nested lists (see :func:`compact_segments`): about a fifth of the bytes and no per-number work."""
        out: dict[str, Any] = {"segments_dropped": 0}  # how many the cap left out (the UI's caption says so)
        fields = dict(self.__dict__)
        if max_segments is not None and len(self.seg_kind) > max_segments:
            tree = np.nonzero(self.seg_kind < SEG_ROLLOUT_EGO)[0][:max_segments]
            roll = np.nonzero(self.seg_kind >= SEG_ROLLOUT_EGO)[0]
            room = max_segments - len(tree)
            if room > 0 and len(roll):
                roll = roll[np.unique(np.linspace(0, len(roll) - 1, room).astype(np.int64))]
            keep = np.concatenate([tree, roll[: max(room, 0)]])
            out["segments_dropped"] = len(self.seg_kind) - len(keep)
            for key in SEGMENT_FIELDS:
                fields[key] = fields[key][keep]
        if compact:
            out["segments"] = compact_segments(*(fields[key] for key in SEGMENT_FIELDS))
            for key in SEGMENT_FIELDS:
                del fields[key]
        for key, val in fields.items():
            if isinstance(val, ParticleSet):
                out[key] = {k: _jsonable(v) for k, v in val.__dict__.items()}
            else:
                out[key] = _jsonable(val)
        return out


def compact_segments(points: np.ndarray, color: np.ndarray, kind: np.ndarray, weight: np.ndarray) -> dict[str, Any]:
    """Segments as base64 little-endian typed arrays: the (S, 2, 2) points in units of ``scale`` metres
    (decimetres, int16: ±3.2 km, finer than a pixel at any drawn range), delta-coded (``delta``: each of the 2 S
    points, x and y, is the previous point plus its value, the first the origin plus its own): ``points`` int8
    (4 S,) holds each delta, or ``DELTA_ESCAPE`` where it does not fit and the next value of ``wide`` int16 holds it;
    ``color`` uint8 (S, 3), ``kind`` int8 (S,), ``weight`` uint8 (S,).

    A trajectory's segments come one after another (scene_tree), so a segment starts where the previous one ended
    and nearly every delta is 0 or a few decimetres: about half the gzipped bytes of absolute int16 points (issue
    29 item 3: a step in at most 40 KB)."""
    lo, hi = np.iinfo(np.int16).min, np.iinfo(np.int16).max
    q = np.clip(np.round(np.asarray(points, dtype=np.float64).reshape(-1) / SEGMENT_SCALE), lo, hi).astype(np.int32)
    q = q.reshape(-1, 2)
    d = np.diff(q, axis=0, prepend=np.zeros((1, 2), dtype=np.int32)).reshape(-1)  # within ±2 * 32767
    narrow = (d > DELTA_ESCAPE) & (d <= np.iinfo(np.int8).max)
    wide = d[~narrow].astype("<i2")  # int16 wraps a delta beyond its range; summed in int16 it comes out exact
    return {
        "n": len(kind),
        "scale": SEGMENT_SCALE,
        "delta": True,
        "points": base64.b64encode(np.where(narrow, d, DELTA_ESCAPE).astype(np.int8).tobytes()).decode(),
        "wide": base64.b64encode(wide.tobytes()).decode(),
        "color": base64.b64encode(np.asarray(color, dtype=np.uint8).tobytes()).decode(),
        "kind": base64.b64encode(np.asarray(kind, dtype=np.int8).tobytes()).decode(),
        "weight": base64.b64encode(np.asarray(weight, dtype=np.uint8).tobytes()).decode(),
    }


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        if v.dtype.kind == "f":
            r = np.round(v, JSON_DECIMALS)
            finite = np.isfinite(v)
            if finite.all():  # the common case, and the fast one (no object array)
                return r.tolist()
            obj = r.astype(object)
            obj[~finite] = None
            return obj.tolist()
        return v.tolist()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def car_label(slot: int, car_id: int) -> str:
    """A car's name on the scene and in the inspector's time-series: "ego" for slot 0, else "#<id>"."""
    return "ego" if slot == 0 else f"#{car_id}"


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
    labels = [car_label(int(s), int(i)) for s, i in zip(idx, ids, strict=True)]
    road_x, edges, dashes = road_geometry(settings, state.distance)

    td = TreeDrawing.empty()
    n_nodes = 0
    ghost_center, ghost_slot = np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    tree_from_previous = False
    tree = getattr(decision, "tree", None) if decision is not None else None
    if tree is not None and len(tree.get("kind", ())) > 0:
        tree = dict(tree)
        tree.setdefault("root_speed", _root_speed(tree, state))
        td = tree_drawing(tree, max_segments)
        n_nodes = len(tree["kind"])
        # The cars where the tree starts (its root state); they differ from `state` when it is the next state.
        rx, ry, rid = np.asarray(tree["x"])[0], np.asarray(tree["y"])[0], np.asarray(tree["ids"])[0]
        gs = np.nonzero((rid >= 0) & np.isfinite(rx))[0]
        ghost_slot = gs.astype(np.int64)
        ghost_center = np.column_stack([rx[gs], lane_to_m(ry[gs])])
        same = len(gs) == len(idx) and np.array_equal(rid[gs], ids) and np.allclose(ghost_center[:, 0], xs)
        tree_from_previous = not same

    ps = belief if isinstance(belief, ParticleSet) else belief_particles(belief, state, settings, particles_per_car)
    pd = place_particles(ps, state, settings)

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
        seg_points=td.seg_points,
        seg_color=td.seg_color,
        seg_kind=td.seg_kind,
        seg_weight=td.seg_weight,
        value_points=td.value_points,
        value_color=td.value_color,
        value=td.value,
        value_visits=td.value_visits,
        value_action=td.value_action,
        value_node=td.value_node,
        value_depth=td.value_depth,
        particles=ps,
        part_points3=pd.points3,
        part_points2=pd.points2,
        part_color=pd.color,
        true_points3=pd.true_points3,
        true_points2=pd.true_points2,
        true_color=pd.true_color,
        n_nodes=n_nodes,
        n_rollouts=td.n_rollouts,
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
