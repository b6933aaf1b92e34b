"""One error shape for every 4xx: a message naming the field, plus the per-field list (schemas.ErrorOut)."""

from __future__ import annotations

import errno
import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError, WebSocketRequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from lanechange.server.schemas import ErrorOut

log = logging.getLogger("lanechange.server")

# Shared `responses=` entries so the OpenAPI schema documents every error the routes can answer.
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    400: {"model": ErrorOut, "description": "Bad request"},
    401: {"model": ErrorOut, "description": "Missing or wrong X-API-Key"},
    404: {"model": ErrorOut, "description": "Unknown id"},
    409: {
        "model": ErrorOut,
        "description": "Conflict with the resource's state (episode over or broken, job finished)",
    },
    413: {"description": "Request body too large"},
    422: {"model": ErrorOut, "description": "Invalid input; the message names the field"},
    429: {
        "model": ErrorOut,
        "description": "Too many wrong API keys or link tokens from this client, or from all (retry after Retry-After)",
    },
    503: {
        "model": ErrorOut,
        "description": "The job store or runner is not running, or cannot write now (a read-only store), or the "
        "server is busy (Retry-After)",
    },
    507: {"model": ErrorOut, "description": "The disk holding the job store or the recordings is full"},
}
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})
"""OS errors of a write that found no room: the disk, the quota, or the largest file allowed."""


class ApiError(Exception):
    """An error with a status code, a message and (for bad input) the field it concerns."""

    def __init__(
        self,
        status: int,
        detail: str,
        field: str | None = None,
        type_: str = "value_error",
        items: list[dict[str, str]] | None = None,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(detail)
        self.headers = headers or {}
        self.status = status
        self.detail = detail
        self.field = field
        self.type = type_
        self.items = items

    def body(self) -> dict[str, Any]:
        """The ErrorOut body."""
        if self.items is not None:
            return {"detail": self.detail, "errors": self.items}
        errors = [] if self.field is None else [{"field": self.field, "message": self.detail, "type": self.type}]
        named = self.field is None or self.detail.startswith(self.field)
        text = self.detail if named else f"{self.field}: {self.detail}"
        return {"detail": text, "errors": errors}


def storage_error(message: str, *, full: bool) -> ApiError:
    """A write that failed on the server's disk: 507 when it is full, else 503 (read-only, gone), in the ErrorOut
    shape with field `storage` (issue 19, D4)."""
    return ApiError(507 if full else 503, message, field="storage", type_="storage_error")


def bad_field(field: str, message: str) -> ApiError:
    """A 422 for one field."""
    return ApiError(422, message, field=field)


def echo(text: str) -> str:
    """A client-supplied string for a message: its repr, cut short with its length said (core.bounds.short_repr)."""
    from lanechange.core.bounds import short_repr

    return short_repr(text)


def not_found(kind: str, id_: str) -> ApiError:
    """A 404 for an unknown id (a long id is not echoed back whole)."""
    return ApiError(404, f"{kind} {echo(id_)} not found")


def field_path(loc: tuple[Any, ...] | list[Any]) -> str:
    """Dotted field name from a pydantic location, without the body / query / path prefix."""
    parts = list(loc)
    if parts and parts[0] in ("body", "query", "path", "header", "cookie"):
        parts = parts[1:]
    return ".".join(str(p) for p in parts) or "body"


def validation_body(errors: list[dict[str, Any]]) -> dict[str, Any]:
    """ErrorOut body from pydantic / FastAPI validation errors."""
    items = [
        {
            "field": "body" if e.get("type") == "json_invalid" else field_path(e.get("loc", ())),
            "message": str(e.get("msg", "invalid")),
            "type": str(e.get("type", "")),
        }
        for e in errors
    ]
    if not items:
        items = [{"field": "body", "message": "invalid input", "type": "value_error"}]
    text = "; ".join(f"{i['field']}: {i['message']}" for i in items[:5])
    return {"detail": text, "errors": items}


def install(app: FastAPI) -> None:
    """Register the handlers that turn every failure into an ErrorOut body."""

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError) -> JSONResponse:
        return JSONResponse(exc.body(), status_code=exc.status, headers=exc.headers | _auth_headers(exc.status))

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = list(exc.errors())
        if any(_not_utf8(e.get("input")) for e in errors):  # a body sent without a JSON Content-Type, as bytes
            message = "the body is not UTF-8 text (a JSON body must be)"
            body = {
                "detail": f"body: {message}",
                "errors": [{"field": "body", "message": message, "type": "body_invalid"}],
            }
            return JSONResponse(body, status_code=400)
        return JSONResponse(validation_body(errors), status_code=422)

    @app.exception_handler(WebSocketRequestValidationError)
    async def _ws_validation(websocket: Any, exc: WebSocketRequestValidationError) -> None:
        await websocket.close(code=1008, reason=validation_body(list(exc.errors()))["detail"][:120])

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        headers = dict(exc.headers or {}) | _auth_headers(exc.status_code)
        if exc.status_code == 405:  # every method of the path; else the matched route's own Allow (in exc.headers)
            allowed = _allowed_methods(request)
            if allowed:
                headers["Allow"] = ", ".join(allowed)
        errors: list[dict[str, str]] = []
        if exc.status_code in (400, 408, 413):  # the body could not be read or parsed (bad UTF-8, late, too large)
            errors = [{"field": "body", "message": detail, "type": "body_invalid"}]
            detail = f"body: {detail}"
        return JSONResponse({"detail": detail, "errors": errors}, status_code=exc.status_code, headers=headers)

    from lanechange.jobs.store import StoreWriteError

    @app.exception_handler(StoreWriteError)
    async def _store_write(request: Request, exc: StoreWriteError) -> JSONResponse:
        log.error("%s %s: %s", request.method, request.url.path, exc)
        err = storage_error(str(exc), full=exc.full)
        return JSONResponse(err.body(), status_code=err.status)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return JSONResponse({"detail": f"internal error: {type(exc).__name__}", "errors": []}, status_code=500)


def _not_utf8(value: Any) -> bool:
    """Whether a validation error's input is raw bytes that are not UTF-8 (issue 28: such a body was a 422, where a
    body that cannot be read is a 400 naming `body`, as with a JSON Content-Type)."""
    if not isinstance(value, bytes):
        return False
    try:
        value.decode("utf-8")
    except UnicodeDecodeError:
        return True
    return False


def _auth_headers(status: int) -> dict[str, str]:
    """WWW-Authenticate on 401 answers."""
    return {"WWW-Authenticate": "ApiKey"} if status == 401 else {}


HTTP_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")


def _allowed_methods(request: Request) -> list[str]:
    """Every method some route serves at this path (Starlette's 405 names only the first route's): each method is
    tried against the app's routes as the router would (FastAPI keeps included routers nested, so their routes'
    paths cannot be read off the top level)."""
    from starlette.routing import Match

    methods = []
    for method in HTTP_METHODS:
        scope = {**request.scope, "method": method}
        if any(route.matches(scope)[0] == Match.FULL for route in request.app.router.routes):
            methods.append(method)
    return methods
