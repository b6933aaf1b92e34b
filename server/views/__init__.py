"""Live views: the viser Figure-1 view, rerun recordings and the scene the browser canvas draws (server.hooks).

This package is the app's views module (``ServerSettings.views_module``):

- ``router``: ``GET /api/episodes/{id}/scene`` (the scene description the canvas draws),
  ``GET /api/episodes/{id}/recording.rrd`` (a rerun recording of the episode so far: built once per step count,
  cached on disk, builds capped, the API key needed to build one), ``GET /api/views`` (where the
  viser view and the rerun viewer are) and ``GET /rerun/…`` (rerun's web viewer, served from the installed wheel on
  the same origin, so it opens ``/rerun/?url=<the .rrd URL>`` with no internet and no CORS);
- ``start(app, settings)``: starts the viser view on ``settings.viser_port`` (bound to ``settings.host``) in the
  lifespan, after checking the port is free; returns its stop callable.
"""

from __future__ import annotations

import logging
import mimetypes
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse, Response

from lanechange.server.schemas import ErrorOut
from lanechange.server.views.scene_belief import DEFAULT_PARTICLES_PER_CAR

log = logging.getLogger("lanechange.views")

router = APIRouter(tags=["views"])


def start(app: Any, settings: Any):
    """Lifespan hook: start the viser view when ``settings.viser_port`` is set; returns its stop callable."""
    port = getattr(settings, "viser_port", None)
    app.state.viser = None
    if not port:
        return None
    from lanechange.server.views.viser_view import ViserView

    view = ViserView(
        getattr(settings, "host", "127.0.0.1"),
        int(port),
        registry=app.state.episodes,
        api_key=getattr(settings, "api_key", None),
        max_iterations=getattr(settings, "max_iterations", 5000),
    ).start()
    app.state.viser = view
    log.info("viser view at %s", view.url)
    return view.stop


def _registry(request: Request) -> Any:
    return request.app.state.episodes


@router.get("/api/views", operation_id="getViews")
async def views_info(request: Request) -> dict:
    """Where the live views are: the viser URL (None when it is not running) and the rerun web viewer path."""
    view = getattr(request.app.state, "viser", None)
    viser_url = None
    if view is not None:
        host = request.url.hostname or "127.0.0.1"
        bind = view.host
        viser_url = f"http://{host if bind in ('0.0.0.0', '') else bind}:{view.port}/"
    return {"viser_url": viser_url, "rerun_viewer": "/rerun/", "recording": "/api/episodes/{id}/recording.rrd"}


@router.get("/api/episodes/{episode_id}/scene", operation_id="getEpisodeScene")
async def episode_scene(
    episode_id: str,
    request: Request,
    max_segments: int = Query(8000, ge=0, le=200_000, description="tree and rollout line segments at most"),
    particles: int = Query(DEFAULT_PARTICLES_PER_CAR, ge=0, le=2000, description="belief particles drawn per car"),
) -> Response:
    """The scene description of the episode now: cars, road, the last decision's tree in the ego-speed frame (with the
    cars where it was planned, ``ghost_center``), value circles and belief particles, as plain arrays in metres."""
    from lanechange.server.offloop import json_off_loop
    from lanechange.server.views.scene import build_scene

    live = _registry(request).get(episode_id)
    ep = live.episode

    def build() -> dict[str, Any]:
        scene = build_scene(
            ep.state,
            ep.last_decision,
            ep.belief,
            ep.world.settings,
            max_segments=max_segments,
            particles_per_car=max(particles, 1),
        )
        return {**scene.to_json(), "id": live.id}

    # Under the lock: a step edits the state in place.  A build that outlives max_build_seconds is answered 503 and
    # its result dropped, so a step after it cannot spoil an answer (server.offloop, issue 19 D2).
    async with live.lock:
        return await json_off_loop(request, live.id, build)


@router.get(
    "/api/episodes/{episode_id}/recording.rrd",
    response_class=Response,
    operation_id="getEpisodeRecording",
    responses={
        200: {"content": {"application/octet-stream": {}}, "description": "a rerun .rrd recording"},
        401: {"description": "Not built yet, and building it needs X-API-Key or a link token on this server"},
        503: {
            "model": ErrorOut,
            "description": "Too many recordings are being built (retry after Retry-After seconds), or the recordings "
            "directory cannot be written",
        },
        507: {"model": ErrorOut, "description": "The disk holding the recordings is full; nothing was left on it"},
    },
)
async def episode_recording(episode_id: str, request: Request) -> Response:
    """A rerun recording of the episode's steps so far (replayed from its seed with the tree and rollouts kept, the
    planning times of the original run): timelines `step` and `sim_time`, the scene, the search trees, belief
    particles, scalars and the action log.  Built once per step count and cached on disk; concurrent requests
    share one build; builds are capped (503 with Retry-After) and need the API key (or a link token from POST
    /api/links) when one is set."""
    live = _registry(request).get(episode_id)
    async with live.lock:
        ep = live.episode
        config, steps = ep.config, ep.steps
        actions = [r.action for r in ep.history]
        plan_ms = [r.plan_ms for r in ep.history]  # the original run's, kept with the episode
    name = f"episode-{live.id}-{config.planner}-seed{config.seed}-step{steps}.rrd"
    return await recording_response(request, config, steps, actions, plan_ms, name, "inline")


async def recording_response(
    request: Request,
    config: Any,
    steps: int,
    actions: list[int] | None,
    plan_ms: list[float] | None,
    filename: str,
    disposition: str,
) -> Response:
    """The .rrd of `steps` steps of `config` from the app's recording cache (server.views.recording.RecordingCache):
    from disk when built before (no key needed), else built once for all concurrent requests, which needs the API
    key when one is set (401) and a free build slot (503 with Retry-After).  Every recording route goes through
    here (issue 10, defect 4)."""
    from lanechange.server.errors import ApiError, storage_error
    from lanechange.server.security import API_KEY_HEADER, RECORDING, authorised

    _require_record()
    from lanechange.server.views.recording import BuildsBusy, CacheWriteError, RecordingCache, episode_rrd_bytes

    settings = request.app.state.settings
    cache = _recording_cache(request.app)
    key = RecordingCache.key(config, steps, plan_ms)
    data = await cache.cached(key)
    if data is None:
        if not authorised(request, RECORDING):
            msg = f"building a recording needs the {API_KEY_HEADER} header or a link token (POST /api/links)"
            raise ApiError(401, msg)
        try:
            data = await cache.get(key, lambda: episode_rrd_bytes(config, steps, actions, plan_ms))
        except BuildsBusy as exc:
            retry = str(settings.retry_after_s)
            raise ApiError(503, f"{exc}; retry in {retry} s", headers={"Retry-After": retry}) from None
        except CacheWriteError as exc:
            raise storage_error(str(exc), full=exc.full) from None
    return Response(
        content=data,
        media_type="application/octet-stream",
        headers={"Content-Disposition": f'{disposition}; filename="{filename}"', "Cache-Control": "no-store"},
    )


def _require_record() -> None:
    """501 naming the extra to install when the service runs without the ``record`` extra (lanechange.extras)."""
    from lanechange.extras import MissingExtra, require
    from lanechange.server.errors import ApiError

    try:
        require("record", "recordings")
    except MissingExtra as exc:
        raise ApiError(501, str(exc)) from None


def _recording_cache(app: Any) -> Any:
    """The app's recording cache (created on first use from its settings)."""
    from lanechange.server.views.recording import RecordingCache

    cache = getattr(app.state, "recordings", None)
    if cache is None:
        s = app.state.settings
        cache = RecordingCache(s.recordings_dir(), s.recording_cache_mb * 1024 * 1024, s.max_recording_builds)
        app.state.recordings = cache
    return cache


# The viewer asks api.github.com for its latest release and sends telemetry to tel.rerun.io; this page may talk to
# this server only (recordings come from the same origin), so the browser sends neither.  Its start-up script is
# inline, so it gets this policy of its own instead of the UI's (server.browser keeps it); no page may frame it.
RERUN_VIEWER_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; connect-src 'self'; worker-src 'self' blob:; font-src 'self' data:; "
    "frame-ancestors 'none'"
)
_WEB_TYPES = {".wasm": "application/wasm", ".js": "text/javascript", ".html": "text/html", ".ico": "image/x-icon"}


@router.get("/rerun", include_in_schema=False)
async def rerun_redirect(request: Request) -> RedirectResponse:
    q = request.url.query
    return RedirectResponse("/rerun/" + (f"?{q}" if q else ""))


@router.get("/rerun/{name:path}", include_in_schema=False)
async def rerun_web_viewer(name: str) -> Response:
    """rerun's web viewer (index.html, re_viewer.js, re_viewer_bg.wasm…) from the installed wheel."""
    _require_record()
    from lanechange.server.views.recording import WEB_VIEWER_FILES, web_viewer_dir

    name = name or "index.html"
    if name not in WEB_VIEWER_FILES:
        from lanechange.server.errors import echo

        return JSONResponse({"detail": f"no such web viewer file: {echo(name)}", "errors": []}, status_code=404)
    try:
        root: Path = await run_in_threadpool(web_viewer_dir)
    except Exception as exc:  # no viewer assets in this rerun build, or the extraction failed
        log.exception("rerun web viewer unavailable")
        return JSONResponse({"detail": f"rerun web viewer unavailable: {exc}", "errors": []}, status_code=503)
    suffix = Path(name).suffix
    media = _WEB_TYPES.get(suffix) or mimetypes.guess_type(name)[0] or "application/octet-stream"
    # Every file of the viewer carries its policy: a worker's policy is the one its own script arrived with, so the
    # UI's (no WebAssembly) must not reach re_viewer.js (server.browser adds it where a response has none).
    headers = {"Content-Security-Policy": RERUN_VIEWER_CSP}
    return FileResponse(root / name, media_type=media, headers=headers)
