"""Interactive episodes: create, step, inspect the last decision's tree and the belief, stream auto-play, delete.

Length (about 530 lines, over the project's 500): the routes of one live episode share its lock, its step queue and
the stream's authentication (header, link token or first message), so they stay together.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Body, Depends, Query, Request, Response, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool

from lanechange.core import params as P
from lanechange.core.bounds import ConfigError, check_planner
from lanechange.core.episode import Episode, EpisodeConfig
from lanechange.server import convert
from lanechange.server.errors import ERROR_RESPONSES, ApiError, bad_field, echo
from lanechange.server.history import EpisodeHistory
from lanechange.server.offloop import RawJSON, json_off_loop, json_text
from lanechange.server.registry import EpisodeRegistry, LiveEpisode
from lanechange.server.schemas import (
    DEPTH_MAX,
    BeliefOut,
    DecisionOut,
    EpisodeCreate,
    EpisodeListOut,
    EpisodeOut,
    StepRequest,
    StepsOut,
)
from lanechange.server.security import (
    API_KEY_HEADER,
    STREAM,
    authorised,
    client_of,
    key_ok,
    key_throttle,
    request_key,
    require_api_key,
    too_many_guesses,
)
from lanechange.server.settings import ServerSettings
from lanechange.server.warmup_routes import WARMING_RESPONSE, wait_ready

log = logging.getLogger("lanechange.server")
router = APIRouter(prefix="/api/episodes", tags=["episodes"], responses=ERROR_RESPONSES)
MUTATING = [Depends(require_api_key)]
# GET .../decision's default: a tree a browser handles (about 0.1 MB without rollouts at 200 nodes; the whole
# 1000-iteration tree with its rollouts is about 10 MB). The tree explorer fetches nodes on demand instead.
DECISION_NODES = 200
# OpenAPI links from a created episode to the operations on it (stateful API testing, client generators).
EPISODE_LINKS = {
    op: {"operationId": op, "parameters": {"episode_id": "$response.body#/id"}}
    for op in ("getEpisode", "stepEpisode", "getDecision", "getBelief", "deleteEpisode")
}


def _settings(request: Request | WebSocket) -> ServerSettings:
    return request.app.state.settings


def _registry(request: Request | WebSocket) -> EpisodeRegistry:
    return request.app.state.episodes


def planning_slot(request: Request | WebSocket) -> asyncio.Semaphore:
    """The app's planning slots, taken for each planned step (the step route and the stream): at most
    ``max_planning`` steps plan at once, the CPU count by default; the others wait their turn on the loop.  Twenty
    threads planning on two cores left the event loop a sliver of CPU (issue 19, item 2: /health p99 139 ms)."""
    state = request.app.state
    slots = getattr(state, "planning_slots", None)
    if slots is None:
        slots = asyncio.Semaphore(_settings(request).planning_threads())
        state.planning_slots = slots
    return slots


CONFIG_FIELD_PATHS = {"iterations": "settings.iterations", "depth": "settings.depth"}
"""Where an EpisodeConfig field sits in the request body (EpisodeCreate), for 422s that name it."""


def build_config(body: EpisodeCreate, s: ServerSettings) -> EpisodeConfig:
    """EpisodeConfig from a request: the one range check (core.bounds, run by EpisodeConfig) and the service's caps,
    each failure a 422 naming the field."""
    fields_set = body.settings.model_fields_set
    iterations = (
        body.settings.iterations if "iterations" in fields_set else min(body.settings.iterations, s.max_iterations)
    )
    depth = body.settings.depth if "depth" in fields_set else min(body.settings.depth, s.max_depth)
    if iterations > s.max_iterations:
        raise bad_field("settings.iterations", f"at most {s.max_iterations} iterations per decision on this server")
    if depth > s.max_depth:
        raise bad_field("settings.depth", f"at most depth {s.max_depth} on this server")
    try:
        check_planner(body.planner)
        return EpisodeConfig(
            planner=body.planner,
            lam=body.lam,
            rho=body.rho,
            plan_rho=body.plan_rho,
            expansion=body.expansion,
            plan_expansion=body.plan_expansion,
            terminate_unsafe=body.terminate_unsafe,
            seed=body.seed,
            iterations=iterations,
            depth=depth,
            collect_tree=body.settings.collect_tree,
            collect_rollouts=body.settings.collect_rollouts,
            unvisited=body.settings.unvisited,
        )
    except ConfigError as exc:
        raise bad_field(CONFIG_FIELD_PATHS.get(exc.field, exc.field), exc.message) from None


def episode_out(live: LiveEpisode, evicted: list[str] | None = None) -> dict[str, Any]:
    """EpisodeOut of a live episode."""
    ep = live.episode
    return {
        "id": live.id,
        "config": convert.config_out(ep.config),
        "state": convert.state_out(ep.state, ep.world.settings),
        "steps": ep.steps,
        "done": ep.done,
        "terminal": ep.terminal,
        "record": convert.record_out(ep),
        "created_at": live.created_at,
        "evicted": evicted or [],
        "error": live.error,
    }


class StepFailed(Exception):
    """The core raised while stepping an episode (logged with its traceback; the episode is marked broken)."""


def _step(live: LiveEpisode) -> Any:
    """One core step; an exception marks the episode broken and becomes StepFailed."""
    try:
        rec = live.episode.step()
        if live.history is not None:
            live.history.record(live.episode, rec)
        return rec
    except Exception as exc:
        log.exception("episode %s (%s) failed at step %d", live.id, live.episode.config, live.episode.steps + 1)
        live.error = f"the simulator failed at step {live.episode.steps + 1}: {type(exc).__name__}: {exc}"
        raise StepFailed(live.error) from exc


def _play(live: LiveEpisode, n: int) -> list[dict[str, Any]]:
    """Play up to n steps (worker thread), stopping at the end of the episode."""
    ep = live.episode
    out = []
    for _ in range(n):
        if ep.done:
            break
        out.append(convert.step_out(_step(live), ep))
    return out


def _play_one(live: LiveEpisode) -> dict[str, Any]:
    """One stream message: the step and the decision that chose it (worker thread)."""
    step = convert.step_out(_step(live), live.episode)
    return {"type": "step", "step": step, "decision": convert.decision_summary(live.episode)}


def _ensure_steppable(live: LiveEpisode) -> None:
    """409 when the episode is over or broken."""
    ep = live.episode
    if live.error is not None:
        raise ApiError(409, f"episode {live.id!r} cannot go on: {live.error}")
    if ep.done:
        raise ApiError(409, f"episode {live.id!r} is over (terminal: {ep.terminal}); create a new one")


@router.post(
    "",
    status_code=201,
    response_model=EpisodeOut,
    dependencies=MUTATING,
    operation_id="createEpisode",
    responses={201: {"description": "The new episode", "links": EPISODE_LINKS}, 503: WARMING_RESPONSE},
)
async def create_episode(body: EpisodeCreate, request: Request) -> dict:
    """Start an episode (its initial scene is simulated off the event loop); evicts the LRU episode when full."""
    config = build_config(body, _settings(request))
    await wait_ready(request.app.state.warmup, config.planner)  # its kernels compile first (server.warmup_routes)
    try:
        episode = await run_in_threadpool(Episode, config)
    except ValueError as exc:  # a planner or model setting the core rejects
        raise bad_field("planner" if "planner" in str(exc) else "body", str(exc)) from exc
    history = EpisodeHistory(_settings(request).history_full_steps)
    await run_in_threadpool(history.record, episode)
    live, evicted = _registry(request).add(episode)
    live.history = history
    return episode_out(live, evicted)


@router.get("", response_model=EpisodeListOut, operation_id="listEpisodes")
async def list_episodes(request: Request) -> dict:
    """The live episodes, least recently used first."""
    reg = _registry(request)
    return {
        "episodes": [
            {
                "id": e.id,
                "planner": e.episode.config.planner,
                "seed": e.episode.config.seed,
                "steps": e.episode.steps,
                "done": e.episode.done,
                "terminal": e.episode.terminal,
                "last_used": e.last_used,
            }
            for e in reg.list()
        ],
        "max_live_episodes": reg.max_live,
    }


@router.get("/{episode_id}", response_model=EpisodeOut, operation_id="getEpisode")
async def get_episode(episode_id: str, request: Request) -> dict:
    """An episode's configuration, state and record so far."""
    live = _registry(request).get(episode_id)
    async with live.lock:
        return episode_out(live)


@router.post("/{episode_id}/step", response_model=StepsOut, dependencies=MUTATING, operation_id="stepEpisode")
async def step_episode(episode_id: str, request: Request, body: Annotated[StepRequest | None, Body()] = None) -> dict:
    """Play `n` steps (planning in a worker thread, one request per episode at a time); 409 once it is over."""
    n = 1 if body is None else body.n
    limit = _settings(request).max_steps_per_request
    if n > limit:
        raise bad_field("n", f"at most {limit} steps per request on this server")
    live = _registry(request).get(episode_id)
    async with live.lock:
        ep = live.episode
        _ensure_steppable(live)
        steps = []
        try:
            # One step per worker-thread call, so a client that has gone away stops the planning between steps.
            for _ in range(n):
                if ep.done or await request.is_disconnected():
                    break
                async with planning_slot(request):
                    steps += await run_in_threadpool(_play, live, 1)
        except StepFailed as exc:
            raise ApiError(409, f"episode {live.id!r}: {exc}") from None
        finally:
            await run_in_threadpool(_registry(request).account, live)
        return {
            "id": live.id,
            "steps": steps,
            "done": ep.done,
            "terminal": ep.terminal,
            "record": convert.record_out(ep),
        }


@router.get("/{episode_id}/decision", response_model=DecisionOut, operation_id="getDecision")
async def get_decision(
    episode_id: str,
    request: Request,
    max_nodes: int = Query(DECISION_NODES, ge=1, le=10_000_000, description="keep the first max_nodes nodes"),
    max_depth: int | None = Query(None, ge=0, le=DEPTH_MAX, description="keep nodes at most this deep"),
    rollouts: bool = Query(False, description="also send the kept nodes' rollout trajectories (large)"),
) -> Response:
    """The last decision: root values and visits, and its search tree (nodes, edges, values, visits, rollouts).

    Built and encoded in a worker thread (server.offloop), at most max_tree_bytes of tree; a large tree (rollouts,
    or more than the default nodes) needs the API key when one is set; busy or slow builds answer 503 + Retry-After."""
    cap = _settings(request).max_tree_nodes
    if max_nodes > cap:
        raise bad_field("max_nodes", f"at most {cap} nodes per request on this server")
    if (rollouts or max_nodes > DECISION_NODES) and not key_ok(_settings(request).api_key, request_key(request)):
        raise ApiError(401, f"a large tree (rollouts, max_nodes > {DECISION_NODES}) needs the {API_KEY_HEADER} header")
    live = _registry(request).get(episode_id)
    async with live.lock:  # only to take the references: a step makes a new decision, it never edits this one
        ep = live.episode
        summary = convert.decision_summary(ep)
        decision = ep.last_decision
        steps = ep.steps
    limit = _settings(request).max_tree_bytes

    def build() -> dict[str, Any]:
        tree = None
        if decision is not None:
            record = decision.tree
            if record and not rollouts:
                record = {k: v for k, v in record.items() if not k.startswith("rollout")}
            tree = _tree_within(record, max_nodes, max_depth, limit)
        return {"id": live.id, "steps": steps, "action_names": list(P.ACTION_NAMES), "decision": summary, "tree": tree}

    # A decision never changes until the next step: built once per (episode, step, request), concurrent asks share it.
    cache_key = ("decision", live.id, steps, max_nodes, max_depth, rollouts)
    return await json_off_loop(request, live.id, build, cache_key=cache_key)


def _tree_within(tree: Any, max_nodes: int, max_depth: int | None, max_bytes: int) -> RawJSON | None:
    """TreeOut cut to max_nodes / max_depth and, when its JSON is larger than max_bytes, to fewer nodes (in
    proportion, then halving) until it fits; `cut_to_bytes` says so (issue 10 defect 5: nodes differ in size).  Its
    JSON text, encoded once, in pieces (server.offloop.json_text); the tree is ASCII, so characters are bytes."""
    out = convert.tree_out(tree, max_nodes, max_depth)
    if out is None:
        return None
    text = json_text(out)
    while len(text) > max_bytes and out["n_nodes"] > 1:
        n = max(1, min(out["n_nodes"] // 2, int(out["n_nodes"] * max_bytes / len(text))))
        out = convert.tree_out(tree, n, max_depth)
        out["cut_to_bytes"] = max_bytes
        text = json_text(out)
    return text


@router.get("/{episode_id}/belief", response_model=BeliefOut, operation_id="getBelief")
async def get_belief(
    episode_id: str,
    request: Request,
    bins: int = Query(20, ge=2, le=200, description="histogram bins over aggressiveness [0, 1]"),
    particles: int = Query(0, ge=0, le=2000, description="particle aggressiveness values to sample per car"),
) -> dict:
    """Per-car belief histograms and means (when the planner filters) next to the true parameters."""
    live = _registry(request).get(episode_id)
    async with live.lock:
        ep = live.episode
        rng = np.random.default_rng(ep.steps)
        out = await run_in_threadpool(convert.belief_out, ep, bins, particles, rng)
    out["id"] = live.id
    return out


@router.delete(
    "/{episode_id}", status_code=204, dependencies=MUTATING, response_class=Response, operation_id="deleteEpisode"
)
async def delete_episode(episode_id: str, request: Request) -> Response:
    """Forget an episode."""
    _registry(request).remove(episode_id)
    return Response(status_code=204)


# ---------------------------------------------------------------------------------------------------------- stream
async def _close(ws: WebSocket, code: int, status: int, detail: str) -> None:
    """Send an error message and close."""
    with contextlib.suppress(Exception):
        await ws.send_json({"type": "error", "status": status, "detail": detail})
        await ws.close(code=code, reason=detail[:120])


STREAM_COMMANDS = ("pause", "play", "step", "stop", "interval")
BAD_FRAME = "_bad_frame"  # internal: the reader got a frame it cannot use (binary, not JSON, not an object)
MAX_INTERVAL_S = 60.0


def _interval_value(raw: Any) -> float:
    """A stream interval in [0, MAX_INTERVAL_S] seconds (finite); ValueError naming `value` otherwise."""
    if isinstance(raw, bool) or not isinstance(raw, int | float) or not math.isfinite(raw):
        raise ValueError(f"value: the interval must be a finite number of seconds, got {echo(repr(raw))}")
    if not 0.0 <= raw <= MAX_INTERVAL_S:
        raise ValueError(f"value: the interval must be in [0, {MAX_INTERVAL_S:g}] seconds, got {raw}")
    return float(raw)


async def _read_commands(ws: WebSocket, commands: asyncio.Queue[dict]) -> None:
    """Client frames to commands until the socket closes; a frame it cannot use becomes a BAD_FRAME command (the
    stream answers with an error and goes on), so one bad frame never stops the reader.  Always ends with a
    "disconnect" command, so the stream loop ends with its socket."""
    try:
        while True:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                break
            text = message.get("text")
            if text is None:
                await commands.put({"cmd": BAD_FRAME, "detail": "body: binary frames are not accepted; send JSON text"})
                continue
            try:
                cmd = json.loads(text)
            except ValueError:
                await commands.put({"cmd": BAD_FRAME, "detail": 'body: not JSON; send {"cmd": ...}'})
                continue
            if not isinstance(cmd, dict):
                await commands.put({"cmd": BAD_FRAME, "detail": 'body: send a JSON object {"cmd": ...}'})
                continue
            await commands.put(cmd)
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        commands.put_nowait({"cmd": "disconnect"})


def _float_param(ws: WebSocket, name: str, default: float, lo: float, hi: float) -> float:
    """A float query parameter within [lo, hi] (ValueError naming it otherwise)."""
    raw = ws.query_params.get(name)
    if raw is None:
        return default
    try:
        v = float(raw)
    except ValueError:
        raise ValueError(f"{name}: not a number: {echo(raw)}") from None
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{name}: must be in [{lo:g}, {hi:g}], got {echo(raw)}")
    return v


async def _stream_auth(ws: WebSocket) -> bool:
    """Whether the stream may play: no key configured, the X-API-Key header, a link token for this stream
    (POST /api/links), or else a first message ``{"cmd": "auth", "key": "..."}`` within header_timeout_s (a
    browser's WebSocket cannot send headers; a key in the URL would land in access logs, issue 28 item 2).  Closes
    the socket (4401, or 4429 while the client's wrong keys are throttled) when not."""
    s = _settings(ws)
    if authorised(ws, STREAM):
        return True
    throttle = key_throttle(ws.app)
    wait = throttle.retry_after(client_of(ws.scope))
    if wait > 0:
        await _close(ws, 4429, 429, too_many_guesses(wait)[0])
        return False
    try:
        first = json.loads(await asyncio.wait_for(ws.receive_text(), s.header_timeout_s))
    except (TimeoutError, ValueError, KeyError, RuntimeError, WebSocketDisconnect):
        first = None
    given = first.get("key") if isinstance(first, dict) and first.get("cmd") == "auth" else None
    if isinstance(given, str) and key_ok(s.api_key, given):
        return True
    if given is not None:
        throttle.failed(client_of(ws.scope))
    detail = f'missing or wrong key: send the {API_KEY_HEADER} header or first {{"cmd": "auth", "key": ...}}'
    await _close(ws, 4401, 401, detail)
    return False


@router.websocket("/{episode_id}/stream")
async def stream_episode(ws: WebSocket, episode_id: str) -> None:
    """Auto-play: one {"type": "step"} message per step (state and decision summary), then {"type": "done"}.

    Query: `interval` seconds between steps, `steps` maximum steps to play, `paused=1` to start paused.  On a keyed
    server: the X-API-Key header, a `token` from POST /api/links, or a first message {"cmd": "auth", "key": ...}
    (answered by the hello).  Client messages: {"cmd": "pause" | "play" | "step" | "stop"} and
    {"cmd": "interval", "value": seconds}. Close codes: 4401 auth, 4429 throttled, 4404 unknown episode,
    4422 bad parameter.
    """
    await ws.accept()
    s = _settings(ws)
    if not await _stream_auth(ws):
        return
    reg = _registry(ws)
    try:
        live = reg.get(episode_id)
    except ApiError as exc:
        await _close(ws, 4404, 404, exc.detail)
        return
    try:
        interval = _float_param(ws, "interval", s.stream_interval, 0.0, MAX_INTERVAL_S)
        max_steps = int(_float_param(ws, "steps", 1e9, 1, 1e9))
    except ValueError as exc:
        await _close(ws, 4422, 422, str(exc))
        return
    paused = ws.query_params.get("paused", "0").lower() in ("1", "true", "yes")
    commands: asyncio.Queue[dict] = asyncio.Queue()
    reader_task = asyncio.create_task(_read_commands(ws, commands))
    played = 0
    try:
        async with live.lock:
            hello = episode_out(live)
        await ws.send_json({"type": "hello", "episode": hello})
        while played < max_steps:
            single = False
            # Wait `interval` (or until a command while paused), applying commands as they come.
            deadline = asyncio.get_running_loop().time() + interval
            while True:
                timeout = None if paused else max(0.0, deadline - asyncio.get_running_loop().time())
                try:
                    cmd = await asyncio.wait_for(commands.get(), timeout) if timeout != 0.0 else commands.get_nowait()
                except (TimeoutError, asyncio.QueueEmpty):
                    break
                kind = cmd.get("cmd")
                if kind in ("disconnect", "stop"):
                    return
                if kind == "pause":
                    paused = True
                elif kind == "play":
                    paused = False
                elif kind == "step":
                    single = True
                    break
                elif kind == "interval":
                    try:
                        interval = _interval_value(cmd.get("value"))
                    except ValueError as exc:
                        await ws.send_json({"type": "error", "status": 422, "detail": str(exc)})
                elif kind == BAD_FRAME:
                    await ws.send_json({"type": "error", "status": 400, "detail": cmd["detail"]})
                else:
                    detail = f"cmd: unknown command {echo(str(kind))}; send {', '.join(STREAM_COMMANDS)}"
                    await ws.send_json({"type": "error", "status": 422, "detail": detail})
            if paused and not single:
                continue
            try:
                live = reg.get(episode_id)
            except ApiError as exc:
                await _close(ws, 4404, 404, exc.detail + " (deleted or evicted)")
                return
            async with live.lock:
                if live.episode.done:
                    break
                try:
                    _ensure_steppable(live)
                    async with planning_slot(ws):
                        msg = await run_in_threadpool(_play_one, live)
                    await run_in_threadpool(reg.account, live)
                except (StepFailed, ApiError) as exc:
                    await _close(ws, 4409, 409, str(exc))
                    return
            played += 1
            await ws.send_json(msg)
            if live.episode.done:
                break
        async with live.lock:
            record = convert.record_out(live.episode)
        await ws.send_json({"type": "done", "done": live.episode.done, "played": played, "record": record})
        await ws.close(code=1000)
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        reader_task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await reader_task
