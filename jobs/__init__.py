"""Experiment jobs (SPEC §8): specs, a durable SQLite store, local/Ray executors, a runner, aggregates, plots.

Public API (imported lazily, so worker processes start without numba loaded)::

    from jobs import JobSpec, Store, JobRunner, LocalExecutor, RayExecutor, aggregate_job
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "JobSpec": "jobs.spec",
    "Cell": "jobs.spec",
    "PRESETS": "jobs.spec",
    "PAPER_PLANNERS": "jobs.spec",
    "parse_spec": "jobs.spec",
    "spec_error_message": "jobs.spec",
    "Store": "jobs.store",
    "StoreError": "jobs.store",
    "Executor": "jobs.executors",
    "LocalExecutor": "jobs.executors",
    "RayExecutor": "jobs.executors",
    "InlineExecutor": "jobs.executors",
    "make_executor": "jobs.executors",
    "JobRunner": "jobs.runner",
    "JobProgress": "jobs.runner",
    "JobBusyError": "jobs.runner",
    "CellStats": "jobs.aggregate",
    "aggregate_job": "jobs.aggregate",
    "aggregate_records": "jobs.aggregate",
    "write_report": "jobs.report",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'jobs' has no attribute {name!r}")
