"""Time travel over a live episode's steps (server.history): the step list, and any step's scene and belief.

Nothing here plans: every answer comes from what the episode recorded when it took the step.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi import APIRouter, Path, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from pydantic import Field

from lanechange.core import params as P
from lanechange.core.planners.tree import KIND_ACTION
from lanechange.server.errors import ERROR_RESPONSES, ApiError
from lanechange.server.registry import LiveEpisode
from lanechange.server.schemas import BeliefOut, DecisionSummaryOut, Out
from lanechange.server.views.scene import car_label
from lanechange.server.views.scene_road import lane_to_m

router = APIRouter(prefix="/api/episodes", tags=["history"], responses=ERROR_RESPONSES)
# Scene fields the browser's canvas does not draw (the 3-D particle columns are viser's and rerun's; the canvas
# colours particles and value circles itself): the view leaves them out.
VIEWER_ONLY = ("part_points3", "true_points3", "true_color", "part_color", "value_color")
STEP = Path(ge=0, le=10**6, description="the step (0: the initial scene; k: after k steps)")


class HistoryStepOut(Out):
    """One step taken: what it did, the state it led to (ego), and the decision that chose it."""

    step: int
    action: int | None = Field(description="the action that led to this step (null at step 0)")
    action_name: str | None
    reward: float
    hard_brakes: int
    unsafe: bool
    terminal: str
    distance: float
    ego_speed: float
    ego_lane: float
    decision: DecisionSummaryOut | None = Field(description="the decision (planned one step earlier) that chose it")
    hard_brake_cars: list[str] = Field(description='the cars that braked hard on this step ("ego", "#3"; SPEC §5)')
    slow_cars: list[str] = Field(description="the cars below the too-slow speed after this step (SPEC §5)")
    has_tree: bool = Field(description="whether the step's full scene with the search tree is still kept")


class HistoryOut(Out):
    """Every step a live episode has taken."""

    id: str
    steps: list[HistoryStepOut]
    full_steps: int = Field(description="how many latest steps keep their search tree (a server setting)")
    first_hard_brake: int | None = Field(description="the first step with a hard brake (null: none yet)")
    action_names: list[str] = Field(description="action names by index (the decisions' q and n)")


def _live(request: Request, episode_id: str) -> LiveEpisode:
    live = request.app.state.episodes.get(episode_id)
    if live.history is None:
        raise ApiError(409, f"episode {episode_id!r} keeps no history")
    return live


def _step_or_404(live: LiveEpisode, step: int) -> None:
    if step >= len(live.history):
        raise ApiError(404, f"step: episode {live.id!r} has steps 0 to {len(live.history) - 1}, not {step}")


@router.get("/{episode_id}/history", response_model=HistoryOut, operation_id="getEpisodeHistory")
async def get_history(episode_id: str, request: Request) -> dict[str, Any]:
    """The steps taken so far, each with its action, reward, flags and root values (no trees: see .../scene)."""
    live = _live(request, episode_id)
    async with live.lock:
        steps = live.history.summaries()
    first = next((s["step"] for s in steps if s["hard_brakes"] > 0), None)
    return {
        "id": live.id,
        "steps": steps,
        "full_steps": live.history.full_steps,
        "first_hard_brake": first,
        "action_names": list(P.ACTION_NAMES),
    }


@router.get("/{episode_id}/history/{step}/scene", operation_id="getHistoryScene")
async def get_history_scene(
    episode_id: str,
    request: Request,
    step: int = STEP,
    max_segments: int = Query(8000, ge=0, le=200_000, description="tree and rollout line segments at most"),
    compact: bool = Query(True, description="segments as base64 typed arrays (Scene.to_json) instead of lists"),
) -> JSONResponse:
    """The scene of one step as GET .../scene draws it (with the tree while the step is among the latest kept)."""
    live = _live(request, episode_id)
    async with live.lock:
        _step_or_404(live, step)
        scene = await run_in_threadpool(live.history.scene, step, live.episode.world.settings)
    out = scene.to_json(max_segments=max_segments, compact=compact)
    out["id"] = live.id
    out["has_tree"] = live.history.has_tree(step)
    return JSONResponse(out)


@router.get("/{episode_id}/history/{step}/view", operation_id="getHistoryView")
async def get_history_view(
    episode_id: str,
    request: Request,
    step: int = STEP,
    max_segments: int = Query(8000, ge=0, le=200_000, description="tree and rollout line segments at most"),
) -> JSONResponse:
    """Everything the inspector redraws for one step, in one response (issue 29 item 3: a step in at most two
    requests, this and the POST .../step that took it): ``scene`` as GET .../scene sends it (compact), ``belief``
    as GET .../belief, ``row`` the step's HistoryStepOut as GET .../history lists it, and where the episode stands
    (``n_steps`` taken, ``first_hard_brake``, ``done``); the scene without the fields only viser and rerun draw
    (VIEWER_ONLY)."""
    live = _live(request, episode_id)
    async with live.lock:
        _step_or_404(live, step)
        scene = await run_in_threadpool(live.history.scene, step, live.episode.world.settings)
        h = live.history.get(step)
        row = {**h.summary, "has_tree": live.history.has_tree(step)}
        belief = {**h.belief, "id": live.id}
        n_steps = len(live.history)
        first = next((s.step for s in live.history.steps if s.summary["hard_brakes"] > 0), None)
        done = bool(live.episode.done)
    out = scene.to_json(max_segments=max_segments, compact=True)
    for key in VIEWER_ONLY:
        del out[key]
    out["id"] = live.id
    out["has_tree"] = row["has_tree"]
    body = {"id": live.id, "step": step, "n_steps": n_steps, "first_hard_brake": first, "done": done}
    return JSONResponse({**body, "scene": out, "belief": belief, "row": row})


@router.get("/{episode_id}/history/{step}/belief", response_model=BeliefOut, operation_id="getHistoryBelief")
async def get_history_belief(episode_id: str, request: Request, step: int = STEP) -> dict[str, Any]:
    """The belief after one step (per-car histograms and means next to the true parameters)."""
    live = _live(request, episode_id)
    async with live.lock:
        _step_or_404(live, step)
        out = dict(live.history.get(step).belief)
    out["id"] = live.id
    return out


class TreeNodeOut(Out):
    """One node of a search tree (core.planners.tree): what it is and how the search valued it."""

    id: int
    kind: str = Field(description="state (observation for POMCPOW) or action")
    depth: int
    action: int | None
    action_name: str | None
    visits: int
    value: float | None = Field(description="mean value estimate (Q at an action node)")
    reward: float | None = Field(description="reward of the transition into a state node")
    n_children: int


class TreeCarOut(Out):
    """A car at a state node: section position (the ego at x = 50), lane, metres across the road, speed."""

    id: int
    label: str = Field(description='its name on the scene: "ego" or "#<id>" (server.views.scene.car_label)')
    x: float
    y: float
    ym: float
    v: float


class TreeNodeDetailOut(TreeNodeOut):
    cars: list[TreeCarOut] = Field(description="the cars at this node (its parent state's for an action node)")


class TreeOut(Out):
    """One node of a step's tree with its children (fetched on demand: the tree never ships whole)."""

    id: str
    step: int
    n_nodes: int
    node: TreeNodeDetailOut | None = Field(description="null when the planner does not search (no tree)")
    children: list[TreeNodeOut]


def _node(tree: dict[str, np.ndarray], children: np.ndarray, j: int) -> dict[str, Any]:
    kind = int(tree["kind"][j])
    action = int(tree["action"][j]) if kind == KIND_ACTION or j > 0 else None
    value, reward = float(tree["value"][j]), float(tree["reward"][j])
    return {
        "id": j,
        "kind": "action" if kind == KIND_ACTION else "state",
        "depth": int(tree["depth"][j]),
        "action": action,
        "action_name": None if action is None or action < 0 else P.ACTION_NAMES[action],
        "visits": int(tree["visits"][j]),
        "value": value if np.isfinite(value) else None,
        "reward": reward if np.isfinite(reward) else None,
        "n_children": int(children[j]),
    }


def _cars(tree: dict[str, np.ndarray], j: int) -> list[dict[str, Any]]:
    """The cars at node j (an action node shows its parent state's)."""
    if int(tree["kind"][j]) == KIND_ACTION:
        j = int(tree["parent"][j])
    out = []
    for c in np.nonzero((tree["ids"][j] >= 0) & np.isfinite(tree["x"][j]))[0]:
        y = float(tree["y"][j, c])
        x, v = float(tree["x"][j, c]), float(tree["v"][j, c])
        car_id = int(tree["ids"][j, c])
        out.append(
            {"id": car_id, "label": car_label(int(c), car_id), "x": x, "y": y, "ym": float(lane_to_m(y)), "v": v}
        )
    return out


@router.get("/{episode_id}/history/{step}/tree", response_model=TreeOut, operation_id="getHistoryTreeNode")
async def get_history_tree(
    episode_id: str,
    request: Request,
    step: int = STEP,
    node: int = Query(0, ge=0, le=10**7, description="the node (0: the root)"),
) -> dict[str, Any]:
    """Node `node` of the tree of the decision that led to `step` (its detail and the cars at it) and its children;
    404 when the step's tree is no longer kept or the node does not exist."""
    live = _live(request, episode_id)
    async with live.lock:
        _step_or_404(live, step)
        tree = live.history.tree(step)
    if tree is None:
        decision = live.history.get(step).summary["decision"]
        if decision is None or decision["n_nodes"] == 0:  # step 0, or a planner that does not search
            return {"id": live.id, "step": step, "n_nodes": 0, "node": None, "children": []}
        raise ApiError(404, f"step: the tree of step {step} is no longer kept (only the latest steps keep theirs)")
    n = len(tree["kind"])
    if node >= n:
        raise ApiError(404, f"node: the tree of step {step} has nodes 0 to {n - 1}, not {node}")
    parent = np.asarray(tree["parent"]).astype(np.int64)
    counts = np.bincount(parent[parent >= 0], minlength=n)
    kids = np.nonzero(parent == node)[0]
    detail = {**_node(tree, counts, node), "cars": _cars(tree, node)}
    return {
        "id": live.id,
        "step": step,
        "n_nodes": n,
        "node": detail,
        "children": [_node(tree, counts, int(j)) for j in kids],
    }


class ParameterHistogramOut(Out):
    """One parameter's weighted particle histogram over its range under the planner's Θ."""

    name: str
    edges: list[float]
    weights: list[float] = Field(description="fraction of the particle weight per bin (sums to 1)")
    mean: float
    true: float


class CarParametersOut(Out):
    slot: int
    id: int
    tracked: bool = Field(description="false for a car without particles yet (e.g. it just entered)")
    reason: str | None = None
    parameters: list[ParameterHistogramOut]


class ParametersOut(Out):
    """Belief per parameter after one step: the 8 IDM/MOBIL parameters and the aggressiveness, per car."""

    id: str
    step: int
    kind: str
    cars: list[CarParametersOut]


@router.get("/{episode_id}/history/{step}/parameters", response_model=ParametersOut, operation_id="getHistoryParams")
async def get_history_parameters(episode_id: str, request: Request, step: int = STEP) -> dict[str, Any]:
    """Per car, the belief's histogram of every parameter (and of the aggressiveness) next to its true value."""
    live = _live(request, episode_id)
    async with live.lock:
        _step_or_404(live, step)
        h = live.history.get(step)
    return {"id": live.id, "step": step, "kind": h.belief["kind"], "cars": h.parameters}
