"""Offline API docs: ``/docs`` is a Swagger UI page with its script and stylesheet served from the
``fastapi-offline`` package's data on this server (Swagger UI 5, which reads OpenAPI 3.1); FastAPI's default loads
them from a CDN, a blank page offline. ReDoc (which needs a CDN too) is not served and not linked.

The page has no inline script (FastAPI's own page starts Swagger UI inline): its start-up is ``/docs-assets/init.js``,
so the page runs under a Content-Security-Policy without ``'unsafe-inline'`` scripts (issue 28 item 4).  Swagger UI
sets inline styles, so the page's own policy allows those (server.browser keeps a policy a route set).
"""

from __future__ import annotations

import html
import json
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response

ASSETS = "/docs-assets"
_FILES = {"swagger-ui-bundle.js": "text/javascript", "swagger-ui.css": "text/css", "favicon.png": "image/png"}
INIT = "init.js"
DOCS_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data:; "
    "connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'"
)
PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="stylesheet" href="{assets}/swagger-ui.css"><link rel="icon" href="{assets}/favicon.png">
<title>{title}</title></head>
<body><div id="swagger-ui"></div>
<script src="{assets}/swagger-ui-bundle.js"></script><script src="{assets}/{init}"></script></body></html>
"""
INIT_JS = """window.ui = SwaggerUIBundle({{
  url: {url}, dom_id: "#swagger-ui", layout: "BaseLayout", deepLinking: true, showExtensions: true,
  showCommonExtensions: true, presets: [SwaggerUIBundle.presets.apis, SwaggerUIBundle.SwaggerUIStandalonePreset],
}});
"""


def _assets_dir() -> Path:
    import fastapi_offline

    return Path(fastapi_offline.__file__).parent / "static"


def install(app: FastAPI) -> None:
    """Serve ``/docs`` from local assets (call with ``docs_url=None`` on the app)."""
    openapi_url = app.openapi_url or "/openapi.json"

    @app.get("/docs", include_in_schema=False)
    async def docs() -> HTMLResponse:
        page = PAGE.format(assets=ASSETS, title=html.escape(f"{app.title} API"), init=INIT)
        return HTMLResponse(page, headers={"Content-Security-Policy": DOCS_CSP})

    @app.get(ASSETS + "/{name}", include_in_schema=False)
    async def docs_asset(name: str) -> Response:
        if name == INIT:
            return Response(INIT_JS.format(url=json.dumps(openapi_url)), media_type="text/javascript")
        media = _FILES.get(name)
        if media is None:
            return JSONResponse({"detail": "no such docs asset", "errors": []}, status_code=404)
        return FileResponse(_assets_dir() / name, media_type=media, headers={"Cache-Control": "max-age=86400"})


GUIDE_DIR = "guide"
GUIDE_MISSING = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>lanechange user guide</title></head>
<body><h1>The user guide is not built in this install</h1>
<p><code>make guide</code> (or <code>make serve</code>) in a checkout builds it from <code>docs/guide/</code> with
mkdocs into <code>static/guide/</code>, where this server serves it at <code>/guide/</code>. The API reference is at
<a href="/docs">/docs</a>.</p></body></html>
"""


def install_guide(app: FastAPI, static: Path) -> None:
    """``/guide/``: the mkdocs user guide built into ``static/guide/`` is served by the UI's static mount; where it is
    not built (a checkout before ``make guide``), ``/guide`` and ``/guide/`` answer 404 with a page saying how to build
    it, rather than the UI's bare 404."""
    if (static / GUIDE_DIR / "index.html").is_file():
        return

    async def guide_missing() -> HTMLResponse:
        return HTMLResponse(GUIDE_MISSING, status_code=404)

    for path in ("/guide", "/guide/"):
        app.add_api_route(path, guide_missing, methods=["GET"], include_in_schema=False)
