"""Experiment jobs (SPEC §8): specs, a durable SQLite store, local/Ray executors, a runner, aggregates, plots.

Public API (imported lazily, so worker processes start without numba loaded)::

    from lanechange.jobs import JobSpec, Store, JobRunner, LocalExecutor, RayExecutor, aggregate_job
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "JobSpec": "lanechange.jobs.spec",
    "Cell": "lanechange.jobs.spec",
    "PRESETS": "lanechange.jobs.spec",
    "PAPER_PLANNERS": "lanechange.jobs.spec",
    "parse_spec": "lanechange.jobs.spec",
    "spec_error_message": "lanechange.jobs.spec",
    "Store": "lanechange.jobs.store",
    "StoreError": "lanechange.jobs.store",
    "Executor": "lanechange.jobs.executors",
    "LocalExecutor": "lanechange.jobs.executors",
    "RayExecutor": "lanechange.jobs.executors",
    "InlineExecutor": "lanechange.jobs.executors",
    "make_executor": "lanechange.jobs.executors",
    "JobRunner": "lanechange.jobs.runner",
    "JobProgress": "lanechange.jobs.runner",
    "JobBusyError": "lanechange.jobs.runner",
    "CellStats": "lanechange.jobs.aggregate",
    "aggregate_job": "lanechange.jobs.aggregate",
    "aggregate_records": "lanechange.jobs.aggregate",
    "write_report": "lanechange.jobs.report",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'jobs' has no attribute {name!r}")
