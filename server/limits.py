"""Request-size guard in front of the app (pure ASGI): an over-long URL answers 414 and a body over the limit
answers 413, both in the ErrorOut shape (issue 10, defect 8).

A body with a Content-Length over the limit is refused before it is read; a body without one (chunked) is counted
as the app reads it and :class:`BodyTooLarge` stops the read (the app's error handler answers 413 JSON).  Requests
too large for uvicorn itself (``ServerSettings.max_head_bytes``, the request line and headers it buffers) never
reach the app: uvicorn answers 400 and closes.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

from starlette.exceptions import HTTPException

Scope = dict[str, Any]


class BodyTooLarge(HTTPException):
    """A chunked body grew past the limit while the app read it: an HTTP 413 (an HTTPException, so FastAPI's body
    parsing passes it on instead of turning it into a 400; lanechange.server.errors gives it the ErrorOut shape)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"the body is larger than {limit} bytes, the maximum on this server")
        self.limit = limit


class BodyTimeout(HTTPException):
    """A body chunk did not arrive within the deadline (a slow or stalled client): an HTTP 408 (issue 19, D5)."""

    def __init__(self, seconds: float) -> None:
        # Closed with the answer: the rest of a late body would be read as the next request (issue 28 item 6).
        super().__init__(408, f"the body did not arrive within {seconds:g} s", headers={"Connection": "close"})


class RequestGuard:
    """Answers 414 / 413 / 400 (bad Content-Length) before the app reads anything, and 408 when a body chunk is late
    (uvicorn has no body-read timeout)."""

    def __init__(self, app: Any, max_url_bytes: int, max_body_bytes: int, body_timeout_s: float) -> None:
        self.app = app
        self.max_url_bytes = max_url_bytes
        self.max_body_bytes = max_body_bytes
        self.body_timeout_s = body_timeout_s

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        url_bytes = len(scope.get("raw_path") or scope["path"].encode()) + len(scope.get("query_string") or b"")
        if url_bytes > self.max_url_bytes:
            msg = f"the URL is {url_bytes} bytes; at most {self.max_url_bytes} on this server"
            await self._reject(scope, receive, send, 414, "url", msg)
            return
        if scope["type"] == "http":
            raw = dict(scope.get("headers") or []).get(b"content-length")
            if raw is not None:
                try:
                    length = int(raw)
                    if length < 0:
                        raise ValueError
                except ValueError:
                    await self._reject(scope, receive, send, 400, "body", "Content-Length is not a whole number")
                    return
                if length > self.max_body_bytes:
                    msg = f"the body is {length} bytes; at most {self.max_body_bytes} on this server"
                    await self._reject(scope, receive, send, 413, "body", msg)
                    return
            else:
                receive = self._counted(receive)
            receive = self._timed(receive)
        await self.app(scope, receive, send)

    def _timed(self, receive: Any) -> Any:
        """`receive` that raises BodyTimeout when the next body chunk takes longer than body_timeout_s; once the
        body is complete it waits as long as it takes (a streaming response listens for the disconnect)."""
        complete = False
        seconds = self.body_timeout_s

        async def timed() -> dict[str, Any]:
            nonlocal complete
            if complete:
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), seconds)
            except TimeoutError:
                raise BodyTimeout(seconds) from None
            complete = message["type"] != "http.request" or not message.get("more_body", False)
            return message

        return timed

    def _counted(self, receive: Any) -> Any:
        """`receive` that raises BodyTooLarge once the body's chunks exceed the limit."""
        seen = 0
        limit = self.max_body_bytes

        async def counted() -> dict[str, Any]:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise BodyTooLarge(limit)
            return message

        return counted

    @staticmethod
    async def _reject(scope: Scope, receive: Any, send: Any, status: int, field: str, message: str) -> None:
        """The ErrorOut body (a WebSocket handshake is refused with the same status)."""
        body = json.dumps(
            {"detail": f"{field}: {message}", "errors": [{"field": field, "message": message, "type": "too_large"}]}
        ).encode()
        if scope["type"] == "websocket":
            await receive()  # the websocket.connect event
            await send({"type": "websocket.close", "code": 1009, "reason": message[:120]})
            return
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        if status in (413, 414):
            headers.append((b"connection", b"close"))
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": body})
