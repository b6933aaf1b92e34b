"""uvicorn's HTTP/1.1 protocol with a request-head deadline and fair connection caps, its access log without
secrets, and the uvicorn options of `lanechange serve` (issue 19, D5; issue 28 items 2 and 3).

uvicorn closes a connection that idles `timeout_keep_alive` seconds *after* a response, but has no deadline for the
request head itself: a client that connects and sends nothing, or sends its headers a byte at a time, holds the
connection for ever.  :class:`GuardedH11Protocol` closes a connection whose request line and headers have not all
arrived `head_timeout_s` after it opened (or after its previous response).  The body has its own per-chunk deadline
(server.limits.RequestGuard, 408).

uvicorn's own cap (`limit_concurrency`) counts every open connection, idle ones included, and answers 503 to every
request beyond it, /health too: 500 idle sockets from one client kept /health at 503 (issue 28).  Here instead:

- one peer address has at most `max_per_client` connections counted; a connection beyond that is served /health
  only (anything else: 503 with Retry-After, and closed), and its head deadline is `over_cap_head_timeout_s`;
- the counted connections and the running requests together are capped at `max_connections` (503 beyond);
- /health is answered whatever the caps say, so a load balancer or a person can always see the server is up.
"""

from __future__ import annotations

import asyncio
import json
import logging
import re
from collections import Counter
from copy import deepcopy
from typing import Any

from uvicorn.config import LOGGING_CONFIG
from uvicorn.protocols.http.h11_impl import H11Protocol

ALWAYS_ANSWERED = frozenset({"/health"})
"""Paths answered even beyond the connection caps (cheap, and what tells a client the server is alive)."""
SECRET_QUERY = re.compile(r"(?i)([?&](?:api_key|apikey|key|token|access_token)=)[^&\s\"]*")


def redact(text: str) -> str:
    """`text` with the values of secret-looking query parameters (``token``, ``api_key``, ``key``) replaced."""
    return SECRET_QUERY.sub(r"\1[redacted]", text)


class RedactSecrets(logging.Filter):
    """Logging filter of uvicorn's handlers: the access log (``"GET /path?query HTTP/1.1" 200``) and the WebSocket
    lines (``"WebSocket /path?query" [accepted]``) never print a link token or a key put in a URL."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        return True


def log_config() -> dict[str, Any]:
    """uvicorn's default logging configuration with :class:`RedactSecrets` on both of its handlers."""
    config = deepcopy(LOGGING_CONFIG)
    config["filters"] = {"redact": {"()": f"{__name__}.RedactSecrets"}}
    for handler in config["handlers"].values():
        handler["filters"] = ["redact"]
    return config


class ConnectionBook:
    """The connections of one server: how many each peer address holds, and how many are counted (within their
    client's cap)."""

    def __init__(self) -> None:
        self.per_client: Counter[str] = Counter()
        self.counted = 0

    def open(self, client: str, cap: int) -> bool:
        """Note a new connection of `client`; whether it is counted (False: beyond the client's cap)."""
        self.per_client[client] += 1
        within = self.per_client[client] <= cap
        self.counted += within
        return within

    def close(self, client: str, counted: bool) -> None:
        """Note a connection gone."""
        self.per_client[client] -= 1
        if self.per_client[client] <= 0:
            del self.per_client[client]
        self.counted -= counted


def _book(server_state: Any) -> ConnectionBook:
    book = getattr(server_state, "lanechange_connections", None)
    if book is None:
        book = ConnectionBook()
        server_state.lanechange_connections = book
    return book


async def _busy(scope: dict[str, Any], receive: Any, send: Any, message: str, retry_s: int) -> None:
    """A 503 in the ErrorOut shape that closes the connection (a WebSocket handshake: close code 1013)."""
    if scope["type"] == "websocket":
        await receive()
        await send({"type": "websocket.close", "code": 1013, "reason": message[:120]})
        return
    body = json.dumps({"detail": message, "errors": []}).encode()
    headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
        (b"retry-after", str(retry_s).encode()),
        (b"connection", b"close"),
    ]
    await send({"type": "http.response.start", "status": 503, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class GuardedH11Protocol(H11Protocol):
    """H11Protocol with the head deadline and the connection caps of the module docstring."""

    head_timeout_s = 10.0  # set per server by protocol_class()
    over_cap_head_timeout_s = 1.0
    max_connections = 400
    max_per_client = 64
    retry_after_s = 5

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.limit_concurrency = None  # uvicorn's own cap counts idle connections and refuses /health: _gate instead
        self._app = self.app
        self.app = self._gate
        self._counted = True
        self._peer = ""
        self._peer_closed = False  # its book entry closed (connection lost, or handed to a WebSocket protocol)

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._peer = self.client[0] if self.client else ""
        self._counted = _book(self.server_state).open(self._peer, self.max_per_client)
        self._head_timer: asyncio.TimerHandle | None = None
        self._arm_head_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm_head_timer()
        if not self._peer_closed:
            _book(self.server_state).close(self._peer, self._counted)
            self._peer_closed = True
        super().connection_lost(exc)

    async def _gate(self, scope: Any, receive: Any, send: Any) -> None:
        """The app, or a 503 when this connection is beyond its client's cap or the server is full (never for
        ALWAYS_ANSWERED paths)."""
        if scope["path"] not in ALWAYS_ANSWERED:
            book = _book(self.server_state)
            if not self._counted:
                msg = f"this client has {book.per_client[self._peer]} connections open; at most {self.max_per_client}"
                await _busy(scope, receive, send, msg, self.retry_after_s)
                return
            if book.counted > self.max_connections or len(self.tasks) > self.max_connections:
                msg = f"the server is at its cap of {self.max_connections} connections and requests"
                await _busy(scope, receive, send, msg, self.retry_after_s)
                return
        await self._app(scope, receive, send)

    def handle_websocket_upgrade(self, event: Any) -> None:
        """The connection becomes a WebSocket protocol's (uvicorn's; this one never sees it again): its head timer
        and its place in the book end here."""
        self._disarm_head_timer()
        _book(self.server_state).close(self._peer, self._counted)
        self._counted = False
        self._peer_closed = True
        super().handle_websocket_upgrade(event)

    def handle_events(self) -> None:
        super().handle_events()
        if self.cycle is not None and not self.cycle.response_complete:  # a whole head arrived: a request runs
            self._disarm_head_timer()

    def on_response_complete(self) -> None:
        self._arm_head_timer()  # before: a pipelined request handled in there disarms it again
        super().on_response_complete()

    def _arm_head_timer(self) -> None:
        self._disarm_head_timer()
        seconds = self.head_timeout_s if self._counted else min(self.head_timeout_s, self.over_cap_head_timeout_s)
        self._head_timer = self.loop.call_later(seconds, self._head_late)

    def _disarm_head_timer(self) -> None:
        timer = getattr(self, "_head_timer", None)
        if timer is not None:
            timer.cancel()
            self._head_timer = None

    def _head_late(self) -> None:
        if not self.transport.is_closing():
            self.transport.close()


def protocol_class(settings: Any) -> type[GuardedH11Protocol]:
    """The protocol class with this server's head deadlines and connection caps (ServerSettings)."""
    return type(
        "GuardedH11Protocol",
        (GuardedH11Protocol,),
        {
            "head_timeout_s": float(settings.header_timeout_s),
            "over_cap_head_timeout_s": float(settings.over_cap_head_timeout_s),
            "max_connections": int(settings.max_connections),
            "max_per_client": int(settings.max_connections_per_client),
            "retry_after_s": int(settings.retry_after_s),
        },
    )


def uvicorn_options(settings: Any) -> dict[str, Any]:
    """Keyword arguments of uvicorn.run for these ServerSettings: the limits and timeouts the service runs with."""
    return {
        "http": protocol_class(settings),
        "timeout_keep_alive": settings.keep_alive_s,  # idle after a response
        "timeout_graceful_shutdown": 10,
        "h11_max_incomplete_event_size": settings.max_head_bytes,  # so an over-long URL reaches the 414 (server.limits)
        "ws_max_size": settings.max_request_bytes,  # a larger WebSocket frame closes the stream (1009), never echoed
        "log_config": log_config(),  # no token or key in the access log
    }
