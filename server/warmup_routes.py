"""GET /api/warmup: what the start-up warm-up is compiling, with progress and an ETA (issue 21 item 6), and the wait
of an episode whose planner is not warm yet (server.warmup).

Creating an episode of a planner whose kernels are still compiling waits for them, up to WAIT_S (longer than a cold
warm-up on a busy 2-core machine, so an API client written for a warm server still works), while the page shows the
warm-up's progress and keeps the planner's controls disabled (static/js/warmup.js); past WAIT_S it answers 503 with
Retry-After and a message naming the warm-up, never an unbounded hang.
"""

from __future__ import annotations

import asyncio
import time

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from lanechange.server.errors import ApiError
from lanechange.server.schemas import ErrorOut
from lanechange.server.warmup import WarmUp

router = APIRouter()
WAIT_S = 300.0
"""The longest an episode create waits for its planner's kernels (a cold warm-up measured 220 s here)."""
POLL_S = 0.2
"""How often a waiting create looks at the warm-up again."""
WARMING_RESPONSE = {
    "model": ErrorOut,
    "description": "The planner's numba kernels were still compiling at start-up after the wait (Retry-After: seconds)",
}


class WarmupGroupOut(BaseModel):
    """One warm-up group: the simulator, or one planner's kernels."""

    name: str
    state: str = Field(description="pending, running or done")
    seconds: float | None = Field(None, description="how long it took, once done")


class WarmupOut(BaseModel):
    """The warm-up's progress."""

    ready: bool = Field(description="whether the warm-up is over (every planner can start without compiling)")
    current: str | None = Field(None, description="the group compiling now")
    done: int
    total: int
    eta_s: float | None = Field(None, description="estimated seconds left (None before the groups are listed)")
    seconds: float | None = Field(None, description="the whole warm-up's seconds, once over")
    error: str | None = Field(None, description="why the warm-up failed (kernels then compile on first use)")
    planners_ready: list[str] = Field(description="planners whose episodes can start now")
    groups: list[WarmupGroupOut]


@router.get("/api/warmup", response_model=WarmupOut, tags=["meta"], operation_id="getWarmup")
async def warmup(request: Request) -> dict:
    """The numba warm-up's progress: groups done, the one compiling, ETA, and the planners ready."""
    return request.app.state.warmup.status()


async def wait_ready(warm: WarmUp, planner: str) -> None:
    """Return once `planner`'s kernels are warm; 503 with Retry-After, naming the warm-up, after WAIT_S."""
    deadline = time.monotonic() + WAIT_S
    while not warm.ready(planner):
        if time.monotonic() >= deadline:
            raise _still_compiling(warm, planner)
        await asyncio.sleep(POLL_S)


def _still_compiling(warm: WarmUp, planner: str) -> ApiError:
    st = warm.status()
    eta = "" if st["eta_s"] is None else f", about {st['eta_s']:.0f} s left"
    return ApiError(
        503,
        f"the {planner} planner's numba kernels are still compiling (start-up warm-up: {st['done']}/{st['total']} "
        f"groups done{eta}); retry then, or follow GET /api/warmup",
        headers={"Retry-After": str(warm.retry_after_s())},
    )
