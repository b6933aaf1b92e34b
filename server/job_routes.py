"""Jobs: submit sweeps, follow their progress, fetch cells, episodes and plots, cancel (built on the jobs package).

The store and the runner live in ``app.state`` (created in the lifespan by :func:`start_jobs`). Reads go to the
SQLite store in worker threads, so another process (e.g. ``lanechange sweep`` on the same file) can run jobs too.

Length (about 510 lines, over the project's 500): every route under ``/api/jobs/{id}`` shares the job lookup, the
store's worker-thread reads and the CSV and attachment helpers here; the plots are the next part to move out.
"""

from __future__ import annotations

import asyncio
import csv
import functools
import io
import json
import logging
import math
import re
import time
from collections.abc import AsyncIterator
from typing import Any, Literal

from fastapi import APIRouter, Depends, FastAPI, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse
from pydantic import ValidationError

from lanechange.jobs.provenance import OtherCodeError, check_same_code, code_fields
from lanechange.server import plots
from lanechange.server.errors import ERROR_RESPONSES, ApiError, bad_field, echo, field_path, not_found
from lanechange.server.schemas import (
    BrakeHistogramsOut,
    CellsOut,
    EpisodeRowsOut,
    JobCreate,
    JobErrorsOut,
    JobListOut,
    JobOut,
    PlotListOut,
    PlotReferenceOut,
)
from lanechange.server.security import require_api_key
from lanechange.server.settings import ServerSettings

log = logging.getLogger("lanechange.server")

router = APIRouter(prefix="/api/jobs", tags=["jobs"], responses=ERROR_RESPONSES)
plots_router = APIRouter(prefix="/api/plots", tags=["jobs"], responses=ERROR_RESPONSES)
MUTATING = [Depends(require_api_key)]
TERMINAL = ("done", "failed", "cancelled")
STATUSES = ("queued", "running", "done", "failed", "cancelled")
_ID = re.compile(r"^[0-9]{1,15}$")
JOB_LINKS = {
    op: {"operationId": op, "parameters": {"job_id": "$response.body#/id"}}
    for op in ("getJob", "cancelJob", "getCells", "getJobEpisodes", "getJobErrors", "listPlots")
}
# The fields the episode table sorts by (the SPEC §8 record's, jobs.store.EPISODE_FIELDS, plus the row keys).
EPISODE_SORT_KEYS = (
    "cell",
    "episode",
    "planner",
    "lam",
    "rho",
    "success",
    "seed",
    "terminal",
    "steps",
    "distance",
    "hard_brakes",
    "unsafe",
    "min_speed",
    "mean_plan_ms",
    "max_plan_ms",
    "elapsed_s",
)
PLANNER_NAME_MAX = 64  # characters of a planner filter (every planner name is far shorter)
CSV_RESPONSE: dict[int | str, dict[str, Any]] = {200: {"content": {"application/json": {}, "text/csv": {}}}}


# ---------------------------------------------------------------------------------------------------------- lifespan
def start_jobs(app: FastAPI, settings: ServerSettings) -> None:
    """Open the store (created on first use), re-queue interrupted jobs and start the runner thread."""
    from lanechange.jobs.runner import JobRunner
    from lanechange.jobs.store import Store

    store = Store(settings.db_path)
    runner = JobRunner(store, backend=settings.job_backend, workers=settings.workers, ray_address=settings.ray_address)
    progress: dict[int, Any] = {}
    runner.subscribe(lambda p: progress.__setitem__(p.job_id, p))
    runner.start()
    app.state.store = store
    app.state.runner = runner
    app.state.job_progress = progress


def stop_jobs(app: FastAPI) -> None:
    """Stop the runner (a running job goes back to the queue and resumes on the next start); close the store."""
    runner = getattr(app.state, "runner", None)
    if runner is not None:
        try:
            runner.stop()
        except Exception:
            log.exception("stopping the job runner failed")
        app.state.runner = None
    store = getattr(app.state, "store", None)
    if store is not None:
        store.close()
        app.state.store = None


# ---------------------------------------------------------------------------------------------------------- helpers
def _store(request: Request) -> Any:
    store = request.app.state.store
    if store is None:
        raise ApiError(503, "the job store is not running on this server")
    return store


def _runner(request: Request) -> Any:
    runner = request.app.state.runner
    if runner is None:
        raise ApiError(503, "the job runner is not running on this server")
    return runner


def _job_id(raw: str) -> int:
    """A job id from the path; anything that is not a stored id is a 404."""
    if not _ID.match(raw):
        raise not_found("job", raw)
    return int(raw)


async def _get_job(request: Request, raw: str) -> dict[str, Any]:
    """The stored job, or 404."""
    job_id = _job_id(raw)
    job = await run_in_threadpool(_store(request).get_job, job_id)
    if job is None:
        raise not_found("job", raw)
    return job


def job_out(job: dict[str, Any], progress: dict[int, Any] | None = None) -> dict[str, Any]:
    """JobOut from a store row, with the ETA of the runner's latest progress snapshot while running; a run that
    ended but whose end the store refused (a full disk) shows its real end from that snapshot (issue 19, D1)."""
    total, done, failed = int(job["total"]), int(job["episodes_done"]), int(job["episodes_failed"])
    rate = eta = None
    snap = (progress or {}).get(job["id"])
    status, error = job["status"], job.get("error")
    if status == "running" and snap is not None and snap.status in TERMINAL:
        status, error = snap.status, snap.error
    elif status == "running" and snap is not None and snap.rate > 0:
        rate = float(snap.rate)
        eta = max(total - done - failed, 0) / rate
    spec = job["spec"]
    n_cells = len(spec.get("planners", [])) * len(spec.get("lams", [])) * len(spec.get("rhos", []))
    n_cells *= len(spec.get("plan_rhos") or [None]) * len(spec.get("expansions", []))
    return {
        "id": int(job["id"]),
        "status": status,
        "study": job["study"],
        "spec": spec,
        "cells": n_cells,
        "total": total,
        "done": done,
        "failed": failed,
        "progress": min(1.0, (done + failed) / total) if total else 1.0,
        "eta_s": eta,
        "rate": rate,
        "created_at": job.get("created_at"),
        "started_at": job.get("started_at"),
        "finished_at": job.get("finished_at"),
        "updated_at": job.get("updated_at"),
        "error": error,
        "runs": int(job.get("runs") or 0),
        **code_fields(job),
    }


def _progress(request: Request) -> dict[int, Any]:
    return getattr(request.app.state, "job_progress", {})


def _spec_errors(exc: ValidationError) -> ApiError:
    """A 422 naming the spec field(s) from a JobSpec validation error."""
    items = []
    for e in exc.errors():
        msg = str(e.get("msg", "invalid")).removeprefix("Value error, ")
        field = field_path(tuple(x for x in e.get("loc", ()) if not isinstance(x, int)))
        if field == "body":  # whole-spec checks say which field in the message ("episodes: ...")
            head = msg.split(":", 1)[0]
            field = head if head in JobCreate.model_fields else "body"
        items.append({"field": field, "message": msg, "type": str(e.get("type", "value_error"))})
    detail = "; ".join(
        f"{i['field']}: {i['message']}" if not i["message"].startswith(i["field"]) else i["message"] for i in items
    )
    return ApiError(422, detail or "invalid job spec", items=items)


def _csv(rows: list[dict[str, Any]], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in columns})
    return buf.getvalue()


def _clean(v: Any) -> Any:
    """NaN / infinity as None (valid JSON)."""
    return None if isinstance(v, float) and not math.isfinite(v) else v


# ---------------------------------------------------------------------------------------------------------- routes
@router.post(
    "",
    status_code=201,
    response_model=JobOut,
    dependencies=MUTATING,
    operation_id="submitJob",
    responses={
        200: {"model": JobOut, "description": "An identical unfinished job was resumed", "links": JOB_LINKS},
        201: {"description": "The new job", "links": JOB_LINKS},
    },
)
async def submit_job(body: JobCreate, request: Request, response: Response) -> dict:
    """Queue a sweep; an identical spec with an unfinished job resumes that job instead (200, resumed: true), and
    one whose job finished returns that job (200, existing: true) unless `force` is set."""
    from lanechange.jobs.spec import JobSpec, parse_spec

    s = request.app.state.settings
    data = body.model_dump(exclude_none=True, exclude={"force", "allow_other_code"})
    # Left out, the search budget defaults to the spec's unless this server caps it lower.
    data.setdefault("iterations", min(JobSpec.model_fields["iterations"].default, s.max_iterations))
    data.setdefault("depth", min(JobSpec.model_fields["depth"].default, s.max_depth))
    # The service's caps first (schemas.SERVER_CAPPED): they are the one upper limit a client meets.
    if data["iterations"] > s.max_iterations:
        raise bad_field("iterations", f"at most {s.max_iterations} iterations per decision on this server")
    if data["depth"] > s.max_depth:
        raise bad_field("depth", f"at most depth {s.max_depth} on this server")
    try:
        spec = parse_spec(data, context={"max_episodes": s.max_job_episodes})
    except ValidationError as exc:
        raise _spec_errors(exc) from None
    store, runner = _store(request), _runner(request)
    if not body.force:
        # The same spec already ran to the end: its results are stored, so return that job instead of rerunning.
        finished = await run_in_threadpool(store.find_done, spec.spec_hash())
        if finished is not None:
            try:
                check_same_code(finished, allow=body.allow_other_code)
            except OtherCodeError as exc:
                raise ApiError(409, str(exc)) from None
            response.status_code = 200
            return {**job_out(finished, _progress(request)), "resumed": False, "existing": True}
    existing = await run_in_threadpool(store.find_unfinished, spec.spec_hash())
    try:
        job_id = await run_in_threadpool(functools.partial(runner.submit, spec, allow_other_code=body.allow_other_code))
    except OtherCodeError as exc:
        raise ApiError(409, str(exc)) from None
    # The last run's final snapshot (failed, with its error) is not this run's: without it the job reads `queued`
    # (then `running`) at once, not `failed` until the new run's first snapshot (issue 28).
    snap = _progress(request).get(job_id)
    if snap is not None and snap.status in TERMINAL:
        _progress(request).pop(job_id, None)
    job = await run_in_threadpool(store.get_job, job_id)
    request.app.state.job_cache.pop(job_id, None)
    out = job_out(job, _progress(request))
    out["resumed"] = existing is not None and int(existing["id"]) == job_id
    if out["resumed"]:
        response.status_code = 200
    return out


@router.get("", response_model=JobListOut, operation_id="listJobs")
async def list_jobs(
    request: Request,
    status: Literal["queued", "running", "done", "failed", "cancelled"] | None = Query(None),
    limit: int = Query(100, ge=1, le=1000),
) -> dict:
    """Jobs, newest first, optionally only those with one status."""
    store = _store(request)
    jobs = await run_in_threadpool(store.list_jobs, status, limit)
    labels = await run_in_threadpool(store.labels, [int(j["id"]) for j in jobs])
    progress = _progress(request)
    return {"jobs": [{**job_out(j, progress), "label": labels.get(int(j["id"]))} for j in jobs]}


@router.get("/{job_id}", response_model=JobOut, operation_id="getJob")
async def get_job(job_id: str, request: Request) -> Response:
    """A job's status, progress and ETA (cached for status_cache_s, so many pollers cost one store read)."""
    jid = _job_id(job_id)
    cache: dict[int, tuple[float, bytes]] = request.app.state.job_cache
    now = time.monotonic()
    hit = cache.get(jid)
    if hit is None or hit[0] <= now:
        labels = await run_in_threadpool(_store(request).labels, [jid])
        out = job_out(await _get_job(request, job_id), _progress(request))
        body = JobOut.model_validate({**out, "label": labels.get(jid)})
        if len(cache) > 1000:
            cache.clear()
        hit = cache[jid] = (now + request.app.state.settings.status_cache_s, body.model_dump_json().encode())
    return Response(hit[1], media_type="application/json")


@router.delete("/{job_id}", response_model=JobOut, dependencies=MUTATING, operation_id="cancelJob")
async def cancel_job(
    job_id: str,
    request: Request,
    purge: bool = Query(False, description="delete a finished job with its episodes instead (409 while it runs)"),
) -> dict:
    """Cancel a queued or running job (the runner stops within a few seconds); 409 when it already finished.
    With `purge`, delete a finished (done, failed or cancelled) job and everything stored for it."""
    job = await _get_job(request, job_id)
    if purge:
        if job["status"] not in TERMINAL:
            raise ApiError(409, f"job {job['id']} is {job['status']}; cancel it before deleting it")
        out = job_out(job, _progress(request))
        await run_in_threadpool(_store(request).delete_job, int(job["id"]))
        request.app.state.job_cache.pop(int(job["id"]), None)
        return {**out, "deleted": True}
    if job["status"] in ("done", "failed"):
        raise ApiError(409, f"job {job['id']} is already {job['status']}; nothing to cancel")
    await run_in_threadpool(_runner(request).cancel, int(job["id"]))
    request.app.state.job_cache.pop(int(job["id"]), None)
    return job_out(await _get_job(request, job_id), _progress(request))


@router.get("/{job_id}/cells", response_model=CellsOut, responses=CSV_RESPONSE, operation_id="getCells")
async def get_cells(job_id: str, request: Request, format: Literal["json", "csv"] = Query("json")) -> Any:
    """Per-cell aggregates (success, unsafe, hard brakes per km, safe-and-successful, standard errors, Hoeffding).

    `hard_brakes_per_km` is the paper's mean of the episodes' rates 1000 * hard_brakes / distance (m);
    `hard_brakes_per_km_total` is the ratio of totals (all hard brakes / all km driven)."""
    from lanechange.jobs.aggregate import aggregate_job, cells_to_csv

    job = await _get_job(request, job_id)
    cells = await run_in_threadpool(aggregate_job, _store(request), int(job["id"]))
    if format == "csv":
        return Response(cells_to_csv(cells), media_type="text/csv", headers=_attachment(f"job{job['id']}-cells.csv"))
    return {"id": int(job["id"]), "cells": [{k: _clean(v) for k, v in c.to_dict().items()} for c in cells]}


@router.get("/{job_id}/brake-histograms", response_model=BrakeHistogramsOut, operation_id="getBrakeHistograms")
async def get_brake_histograms(job_id: str, request: Request) -> Any:
    """Per cell, the histogram of its episodes' hard brakes per km (1000 * hard_brakes / distance): how many
    episodes never braked and the spread of the others' rates, the heavy tail behind the cell's mean (issue 32)."""
    from lanechange.jobs.aggregate import rate_histograms

    job = await _get_job(request, job_id)
    cells = await run_in_threadpool(rate_histograms, _store(request), int(job["id"]))
    return {"id": int(job["id"]), "cells": cells}


@router.get("/{job_id}/episodes", response_model=EpisodeRowsOut, responses=CSV_RESPONSE, operation_id="getJobEpisodes")
async def get_episodes(
    job_id: str,
    request: Request,
    format: Literal["json", "csv"] = Query("json"),
    cell: int | None = Query(None, ge=0, le=10**9, description="only this cell"),
    planner: str | None = Query(None, max_length=PLANNER_NAME_MAX, description="only this planner's episodes"),
    unsafe: bool | None = Query(
        None, description="only episodes with (true) or without (false) a hard brake or a too-slow car"
    ),
    success: bool | None = Query(None, description="only successful (true) or failed (false) episodes"),
    terminal: Literal["lane", "distance", "steps", "brake", "speed"] | None = Query(
        None, description="only this terminal reason"
    ),
    sort: Literal[EPISODE_SORT_KEYS] | None = Query(None, description="order by this field (then cell, episode)"),
    order: Literal["asc", "desc"] = Query("asc", description="sort direction"),
    offset: int = Query(0, ge=0, le=10**9, description="JSON only: skip this many rows"),
    limit: int = Query(1000, ge=1, le=100_000, description="JSON only: at most this many rows"),
) -> Any:
    """Stored episode rows with every SPEC §8 field (JSON pages, or the whole table as CSV), filtered and sorted;
    `total` counts the rows that match the filters."""
    from lanechange.jobs.store import RECORD_KEYS

    job = await _get_job(request, job_id)
    store = _store(request)
    jid = int(job["id"])
    columns = ["job_id", "cell", "episode", *RECORD_KEYS, "elapsed_s", "run"]
    filters = (("planner", planner), ("unsafe", unsafe), ("success", success), ("terminal", terminal))
    where = {k: v for k, v in filters if v is not None}
    query = {"where": where, "sort": sort, "descending": order == "desc"}
    if format == "csv":

        def table() -> str:
            return _csv(list(store.episodes(jid, cell, **query)), columns)

        text = await run_in_threadpool(table)
        return Response(text, media_type="text/csv", headers=_attachment(f"job{jid}-episodes.csv"))

    def page() -> tuple[int, list[dict[str, Any]]]:
        rows = list(store.episodes(jid, cell, **query, offset=offset, limit=limit))
        return store.count_episodes(jid, cell, where=where), [{k: _clean(v) for k, v in r.items()} for r in rows]

    total, rows = await run_in_threadpool(page)
    return {"id": jid, "total": total, "offset": offset, "rows": rows}


@router.get("/{job_id}/errors", response_model=JobErrorsOut, operation_id="getJobErrors")
async def get_errors(job_id: str, request: Request, limit: int = Query(100, ge=1, le=10_000)) -> dict:
    """Episodes that raised, with their tracebacks (the job goes on without them)."""
    job = await _get_job(request, job_id)
    errors = await run_in_threadpool(_store(request).errors, int(job["id"]), limit)
    return {"id": int(job["id"]), "errors": errors}


@router.get("/{job_id}/plots", response_model=PlotListOut, operation_id="listPlots")
async def get_plot_list(job_id: str, request: Request) -> dict:
    """The plots this job's grid supports (Pareto fronts, correlation, robustness), with their URLs."""
    job = await _get_job(request, job_id)
    names = await run_in_threadpool(plots.list_plots, _store(request), job)
    base = f"/api/jobs/{job['id']}/plots"
    return {
        "id": int(job["id"]),
        "plots": [{"name": n, "title": t, "svg": f"{base}/{n}.svg", "png": f"{base}/{n}.png"} for n, t in names],
    }


@plots_router.get("/reference", response_model=PlotReferenceOut, operation_id="getPlotReference")
async def get_plot_reference() -> dict:
    """The paper's Scenario 2 curves (success against hard brakes per km, per planner) and each planner's plot
    style: what the browser's interactive plots overlay and colour by."""
    return await run_in_threadpool(plots.reference_curves)


async def _plot(request: Request, job_id: str, name: str, fmt: str) -> Response:
    job = await _get_job(request, job_id)
    data = await run_in_threadpool(plots.render_plot, _store(request), job, name, fmt)
    if data is None:
        names = [n for n, _ in await run_in_threadpool(plots.list_plots, _store(request), job)]
        raise ApiError(404, f"plot {echo(name)} not found for job {job['id']}; available: {', '.join(names) or 'none'}")
    return Response(data, media_type=plots.MEDIA[fmt], headers={"Cache-Control": "no-cache"})


@router.get(
    "/{job_id}/plots/{name}.svg",
    response_class=Response,
    operation_id="getPlotSvg",
    responses={200: {"content": {"image/svg+xml": {}}, "description": "The plot as SVG"}},
)
async def get_plot_svg(job_id: str, name: str, request: Request) -> Response:
    """One plot as SVG (names from GET /api/jobs/{id}/plots, e.g. pareto_unsafe_rho0)."""
    return await _plot(request, job_id, name, "svg")


@router.get(
    "/{job_id}/plots/{name}.png",
    response_class=Response,
    operation_id="getPlotPng",
    responses={200: {"content": {"image/png": {}}, "description": "The plot as PNG"}},
)
async def get_plot_png(job_id: str, name: str, request: Request) -> Response:
    """One plot as PNG."""
    return await _plot(request, job_id, name, "png")


@router.get(
    "/{job_id}/events",
    responses={200: {"content": {"text/event-stream": {}}, "description": "Server-sent events"}},
    response_class=Response,
    operation_id="jobEvents",
)
async def job_events(job_id: str, request: Request) -> StreamingResponse:
    """Server-sent events: `progress` (a JobOut) whenever it changes, then one `done` with the final JobOut."""
    job = await _get_job(request, job_id)
    store = _store(request)
    interval = request.app.state.settings.events_interval
    jid = int(job["id"])

    async def events() -> AsyncIterator[str]:
        last: tuple | None = None
        last_sent = time.monotonic()
        while True:
            current = await run_in_threadpool(store.get_job, jid)
            if current is None:
                yield _sse("error", {"status": 404, "detail": f"job {jid} was deleted"})
                return
            out = job_out(current, _progress(request))
            key = (out["status"], out["done"], out["failed"])
            if key != last:
                yield _sse("progress", out)
                last, last_sent = key, time.monotonic()
            if out["status"] in TERMINAL:
                yield _sse("done", out)
                return
            if time.monotonic() - last_sent > 15.0:
                yield ": keep-alive\n\n"
                last_sent = time.monotonic()
            if await request.is_disconnected():
                return
            await asyncio.sleep(interval)

    headers = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}
    return StreamingResponse(events(), media_type="text/event-stream", headers=headers)


def _sse(event: str, data: dict[str, Any]) -> str:
    """One server-sent event."""
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"


def _attachment(name: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{name}"'}
