"""Jobs: submit sweeps, follow their progress, fetch cells, episodes and plots, cancel (built on the jobs package)."""

from __future__ import annotations

import logging

from fastapi import APIRouter, FastAPI

from server.errors import ERROR_RESPONSES
from server.settings import ServerSettings

log = logging.getLogger("lanechange.server")

router = APIRouter(prefix="/api/jobs", tags=["jobs"], responses=ERROR_RESPONSES)


def start_jobs(app: FastAPI, settings: ServerSettings) -> None:
    """Open the store, re-queue interrupted jobs and start the runner (worker thread)."""


def stop_jobs(app: FastAPI) -> None:
    """Stop the runner: finish or re-queue the work in flight."""
