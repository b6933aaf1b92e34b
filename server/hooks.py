"""Extension points for the live views (viser, rerun recordings): an optional module the app picks up by name.

The module named by ``ServerSettings.views_module`` (default ``lanechange.server.views``), when importable, may define

- ``router``: a FastAPI ``APIRouter`` included in the app (e.g. ``GET /api/episodes/{id}/recording.rrd``; reach live
  episodes through ``request.app.state.episodes.get(id)`` and hold ``live.lock`` while reading them);
- ``start(app, settings) -> stop | None``: called in the lifespan after the job runner starts (e.g. start a viser
  server on ``settings.viser_port``, bound to ``settings.host``); the returned callable is called at shutdown.

A missing module means no views; an error in ``start`` is logged and the API still serves.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Callable
from types import ModuleType
from typing import Any

log = logging.getLogger("lanechange.server")


def load_views(name: str | None) -> ModuleType | None:
    """The views module, or None when it is not installed."""
    if not name:
        return None
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name and name.startswith(exc.name):
            return None
        raise


def start_views(module: ModuleType | None, app: Any, settings: Any) -> Callable[[], None] | None:
    """Run the module's start hook; returns its stop callable (None when there is nothing to stop)."""
    start = getattr(module, "start", None)
    if start is None:
        return None
    try:
        return start(app, settings)
    except Exception:
        log.exception("views module %s failed to start; serving the API without it", module.__name__)
        return None
