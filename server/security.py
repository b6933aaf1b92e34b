"""API-key check for mutating endpoints: active only when LANECHANGE_API_KEY (ServerSettings.api_key) is set."""

from __future__ import annotations

import hmac
import json
import threading
import time
from collections import defaultdict, deque
from collections.abc import Callable, Hashable
from typing import Any

from fastapi import APIRouter, Request, Security
from fastapi.security import APIKeyHeader
from pydantic import BaseModel

from lanechange.server.errors import ApiError

API_KEY_HEADER = "X-API-Key"
_header = APIKeyHeader(
    name=API_KEY_HEADER,
    auto_error=False,
    description="Required on POST / DELETE endpoints when the server runs with LANECHANGE_API_KEY set.",
)


def key_ok(expected: str | None, given: str | None) -> bool:
    """True when no key is configured or `given` equals it (constant-time comparison)."""
    if not expected:
        return True
    if not given:
        return False
    return hmac.compare_digest(given.encode("utf-8", "surrogateescape"), expected.encode("utf-8", "surrogateescape"))


def request_key(request: Request) -> str | None:
    """The key a request presents: the X-API-Key header, else an `api_key` query parameter (for links and
    WebSockets, which cannot set headers)."""
    return request.headers.get(API_KEY_HEADER) or request.query_params.get("api_key")


async def require_api_key(request: Request, key: str | None = Security(_header)) -> None:
    """Dependency of every mutating route: 401 on a missing or wrong X-API-Key when a key is configured."""
    if not key_ok(request.app.state.settings.api_key, key):
        raise ApiError(401, f"missing or wrong {API_KEY_HEADER} header")


class KeyCheckOut(BaseModel):
    """The answer of GET /api/auth: the server needs a key (`required`) and the one presented works (`ok`)."""

    required: bool
    ok: bool


router = APIRouter(prefix="/api/auth", tags=["meta"])


@router.get("", response_model=KeyCheckOut, operation_id="checkApiKey")
async def check_api_key(request: Request) -> dict[str, bool]:
    """Whether this server needs an API key and whether the X-API-Key header presented is right; changes nothing
    and needs no key itself, so the browser UI can say so before a request fails (issue 21 item 1)."""
    expected = request.app.state.settings.api_key
    return {"required": bool(expected), "ok": key_ok(expected, request.headers.get(API_KEY_HEADER))}


MUTATING_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
"""Every route with one of these methods under /api/ depends on require_api_key."""


class KeyGuard:
    """Pure ASGI, in front of the app: a mutating /api/ request without the right key is answered 401 before its
    body is read or parsed, so a malformed body tells a client without the key nothing (issue 19, D8).  The routes'
    require_api_key stays: it documents the scheme in the OpenAPI schema and guards any route added later."""

    def __init__(self, app: Any, api_key: str | None) -> None:
        self.app = app
        self.api_key = api_key

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if (
            self.api_key
            and scope["type"] == "http"
            and scope["method"] in MUTATING_METHODS
            and scope["path"].startswith("/api/")
            and not key_ok(self.api_key, request_key(Request(scope)))
        ):
            message = f"missing or wrong {API_KEY_HEADER} header"
            body = json.dumps({"detail": message, "errors": []}).encode()
            headers = [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"www-authenticate", b"ApiKey"),
            ]
            await send({"type": "http.response.start", "status": 401, "headers": headers})
            await send({"type": "http.response.body", "body": body})
            return
        await self.app(scope, receive, send)


class AttemptThrottle:
    """Failed key attempts allowed per client and in total within a sliding window (issue 19, D11: 2000 viser
    unlock guesses took 2.1 s).  A refused attempt is not checked at all, so guessing costs a window per few tries."""

    def __init__(
        self,
        per_client: int = 5,
        total: int = 50,
        window_s: float = 60.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.per_client = per_client
        self.total = total
        self.window_s = window_s
        self._clock = clock
        self._fails: dict[Hashable, deque[float]] = defaultdict(deque)
        self._all: deque[float] = deque()
        self._lock = threading.Lock()

    def _trim(self, q: deque[float], now: float) -> None:
        while q and now - q[0] >= self.window_s:
            q.popleft()

    def allowed(self, client: Hashable) -> bool:
        """Whether `client` may try a key now."""
        now = self._clock()
        with self._lock:
            mine = self._fails[client]
            self._trim(mine, now)
            self._trim(self._all, now)
            return len(mine) < self.per_client and len(self._all) < self.total

    def failed(self, client: Hashable) -> None:
        """Count a wrong key of `client`."""
        now = self._clock()
        with self._lock:
            self._fails[client].append(now)
            self._all.append(now)
