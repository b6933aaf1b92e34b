"""Malformed viser frames are dropped in one log line, not a traceback (issue 19, D11).

viser 1.1.1 decodes each client frame in ``viser.infra._infra._message_consumer``; a frame that is not a message
(bad msgpack, an unknown or incomplete message type, a text frame) raises out of the connection handler and
websockets logs "connection handler failed" with the whole traceback. Anyone who can reach the port, key or not,
could fill the log that way. `install` swaps in a consumer that decodes the same way and, on a frame it cannot
decode, logs one warning line and closes that connection (code 1007, invalid data); viser's own teardown of the
connection then runs as on any disconnect. Well-formed frames are handled exactly as viser does.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from websockets.frames import CloseCode

from lanechange.core.bounds import short_repr

log = logging.getLogger("lanechange.viser")


async def _consume_dropping_malformed(
    websocket: Any, handle_message: Callable[[Any], None], message_class: Any
) -> None:
    """viser's consumer loop (receive, decode, handle) with malformed frames dropped and their connection closed."""
    while True:
        raw = await websocket.recv()  # raises ConnectionClosed once closed: viser's handler expects that
        try:
            if not isinstance(raw, bytes):
                raise TypeError("a text frame (viser speaks binary msgpack)")
            message = message_class.deserialize(raw)
        except Exception as exc:  # any decoding failure: the frame is the client's fault, not the server's
            log.warning(
                "viser: dropped a malformed frame from %s and closed it: %s: %s",
                websocket.remote_address,
                type(exc).__name__,
                short_repr(str(exc)),
            )
            await websocket.close(CloseCode.INVALID_DATA, "malformed frame")
            continue
        handle_message(message)


def install() -> None:
    """Make viser's connection handler use the dropping consumer (idempotent; viser looks the name up per
    connection)."""
    from viser.infra import _infra

    if not hasattr(_infra, "_message_consumer"):
        raise RuntimeError("viser's frame consumer (viser.infra._infra._message_consumer) is gone: see issue 19, D11")
    _infra._message_consumer = _consume_dropping_malformed
