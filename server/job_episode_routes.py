"""One stored episode of a job: its exact configuration (to open it in the inspector) and its rerun recording; and
a job's label (PATCH), a researcher's name for it that never changes its spec.

A job's episode ``(cell, episode)`` is fully determined by the job's spec (``JobSpec.episode_config``): the same
planner, λ, ρ, ρ_plan, f, terminate_unsafe, seed, iterations and depth replay the same trajectory (SPEC §8, common
random numbers), so the browser opens it by creating a live episode from :func:`episode_create_body`.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Path, Request, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import Field

from lanechange.server.errors import ERROR_RESPONSES, not_found
from lanechange.server.job_routes import MUTATING, _clean, _get_job, _progress, _store, job_out
from lanechange.server.schemas import JobOut, Out, Strict

router = APIRouter(prefix="/api/jobs", tags=["jobs"], responses=ERROR_RESPONSES)
CELL = Path(ge=0, le=10**9, description="cell index (GET /api/jobs/{id}/cells)")
EPISODE = Path(ge=0, le=10**9, description="episode index within the cell (0-based)")


class JobEpisodeOut(Out):
    """One episode of a job: its stored row, the inspector body that replays it, and its recording's URL."""

    job_id: int
    cell: int
    episode: int
    row: dict[str, Any] | None = Field(description="the stored SPEC §8 row; null until the episode has run")
    create: dict[str, Any] = Field(description="POST /api/episodes body with the job's exact configuration")
    recording: str = Field(description="URL of the episode's rerun recording")


def episode_create_body(config: Any) -> dict[str, Any]:
    """The POST /api/episodes body (EpisodeCreate) that replays a job episode's core.episode.EpisodeConfig, with the
    tree kept so the inspector can show it (keeping it does not change the trajectory)."""
    return {
        "planner": config.planner,
        "lam": config.lam,
        "rho": config.rho,
        "plan_rho": config.plan_rho,
        "expansion": config.expansion,
        "plan_expansion": config.plan_expansion,
        "terminate_unsafe": config.terminate_unsafe,
        "seed": config.seed,
        "settings": {
            "iterations": config.iterations,
            "depth": config.depth,
            "collect_tree": True,
            "collect_rollouts": True,
        },
    }


async def _episode(request: Request, job_id: str, cell: int, episode: int) -> tuple[dict, Any, dict | None]:
    """The job, the EpisodeConfig of (cell, episode) and its stored row (None while it has not run); 404 outside
    the job's grid."""
    job = await _get_job(request, job_id)
    store = _store(request)
    spec = await run_in_threadpool(store.job_spec, int(job["id"]))
    cells = spec.cells()
    if cell >= len(cells):
        raise not_found("cell", str(cell))
    if episode >= spec.episodes:
        raise not_found("episode", f"{cell}/{episode}")
    config = spec.episode_config(cells[cell], episode)

    def row() -> dict | None:
        rows = list(store.episodes(int(job["id"]), cell, where={"episode": episode}, limit=1))
        return rows[0] if rows else None

    return job, config, await run_in_threadpool(row)


@router.get("/{job_id}/episodes/{cell}/{episode}", response_model=JobEpisodeOut, operation_id="getJobEpisode")
async def get_job_episode(job_id: str, request: Request, cell: int = CELL, episode: int = EPISODE) -> dict[str, Any]:
    """One episode of a job: its stored row (null until it has run) and the POST /api/episodes body that replays
    it exactly in the inspector."""
    job, config, row = await _episode(request, job_id, cell, episode)
    return {
        "job_id": int(job["id"]),
        "cell": cell,
        "episode": episode,
        "row": None if row is None else {k: _clean(v) for k, v in row.items()},
        "create": episode_create_body(config),
        "recording": f"/api/jobs/{job['id']}/episodes/{cell}/{episode}/recording.rrd",
    }


@router.get(
    "/{job_id}/episodes/{cell}/{episode}/recording.rrd",
    response_class=Response,
    operation_id="getJobEpisodeRecording",
    responses={200: {"content": {"application/octet-stream": {}}, "description": "a rerun .rrd recording"}},
)
async def get_job_episode_recording(
    job_id: str, request: Request, cell: int = CELL, episode: int = EPISODE
) -> Response:
    """The rerun recording of a stored job episode, replayed from its configuration (404 until it has run); cached,
    capped and keyed like every recording (server.views.recording_response).  The store keeps only the mean and
    maximum planning time of a job episode, so its recording shows the replay's per-step times."""
    from lanechange.server.views import recording_response

    job, config, row = await _episode(request, job_id, cell, episode)
    if row is None:
        raise not_found("stored episode", f"{cell}/{episode} of job {job['id']}")
    name = f"job{job['id']}-cell{cell}-episode{episode}-{config.planner}-seed{config.seed}.rrd"
    return await recording_response(request, config, int(row["steps"]), None, None, name, "attachment")


LABEL_MAX = 200  # characters of a job label


class JobLabel(Strict):
    """A job's label (empty: none)."""

    label: str = Field(max_length=LABEL_MAX, description="a name for the job; empty removes it")


@router.patch("/{job_id}", response_model=JobOut, dependencies=MUTATING, operation_id="labelJob")
async def label_job(job_id: str, body: JobLabel, request: Request) -> dict[str, Any]:
    """Give a job a label (shown in the jobs list); its spec, hash and results are untouched."""
    job = await _get_job(request, job_id)
    label = body.label.strip()
    await run_in_threadpool(_store(request).set_label, int(job["id"]), label)
    request.app.state.job_cache.pop(int(job["id"]), None)
    return {**job_out(job, _progress(request)), "label": label or None}
