"""The planners' names (SPEC §7), in the planner table's order: the one list both `core.bounds` (which checks a
planner name where it enters) and `core.planners.registry` (which builds each planner from its table row) take.

It sits below both so that checking a name never imports the planners (issue 30 item 7: `core.bounds` ->
`core.planners` -> `core.planners.base` -> `core.bounds` was an import circle).  The registry refuses to import
when its table and this list differ, so the two can never drift apart.
"""

from __future__ import annotations

PLANNER_NAMES: tuple[str, ...] = (
    "omniscient",
    "assume-normal",
    "naive-mdp",
    "naive-mdp-terminal",
    "mean-state-mdp",
    "qmdp",
    "pomcpow",
    "heuristic",
)
"""Every planner this build knows, in the order of `core.planners.registry.VARIANTS` (reports, tables, the UI)."""
