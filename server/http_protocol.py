"""uvicorn's HTTP/1.1 protocol with a request-head deadline, and the uvicorn options of `lanechange serve`
(issue 19, D5).

uvicorn closes a connection that idles `timeout_keep_alive` seconds *after* a response, but has no deadline for the
request head itself: a client that connects and sends nothing, or sends its headers a byte at a time, holds the
connection for ever.  :class:`HeadTimeoutH11Protocol` closes a connection whose request line and headers have not all
arrived `head_timeout_s` after it opened (or after its previous response).  The body has its own per-chunk deadline
(server.limits.RequestGuard, 408), and `limit_concurrency` caps the connections and tasks (503 beyond).
"""

from __future__ import annotations

import asyncio
from typing import Any

from uvicorn.protocols.http.h11_impl import H11Protocol


class HeadTimeoutH11Protocol(H11Protocol):
    """H11Protocol that closes connections whose request head is late (see the module docstring)."""

    head_timeout_s = 10.0  # set per server by protocol_class()

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._head_timer: asyncio.TimerHandle | None = None
        self._arm_head_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm_head_timer()
        super().connection_lost(exc)

    def handle_events(self) -> None:
        super().handle_events()
        if self.cycle is not None and not self.cycle.response_complete:  # a whole head arrived: a request runs
            self._disarm_head_timer()

    def on_response_complete(self) -> None:
        self._arm_head_timer()  # before: a pipelined request handled in there disarms it again
        super().on_response_complete()

    def _arm_head_timer(self) -> None:
        self._disarm_head_timer()
        self._head_timer = self.loop.call_later(self.head_timeout_s, self._head_late)

    def _disarm_head_timer(self) -> None:
        timer = getattr(self, "_head_timer", None)
        if timer is not None:
            timer.cancel()
            self._head_timer = None

    def _head_late(self) -> None:
        if not self.transport.is_closing():
            self.transport.close()


def protocol_class(head_timeout_s: float) -> type[HeadTimeoutH11Protocol]:
    """The protocol class with this server's head deadline."""
    return type("HeadTimeoutH11Protocol", (HeadTimeoutH11Protocol,), {"head_timeout_s": float(head_timeout_s)})


def uvicorn_options(settings: Any) -> dict[str, Any]:
    """Keyword arguments of uvicorn.run for these ServerSettings: the limits and timeouts the service runs with."""
    return {
        "http": protocol_class(settings.header_timeout_s),
        "timeout_keep_alive": settings.keep_alive_s,  # idle after a response
        "limit_concurrency": settings.max_connections,  # connections + tasks; 503 beyond
        "timeout_graceful_shutdown": 10,
        "h11_max_incomplete_event_size": settings.max_head_bytes,  # so an over-long URL reaches the 414 (server.limits)
        "ws_max_size": settings.max_request_bytes,  # a larger WebSocket frame closes the stream (1009), never echoed
    }
