"""How a planner is named in tables and figures: the planner table's display name (the paper's for its six), a
Gymnasium policy reference (not in the table) as it is.  Apart from jobs.plots so that the tables (jobs.report's
summary) need no matplotlib (the ``plots`` extra, issue 30 item 6)."""

from __future__ import annotations

from lanechange.core.planners.registry import PLANNER_LABELS


def planner_label(name: str) -> str:
    """The display name of a planner from the planner table (the paper's for its six); a policy reference (not
    in the table) is shown as it is."""
    return PLANNER_LABELS.get(name, name)
