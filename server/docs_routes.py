"""Offline API docs: ``/docs`` is FastAPI's Swagger UI page with its script and stylesheet served from the
``fastapi-offline`` package's data on this server (Swagger UI 5, which reads OpenAPI 3.1); FastAPI's default loads
them from a CDN, a blank page offline. ReDoc (which needs a CDN too) is not served and not linked.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response

ASSETS = "/docs-assets"
_FILES = {"swagger-ui-bundle.js": "text/javascript", "swagger-ui.css": "text/css", "favicon.png": "image/png"}


def _assets_dir() -> Path:
    import fastapi_offline

    return Path(fastapi_offline.__file__).parent / "static"


def install(app: FastAPI) -> None:
    """Serve ``/docs`` from local assets (call with ``docs_url=None`` on the app)."""

    @app.get("/docs", include_in_schema=False)
    async def docs() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title=f"{app.title} API",
            swagger_js_url=f"{ASSETS}/swagger-ui-bundle.js",
            swagger_css_url=f"{ASSETS}/swagger-ui.css",
            swagger_favicon_url=f"{ASSETS}/favicon.png",
        )

    @app.get(ASSETS + "/{name}", include_in_schema=False)
    async def docs_asset(name: str) -> Response:
        media = _FILES.get(name)
        if media is None:
            return JSONResponse({"detail": f"no such docs asset: {name!r}", "errors": []}, status_code=404)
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
