"""The API key: checked on mutating endpoints and large reads when LANECHANGE_API_KEY (ServerSettings.api_key) is
set, presented only in the X-API-Key header (or a WebSocket's first message), never in a URL (issue 28 item 2).

- :class:`KeyGuard` (pure ASGI, in front of the app): a mutating /api/ request without the right key is answered 401
  before its body is read; a client whose wrong keys (or link tokens) passed the :class:`AttemptThrottle`'s limit
  is answered 429 with Retry-After on every route, without its key being checked.
- :class:`LinkSigner`: what a URL carries instead of the key.  A link to a recording (which a browser opens without
  headers: a download, the rerun viewer's fetch) holds a token, the HMAC of its purpose, its path and an expiry under
  a secret the server draws at start; it opens that one resource until it expires, and nothing else.  POST
  /api/links (which needs the key) mints them.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import math
import re
import secrets
import threading
import time
from collections import defaultdict, deque
from collections.abc import Callable, Hashable
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request, Security
from fastapi.security import APIKeyHeader
from pydantic import BaseModel, Field

from lanechange.server.errors import ERROR_RESPONSES, ApiError, bad_field, echo
from lanechange.server.schemas import Out, Strict

API_KEY_HEADER = "X-API-Key"
TOKEN_PARAM = "token"
_header = APIKeyHeader(
    name=API_KEY_HEADER,
    auto_error=False,
    description="Required on POST / PATCH / DELETE endpoints when the server runs with LANECHANGE_API_KEY set.",
)


def key_ok(expected: str | None, given: str | None) -> bool:
    """True when no key is configured or `given` equals it (constant-time comparison)."""
    if not expected:
        return True
    if not given:
        return False
    return hmac.compare_digest(given.encode("utf-8", "surrogateescape"), expected.encode("utf-8", "surrogateescape"))


def request_key(request: Any) -> str | None:
    """The key a request (or WebSocket) presents: its X-API-Key header.  A key in the query string is never read:
    URLs end up in access logs and the browser's history (issue 28 item 2)."""
    return request.headers.get(API_KEY_HEADER)


def client_of(scope: dict[str, Any]) -> str:
    """Who is guessing: the peer address of a request (the throttle's per-client key)."""
    client = scope.get("client")
    return str(client[0]) if client else "unknown"


async def require_api_key(request: Request, key: str | None = Security(_header)) -> None:
    """Dependency of every mutating route: 401 on a missing or wrong X-API-Key when a key is configured."""
    if not key_ok(request.app.state.settings.api_key, key):
        raise ApiError(401, f"missing or wrong {API_KEY_HEADER} header")


class KeyCheckOut(BaseModel):
    """The answer of GET /api/auth: the server needs a key (`required`) and the one presented works (`ok`)."""

    required: bool
    ok: bool


router = APIRouter(prefix="/api", tags=["meta"])


@router.get("/auth", response_model=KeyCheckOut, operation_id="checkApiKey")
async def check_api_key(request: Request) -> dict[str, bool]:
    """Whether this server needs an API key and whether the X-API-Key header presented is right; changes nothing
    and needs no key itself, so the browser UI can say so before a request fails (issue 21 item 1).  Wrong keys are
    throttled here as on every route (429 with Retry-After)."""
    expected = request.app.state.settings.api_key
    return {"required": bool(expected), "ok": key_ok(expected, request_key(request))}


MUTATING_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
"""Every route with one of these methods under /api/ depends on require_api_key."""


class AttemptThrottle:
    """Failed key attempts allowed per client and in total within a sliding window (issue 19, D11: 2000 viser
    unlock guesses took 2.1 s; issue 28: 1,223 guesses at GET /api/auth in 10 s).  A refused attempt is not checked
    at all, so guessing costs a window per few tries."""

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
        return self.retry_after(client) == 0.0

    def retry_after(self, client: Hashable) -> float:
        """Seconds until `client` may try a key again (0.0: now)."""
        now = self._clock()
        with self._lock:
            mine = self._fails.get(client, deque())
            self._trim(mine, now)
            if not mine:
                self._fails.pop(client, None)  # forgotten clients take no memory
            self._trim(self._all, now)
            waits = [0.0]
            if len(mine) >= self.per_client:
                waits.append(mine[len(mine) - self.per_client] + self.window_s - now)
            if len(self._all) >= self.total:
                waits.append(self._all[len(self._all) - self.total] + self.window_s - now)
            return max(waits)

    def failed(self, client: Hashable) -> None:
        """Count a wrong key of `client`."""
        now = self._clock()
        with self._lock:
            self._fails[client].append(now)
            self._all.append(now)


def key_throttle(app: Any) -> AttemptThrottle:
    """The app's throttle of wrong keys and link tokens (created on first use from its settings)."""
    throttle = getattr(app.state, "key_throttle", None)
    if throttle is None:
        s = app.state.settings
        throttle = AttemptThrottle(s.key_attempts_per_client, s.key_attempts_total, s.key_attempt_window_s)
        app.state.key_throttle = throttle
    return throttle


def too_many_guesses(seconds: float) -> tuple[str, str]:
    """The 429 message and its Retry-After (whole seconds, at least 1)."""
    retry = str(max(1, math.ceil(seconds)))
    return f"too many wrong API keys or link tokens from this client; retry in {retry} s", retry


class KeyGuard:
    """Pure ASGI, in front of the app (see the module docstring): 429 for a throttled client presenting a key or
    a token, on every route; each wrong X-API-Key counted; 401 for a mutating /api/ request without the right key,
    before its body is read or parsed, so a malformed body tells a client without the key nothing (issue 19, D8).
    The routes' require_api_key stays: it documents the scheme in the OpenAPI schema and guards any route added
    later."""

    def __init__(self, app: Any, api_key: str | None) -> None:
        self.app = app
        self.api_key = api_key

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if not self.api_key or scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        given = headers.get(API_KEY_HEADER.lower().encode())
        presents = given is not None or _has_token(scope.get("query_string") or b"")
        throttle = key_throttle(scope["app"]) if "app" in scope else None
        client = client_of(scope)
        if presents and throttle is not None:
            wait = throttle.retry_after(client)
            if wait > 0:
                message, retry = too_many_guesses(wait)
                await _answer(scope, receive, send, 429, message, [(b"retry-after", retry.encode())])
                return
        ok = given is not None and key_ok(self.api_key, given.decode("latin-1"))
        if given is not None and not ok and throttle is not None:
            throttle.failed(client)
        if scope["type"] == "http" and scope["method"] in MUTATING_METHODS and scope["path"].startswith("/api/"):
            if not ok and _routed(scope):
                await _answer(scope, receive, send, 401, f"missing or wrong {API_KEY_HEADER} header", [])
                return
        await self.app(scope, receive, send)


def _routed(scope: dict[str, Any]) -> bool:
    """Whether some route serves this method at this path: a method no route declares is the router's 405 (or a
    404), answered before any key check, so a client without the key learns the API's shape as the schema shows it
    (issue 28: schemathesis' ST204, 401 before 405)."""
    from starlette.routing import Match

    app = scope.get("app")
    if app is None:
        return True
    return any(route.matches(scope)[0] == Match.FULL for route in app.router.routes)


def _has_token(query: bytes) -> bool:
    """Whether a query string carries a link token."""
    return any(part.split(b"=", 1)[0] == TOKEN_PARAM.encode() for part in query.split(b"&"))


async def _answer(scope: dict[str, Any], receive: Any, send: Any, status: int, message: str, extra: list) -> None:
    """An ErrorOut answer (a WebSocket handshake is refused with close code 4000 + status)."""
    if scope["type"] == "websocket":
        await receive()  # the websocket.connect event
        await send({"type": "websocket.close", "code": 4000 + status, "reason": message[:120]})
        return
    body = json.dumps({"detail": message, "errors": []}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()), *extra]
    if status == 401:
        headers.append((b"www-authenticate", b"ApiKey"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


# ------------------------------------------------------------------------------------------------------ link tokens
RECORDING = "recording"
STREAM = "stream"
LINK_PATTERNS = {
    RECORDING: re.compile(
        r"/api/episodes/[^/]{1,64}/recording\.rrd|/api/jobs/\d{1,12}/episodes/\d{1,10}/\d{1,10}/recording\.rrd"
    ),
    STREAM: re.compile(r"/api/episodes/[^/]{1,64}/stream"),
}
"""The resources a link token may open, by purpose: a recording (a download, the rerun viewer) or an episode's
WebSocket stream.  No other route reads a token."""
MAC_BYTES = 18  # 144 bits of HMAC-SHA256 per token


class LinkSigner:
    """Short-lived single-purpose tokens: ``<expiry>.<mac>``, the mac the HMAC-SHA256 of (purpose, path, expiry)
    under a secret drawn when the server starts (so a restart ends every token), cut to MAC_BYTES."""

    def __init__(self, ttl_s: float, secret: bytes | None = None, clock: Callable[[], float] = time.time) -> None:
        self.ttl_s = ttl_s
        self._secret = secret or secrets.token_bytes(32)
        self._clock = clock

    def _mac(self, purpose: str, path: str, expiry: int) -> str:
        msg = f"{purpose}\n{path}\n{expiry}".encode()
        digest = hmac.new(self._secret, msg, hashlib.sha256).digest()[:MAC_BYTES]
        return base64.urlsafe_b64encode(digest).decode().rstrip("=")

    def sign(self, purpose: str, path: str) -> tuple[str, int]:
        """A token for `path` and its expiry (Unix seconds)."""
        expiry = int(self._clock() + self.ttl_s)
        return f"{expiry}.{self._mac(purpose, path, expiry)}", expiry

    def verify(self, purpose: str, path: str, token: str | None) -> bool:
        """Whether `token` opens `path` for `purpose` now."""
        if not token:
            return False
        expiry_s, _, mac = token.partition(".")
        if not expiry_s.isdigit() or len(expiry_s) > 12 or int(expiry_s) < self._clock():
            return False
        return hmac.compare_digest(mac.encode(), self._mac(purpose, path, int(expiry_s)).encode())


def link_signer(app: Any) -> LinkSigner:
    """The app's link signer (created on first use from its settings)."""
    signer = getattr(app.state, "link_signer", None)
    if signer is None:
        signer = LinkSigner(app.state.settings.link_ttl_s)
        app.state.link_signer = signer
    return signer


def authorised(request: Any, purpose: str) -> bool:
    """Whether a request may use a keyed resource of `purpose`: no key configured, the right X-API-Key, or a valid
    token for its own path (a wrong token is counted by the throttle, like a wrong key)."""
    settings = request.app.state.settings
    if key_ok(settings.api_key, request_key(request)):
        return True
    token = request.query_params.get(TOKEN_PARAM)
    if token is None:
        return False
    if link_signer(request.app).verify(purpose, request.url.path, token):
        return True
    key_throttle(request.app).failed(client_of(request.scope))
    return False


MAX_LINKS = 500  # paths per POST /api/links (an episodes page holds at most a few hundred rows)
PATH_MAX = 200  # characters of one path


LINK_PATH = "|".join(f"(?:{rx.pattern})" for rx in LINK_PATTERNS.values())


class LinksIn(Strict):
    """Paths to sign: recordings (``.../recording.rrd``) and episode streams (``/api/episodes/{id}/stream``)."""

    paths: list[Annotated[str, Field(max_length=PATH_MAX, pattern=f"^(?:{LINK_PATH})$")]] = Field(
        min_length=1, max_length=MAX_LINKS
    )


class LinkOut(Out):
    """One signed link: the path, the URL to open (the path with ``?token=``) and when it stops working."""

    path: str
    url: str
    expires_at: int = Field(description="Unix seconds")


class LinksOut(Out):
    """The signed links, in the order asked."""

    links: list[LinkOut]
    ttl_s: float


@router.post(
    "/links",
    response_model=LinksOut,
    dependencies=[Depends(require_api_key)],
    operation_id="signLinks",
    responses={k: ERROR_RESPONSES[k] for k in (400, 401, 413, 422, 429)},
)
async def sign_links(body: LinksIn, request: Request) -> dict[str, Any]:
    """Short-lived links that open one recording or one episode stream each without the key (downloads and the
    rerun viewer cannot send a header): ``path?token=...``, valid for ``link_ttl_s`` seconds.  Needs the key."""
    signer = link_signer(request.app)
    links = []
    for i, path in enumerate(body.paths):
        purpose = next((p for p, rx in LINK_PATTERNS.items() if len(path) <= PATH_MAX and rx.fullmatch(path)), None)
        if purpose is None:
            raise bad_field(f"paths.{i}", f"not a recording or stream path: {echo(path)}")
        token, expiry = signer.sign(purpose, path)
        links.append({"path": path, "url": f"{path}?{TOKEN_PARAM}={token}", "expires_at": expiry})
    return {"links": links, "ttl_s": signer.ttl_s}
