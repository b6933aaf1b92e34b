"""Planner registry: every planner maps an observation and a belief to an action plus an inspectable record."""

from __future__ import annotations

from lanechange.core.planners.base import Decision, Planner, PlannerSettings
from lanechange.core.planners.registry import PLANNER_DESCRIPTIONS, PLANNER_NAMES, make_planner

__all__ = ["Decision", "Planner", "PlannerSettings", "PLANNER_DESCRIPTIONS", "PLANNER_NAMES", "make_planner"]
