"""Gymnasium policies on the job queue (issue 11): the cells of `lanechange evaluate --policy MODULE:ATTR`.

A cell whose planner name is ``policy:MODULE:ATTR`` runs the callable ``MODULE.ATTR(obs, info) -> action`` through
the Gymnasium environment (core.gym_env) on the cell's seeds instead of a planner through core.episode.Episode; its
episode rows are SPEC §8's per-episode records like a sweep's, so aggregates, plots, reports and resumption are the
same.  Only the CLI accepts such names (``JobSpec`` context ``allow_policies``): the HTTP service must never import
modules named by a request.

Resolution: ``MODULE`` is imported with the current directory on ``sys.path`` (as uvicorn does for ``module:app``),
``ATTR`` may be dotted; a class is instantiated once per episode (so it may keep per-episode state); an object with
``with_budget(iterations, depth)`` (core.gym_policies.PlannerPolicy) gets the job's search budget.  Under Ray the
module must be importable on every node.
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from typing import Any

POLICY_PREFIX = "policy:"
_REF = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")


class PolicyError(ValueError):
    """A policy reference that cannot be used (malformed, not importable, not callable)."""


def is_policy(name: str) -> bool:
    """Whether a cell's planner name is a policy reference."""
    return name.startswith(POLICY_PREFIX)


def policy_name(ref: str) -> str:
    """The cell planner name of a reference ``MODULE:ATTR`` (``policy:MODULE:ATTR``)."""
    return ref if is_policy(ref) else POLICY_PREFIX + ref


def check_reference(name: str) -> str:
    """The ``MODULE:ATTR`` part of a policy name, or PolicyError naming what is malformed."""
    ref = name.removeprefix(POLICY_PREFIX)
    if not _REF.match(ref):
        raise PolicyError(f"policy {ref!r} is not of the form package.module:callable")
    return ref


def load_policy(name: str, iterations: int | None = None, depth: int | None = None) -> Any:
    """Import the policy a name references, ready to call (see the module docstring); PolicyError if it can't."""
    ref = check_reference(name)
    module_name, attr = ref.split(":")
    cwd = os.getcwd()
    if cwd not in sys.path:
        sys.path.insert(0, cwd)
    try:
        obj: Any = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - any import failure of the user's module is one line
        raise PolicyError(f"policy {ref!r}: cannot import {module_name!r}: {type(exc).__name__}: {exc}") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise PolicyError(f"policy {ref!r}: {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if isinstance(obj, type):
        try:
            obj = obj()
        except Exception as exc:  # noqa: BLE001
            raise PolicyError(f"policy {ref!r}: cannot instantiate the class: {type(exc).__name__}: {exc}") from None
    if not callable(obj):
        raise PolicyError(f"policy {ref!r} is not callable (it must be obs, info -> action)")
    if iterations is not None and depth is not None and hasattr(obj, "with_budget"):
        obj = obj.with_budget(iterations, depth)
    return obj


def run_policy_config(config: dict[str, Any]) -> dict[str, Any]:
    """Run one episode of a policy cell (an EpisodeTask's config, jobs.spec.JobSpec.episode_config fields)."""
    from lanechange.core.gym_policies import run_policy_episode

    policy = load_policy(config["planner"], int(config["iterations"]), int(config["depth"]))
    return run_policy_episode(
        policy,
        int(config["seed"]),
        config["planner"],
        depth=int(config["depth"]) if hasattr(policy, "with_budget") else 0,
        plan_rho=config.get("plan_rho"),
        lam=float(config["lam"]),
        rho=float(config["rho"]),
        expansion=float(config["expansion"]),
        terminate_unsafe=bool(config["terminate_unsafe"]),
    )
