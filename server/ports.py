"""Whether a TCP port can be served on: checked the way uvicorn (and viser's asyncio server) bind it.

Both bind with ``SO_REUSEADDR`` (asyncio's default on Unix), so a port left in TIME-WAIT by a killed server is free
to them at once; a check without it would report such a port "in use" for up to a minute after a crash (issue 10,
defect 3).  A port some process listens on is refused either way.
"""

from __future__ import annotations

import errno
import socket


def port_free(host: str, port: int) -> bool:
    """True when (host, port) can be bound for listening now, as uvicorn binds it (SO_REUSEADDR)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            if exc.errno in (errno.EADDRINUSE, errno.EACCES):
                return False
            raise
    return True
