"""Time travel over a live episode's steps (server.history): the step list, and any step's scene and belief.

Nothing here plans: every answer comes from what the episode recorded when it took the step.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Path, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from pydantic import Field

from core import params as P
from server.errors import ERROR_RESPONSES, ApiError
from server.registry import LiveEpisode
from server.schemas import BeliefOut, DecisionSummaryOut, Out

router = APIRouter(prefix="/api/episodes", tags=["history"], responses=ERROR_RESPONSES)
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
) -> JSONResponse:
    """The scene of one step as GET .../scene draws it (with the tree while the step is among the latest kept)."""
    live = _live(request, episode_id)
    async with live.lock:
        _step_or_404(live, step)
        scene = await run_in_threadpool(live.history.scene, step, live.episode.world.settings)
    out = scene.to_json(max_segments=max_segments)
    out["id"] = live.id
    out["has_tree"] = live.history.has_tree(step)
    return JSONResponse(out)


@router.get("/{episode_id}/history/{step}/belief", response_model=BeliefOut, operation_id="getHistoryBelief")
async def get_history_belief(episode_id: str, request: Request, step: int = STEP) -> dict[str, Any]:
    """The belief after one step (per-car histograms and means next to the true parameters)."""
    live = _live(request, episode_id)
    async with live.lock:
        _step_or_404(live, step)
        out = dict(live.history.get(step).belief)
    out["id"] = live.id
    return out
