"""Browser hardening in front of the app (pure ASGI, outermost; issue 28 item 4).

- A Host allow-list: ``localhost``, ``127.0.0.1``, ``[::1]`` and ``ServerSettings.allowed_hosts``
  (LANECHANGE_ALLOWED_HOSTS).  Any other Host header is answered 400 (a WebSocket handshake is refused), so a page
  on ``attacker.example`` whose name is re-bound to 127.0.0.1 (DNS rebinding) cannot read this service: its requests
  carry ``Host: attacker.example``.
- Security headers on every response: a Content-Security-Policy (scripts from this origin only, no inline script;
  ``frame-ancestors 'none'``, so no other page can frame the UI and clickjack its delete buttons), ``X-Frame-Options:
  DENY`` for browsers without frame-ancestors, ``X-Content-Type-Options: nosniff`` and ``Referrer-Policy:
  no-referrer``.  A route that sets its own policy keeps it (the rerun web viewer, which needs inline script and
  WebAssembly; the API docs, whose Swagger UI sets inline styles); the built user guide under /guide/ has its own
  (GUIDE_CSP).
"""

from __future__ import annotations

import json
from typing import Any

LOCAL_HOSTS = ("localhost", "127.0.0.1", "[::1]")
UI_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; style-src-attr 'unsafe-inline'; "
    "img-src 'self' data: blob:; connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; "
    "form-action 'self'; frame-ancestors 'none'"
)
"""The UI's policy: its modules, stylesheets and API calls come from this origin.  Style attributes are allowed
(the UI sizes bars and places tooltips with them; uPlot writes them too); style elements and script are not."""
GUIDE_PREFIX = "/guide/"
GUIDE_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; img-src 'self' data:; "
    "connect-src 'self'; font-src 'self' data:; object-src 'none'; base-uri 'none'; frame-ancestors 'none'"
)
"""The user guide's policy: mkdocs-material writes small inline scripts (its palette and search set-up) into every
page of the built guide, which is this checkout's own static text; nothing of the guide reads or sends the key."""
SECURITY_HEADERS = (
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"DENY"),
)
CSP = b"content-security-policy"


def host_name(host: str) -> str:
    """The name of a Host header value, without its port, lower-case (``[::1]:8000`` → ``[::1]``)."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[: host.find("]") + 1] if "]" in host else host
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


class BrowserGuard:
    """The Host check and the security headers (see the module docstring)."""

    def __init__(self, app: Any, allowed_hosts: tuple[str, ...] = ()) -> None:
        self.app = app
        self.allowed = frozenset(LOCAL_HOSTS) | {host_name(h) for h in allowed_hosts}

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        raw = dict(scope.get("headers") or []).get(b"host", b"")
        name = host_name(raw.decode("latin-1"))
        if name not in self.allowed:
            await self._refuse(scope, receive, send, name)
            return
        if scope["type"] == "websocket":
            await self.app(scope, receive, send)
            return

        policy = (GUIDE_CSP if scope["path"].startswith(GUIDE_PREFIX) else UI_CSP).encode()

        async def send_with_headers(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers") or [])
                names = {k.lower() for k, _ in headers}
                headers += [(k, v) for k, v in SECURITY_HEADERS if k not in names]
                if CSP not in names:
                    headers.append((CSP, policy))
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)

    async def _refuse(self, scope: dict[str, Any], receive: Any, send: Any, name: str) -> None:
        """400 naming the Host header (its value cut short: it is the client's, server.errors.echo)."""
        from lanechange.server.errors import echo

        message = f"host: {echo(name)} is not a host name of this server; allowed: {', '.join(sorted(self.allowed))}"
        if scope["type"] == "websocket":
            await receive()
            await send({"type": "websocket.close", "code": 4400, "reason": "host not allowed"})
            return
        body = json.dumps({"detail": message, "errors": [{"field": "host", "message": message, "type": "host"}]})
        headers = [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body.encode())).encode()),
            (b"connection", b"close"),
            *SECURITY_HEADERS,
            (CSP, UI_CSP.encode()),
        ]
        await send({"type": "http.response.start", "status": 400, "headers": headers})
        await send({"type": "http.response.body", "body": body.encode()})
