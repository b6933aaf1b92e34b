"""The SPEC §8 per-episode record: one definition from which the episode builds it, the job store derives its SQL
columns and the server its response model (issue 12 item 4)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class RecordField:
    """One field of the record: name, Python type (str, float, int or bool) and what it means."""

    name: str
    type: type
    description: str


EPISODE_RECORD: tuple[RecordField, ...] = (
    RecordField("planner", str, "planner name (lanechange.core.planners.PLANNER_NAMES)"),
    RecordField("lam", float, "λ, the safety weight of the reward"),
    RecordField("rho", float, "world (simulation) correlation ρ_sim"),
    RecordField("plan_rho", float, "planning correlation ρ_plan"),
    RecordField("expansion", float, "world parameter-domain expansion factor f"),
    RecordField("plan_expansion", float, "planning parameter-domain expansion factor"),
    RecordField("seed", int, "episode seed"),
    RecordField("terminal", str, "'' while running, else distance / lane / steps / brake / speed"),
    RecordField("success", bool, "the ego reached the target lane"),
    RecordField("steps", int, "steps played"),
    RecordField("distance", float, "ego distance travelled (m)"),
    RecordField("hard_brakes", int, "hard-braking events over the episode (SPEC §5)"),
    RecordField("unsafe", bool, "some step was unsafe"),
    RecordField("min_speed", float, "lowest speed of a present car over the episode (m/s)"),
    RecordField("mean_plan_ms", float, "mean planning time per step (ms)"),
    RecordField("max_plan_ms", float, "largest planning time of a step (ms)"),
    RecordField("iterations", int, "mean search iterations per decision"),
    RecordField("depth", int, "search depth"),
)
RECORD_KEYS: tuple[str, ...] = tuple(f.name for f in EPISODE_RECORD)
TIMING_KEYS: tuple[str, ...] = ("mean_plan_ms", "max_plan_ms")
"""Fields that depend on the machine, not on the seed."""


def make_record(values: Mapping[str, Any]) -> dict[str, Any]:
    """The record from `values`: exactly EPISODE_RECORD's fields, in its order, each as its declared type.

    Every producer of a record (core.episode.Episode, core.gym_policies) builds it here, so a field added to the
    definition is one a producer must fill (KeyError naming the missing and the unknown fields otherwise).
    """
    missing = [k for k in RECORD_KEYS if k not in values]
    unknown = [k for k in values if k not in RECORD_KEYS]
    if missing or unknown:
        raise KeyError(f"episode record: missing {missing}, unknown {unknown}")
    return {f.name: f.type(values[f.name]) for f in EPISODE_RECORD}
