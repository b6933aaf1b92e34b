"""The FastAPI app: routers, limits, error handlers, CORS, the static UI and the lifespan (store, runner, views).

Run with ``lanechange serve`` or ``uvicorn --factory lanechange.server.app:create_app``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.concurrency import run_in_threadpool
from fastapi.middleware.cors import CORSMiddleware
from fastapi.middleware.gzip import GZipMiddleware
from fastapi.openapi.utils import get_openapi
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from starlette.routing import Match, Mount
from starlette.types import Scope

from lanechange.core.warmup import set_notices
from lanechange.jobs.spec import ALL_PLANNERS
from lanechange.server import (
    docs_routes,
    errors,
    history_routes,
    hooks,
    job_episode_routes,
    job_routes,
    security,
    warmup_routes,
)
from lanechange.server.browser import BrowserGuard
from lanechange.server.episodes import router as episodes_router
from lanechange.server.limits import RequestGuard
from lanechange.server.meta import _version
from lanechange.server.meta import router as meta_router
from lanechange.server.offloop import GZIP_LEVEL, GZIP_MIN_BYTES
from lanechange.server.registry import EpisodeRegistry
from lanechange.server.security import KeyGuard
from lanechange.server.settings import ServerSettings
from lanechange.server.warmup import WarmUp

log = logging.getLogger("lanechange.server")
API_PREFIX = "/api/"
UI_METHODS = ("GET", "HEAD")  # what the static UI serves

PLACEHOLDER_INDEX = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>lanechange</title></head>
<body><h1>lanechange</h1><p>The browser UI is not installed yet. See the <a href="/docs">API docs</a>.</p></body></html>
"""


def _placeholder() -> HTMLResponse:
    """The page at / while static/index.html does not exist yet."""
    return HTMLResponse(PLACEHOLDER_INDEX)


def _set_maximum(node: dict[str, Any], value: int) -> None:
    """Set the maximum of an integer schema (or of the integer branch of an anyOf); a default above it comes down."""
    for sub in node.get("anyOf", [node]):
        if sub.get("type") == "integer":
            sub["maximum"] = value
    if isinstance(node.get("default"), int) and node["default"] > value:
        node["default"] = value


def _publish_planners(comps: dict[str, Any]) -> None:
    """The planner names this build accepts as enums (issue 19, D9): an episode's `planner` (core.bounds.check_planner)
    and a job's `planners` (jobs.spec: distinct known names, or the list ["all"] alone)."""
    from lanechange.core.planners import PLANNER_NAMES

    names = list(PLANNER_NAMES)
    planner = comps.get("EpisodeCreate", {}).get("properties", {}).get("planner")
    if planner is not None:
        planner["enum"] = names
    planners = comps.get("JobCreate", {}).get("properties", {}).get("planners")
    if planners is None:
        return
    listed = next(sub for sub in planners["anyOf"] if sub.get("type") == "array")
    listed["items"]["enum"] = names
    listed["uniqueItems"] = True
    everything = {"type": "array", "items": {"type": "string", "const": ALL_PLANNERS}, "minItems": 1, "maxItems": 1}
    planners["anyOf"].insert(planners["anyOf"].index(listed) + 1, everything)


def _openapi(app: FastAPI, settings: ServerSettings) -> dict[str, Any]:
    """The OpenAPI document as this server runs: its limits as maxima, and the API-key scheme only when it is on."""
    if app.openapi_schema:
        return app.openapi_schema
    doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
    comps = doc.get("components", {}).get("schemas", {})
    caps = {
        ("PlannerSettingsIn", "iterations"): settings.max_iterations,
        ("PlannerSettingsIn", "depth"): settings.max_depth,
        ("StepRequest", "n"): settings.max_steps_per_request,
        ("JobCreate", "iterations"): settings.max_iterations,
        ("JobCreate", "depth"): settings.max_depth,
    }
    for (model, prop), value in caps.items():
        node = comps.get(model, {}).get("properties", {}).get(prop)
        if node is not None:
            _set_maximum(node, value)
    _publish_planners(comps)
    for param in doc["paths"].get("/api/episodes/{episode_id}/decision", {}).get("get", {}).get("parameters", []):
        if param.get("name") == "max_nodes":
            _set_maximum(param["schema"], settings.max_tree_nodes)
    if not settings.api_key:
        doc.get("components", {}).pop("securitySchemes", None)
        for ops in doc["paths"].values():
            for op in ops.values():
                if isinstance(op, dict):
                    op.pop("security", None)
                    op.get("responses", {}).pop("401", None)
    app.openapi_schema = doc
    return doc


def create_app(settings: ServerSettings | None = None) -> FastAPI:
    """Build the app; the store, job runner and views start in its lifespan."""
    settings = settings or ServerSettings.from_env()
    views = hooks.load_views(settings.views_module) if settings.start_views else None
    set_notices(False)  # the service's own warm-up banner and GET /api/warmup say it (core.warmup)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.started_at = time.time()
        # 0. The numba kernels warm in a background thread while the server already listens and serves the UI;
        #    GET /api/warmup reports its progress, and an episode of a planner not warm yet answers 503 (server.warmup).
        if settings.warm_up:
            app.state.warmup = WarmUp().start()
        # 1. The durable store, interrupted jobs re-queued, and the job runner (server.job_routes).
        if settings.start_jobs:
            await run_in_threadpool(job_routes.start_jobs, app, settings)
        # 2. Live views hook: e.g. a viser server on settings.viser_port (see server.hooks).
        stop_views = hooks.start_views(views, app, settings)
        try:
            yield
        finally:
            if stop_views is not None:
                try:
                    await run_in_threadpool(stop_views)
                except Exception:
                    log.exception("stopping the views failed")
            # Graceful shutdown: the runner finishes or re-queues the work in flight.
            await run_in_threadpool(job_routes.stop_jobs, app)

    app = FastAPI(
        title="lanechange",
        version=_version(),
        description="Freeway lane-change POMDP: interactive episodes, planners' search trees and beliefs, sweeps.",
        lifespan=lifespan,
        docs_url=None,  # served offline by server.docs_routes
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.started_at = time.time()
    app.state.episodes = EpisodeRegistry(settings.max_live_episodes, settings.max_episode_mb * 1024 * 1024)
    app.state.store = None
    app.state.runner = None
    app.state.job_cache = {}
    app.state.warmup = WarmUp.finished()
    errors.install(app)
    # Large JSON (scenes with trees, episode tables) goes gzipped to clients that accept it; event streams do not.
    app.add_middleware(GZipMiddleware, minimum_size=GZIP_MIN_BYTES, compresslevel=GZIP_LEVEL)
    # 401 for a mutating request without the key, before its body is read (server.security.KeyGuard).
    app.add_middleware(KeyGuard, api_key=settings.api_key)
    # Outermost (added last): 414 / 413 before anything reads the request (server.limits; it also bounds chunked
    # bodies, so FastAPI's own max_body_size, whose Content-Length answer is plain text, is not used).
    app.add_middleware(
        RequestGuard,
        max_url_bytes=settings.max_url_bytes,
        max_body_bytes=settings.max_request_bytes,
        body_timeout_s=settings.body_timeout_s,
    )
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=list(settings.cors_origins),
            allow_methods=["GET", "POST", "PATCH", "DELETE", "OPTIONS"],
            allow_headers=["Content-Type", "X-API-Key"],
        )
    # Outermost of all: the Host allow-list (400) and the security headers on every answer (server.browser).
    app.add_middleware(BrowserGuard, allowed_hosts=settings.allowed_hosts)
    docs_routes.install(app)
    app.include_router(meta_router)
    app.include_router(warmup_routes.router)
    app.include_router(security.router)
    app.include_router(history_routes.router)
    app.include_router(episodes_router)
    app.include_router(job_routes.router)
    app.include_router(job_routes.plots_router)
    app.include_router(job_episode_routes.router)
    router = getattr(views, "router", None)
    if router is not None:
        app.include_router(router, responses={k: errors.ERROR_RESPONSES[k] for k in (404, 422)})
    app.openapi = lambda: _openapi(app, settings)  # type: ignore[method-assign]
    static = Path(settings.static_dir)
    docs_routes.install_guide(app, static)
    if not (static / "index.html").is_file():
        app.add_api_route("/", _placeholder, methods=["GET"], include_in_schema=False)
    if static.is_dir():
        app.router.routes.append(UiMount("/", app=StaticFiles(directory=static, html=True), name="static"))
    return app


class UiMount(Mount):
    """The browser UI at / for GET and HEAD of every path outside /api/: a catch-all mount would match an API path
    whose route exists for another method, and answer the UI's 404 instead of the router's 405, and would claim
    every method for every path in a 405's Allow (issue 19, D9)."""

    def matches(self, scope: Scope) -> tuple[Match, Scope]:
        if scope["type"] == "http" and (scope["path"].startswith(API_PREFIX) or scope["method"] not in UI_METHODS):
            return Match.NONE, {}
        return super().matches(scope)
