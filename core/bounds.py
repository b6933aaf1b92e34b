"""Range validation of an episode's configuration: the ONE definition of what values an episode accepts.

SPEC §3 (ρ in [0, 1], expansion factor f > 0), §5 (λ >= 0), §7 (the search budget) and §8 (seeds).  Every entry point
checks through here: ``EpisodeConfig`` itself (so no path can build an episode outside these bounds), the CLIs
(errors as one line, exit code 2), the HTTP schemas (their OpenAPI bounds come from this table; 422s name the field)
and the job specs (every grid value is checked as the episode field it becomes).  A service may cap the budget
further (``ServerSettings.max_iterations``); it never widens these bounds.

The upper bounds are not physics but sanity: a finite but absurd value (λ = 1e308, f = 1e300) overflows the
simulator's arithmetic into NaN records, so it is refused where it enters.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

from lanechange.core.planner_names import PLANNER_NAMES


@dataclass(frozen=True)
class Bound:
    """Closed interval [lo, hi] of one configuration field; `integer` fields must be whole numbers."""

    lo: float
    hi: float
    integer: bool = False
    meaning: str = ""

    def describe(self) -> str:
        """The interval as the messages print it, e.g. ``[0, 1]``."""
        return f"[{_num(self.lo)}, {_num(self.hi)}]"


SEED_MAX = 2**53 - 1
"""The largest seed: 2⁵³ − 1, the largest integer a double holds with every integer below it (JavaScript's
Number.MAX_SAFE_INTEGER).  OpenAPI readers (schemathesis, browsers) take numbers as doubles: near 2⁶³ doubles are 1024
apart, so a seed above any maximum there could read as equal to it, schema-valid yet refused (issue 28: 2⁶³ − 1 and
then 2⁶³ − 1024 both let such seeds through).  Seeds are stored as SQLite INTEGER (signed 64-bit); a job's last seed
(seed + episodes - 1) must be at most this too."""

EPISODE_BOUNDS: dict[str, Bound] = {
    "lam": Bound(0.0, 1e6, meaning="λ, the penalty of an unsafe transition (SPEC §5)"),
    "rho": Bound(0.0, 1.0, meaning="ρ of the world's behaviour distribution (SPEC §3)"),
    "plan_rho": Bound(0.0, 1.0, meaning="ρ the planner assumes (SPEC §3)"),
    "expansion": Bound(0.01, 10.0, meaning="domain expansion factor f of the world (SPEC §3)"),
    "plan_expansion": Bound(0.01, 10.0, meaning="domain expansion factor f the planner assumes (SPEC §3)"),
    "seed": Bound(0, SEED_MAX, integer=True, meaning="episode seed (SPEC §8)"),
    "iterations": Bound(1, 1_000_000, integer=True, meaning="search iterations per decision (SPEC §7)"),
    "depth": Bound(1, 1000, integer=True, meaning="search depth, tree plus rollout (SPEC §7)"),
}


ENV_BOUNDS: dict[str, Bound] = {
    "lc_follow_acc": Bound(0.0, 1e3, meaning="lane-change follower deceleration threshold, m/s² (SPEC §5, §7)"),
}
"""The Gymnasium environment's numeric arguments that are not episode fields (core.gym_env; its λ, ρ and f are
checked as the episode fields above)."""

UNVISITED_INF = "inf"
UNVISITED_ORIGINAL = "original"
UNVISITED_RULES = (UNVISITED_INF, UNVISITED_ORIGINAL)
"""How the searches' UCB scores an unvisited action (the ``unvisited`` setting): "inf", SPEC §7's +inf; "original",
the original code's (core.planners.search.ucb_select_original: its initial q of 0 while log(total visits) <= 0),
issue 22 item 6."""


class ConfigError(ValueError):
    """A configuration value out of its bounds; `field` is the EpisodeConfig field name, `message` says why."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


def check_value(field: str, value: Any, bounds: dict[str, Bound] = EPISODE_BOUNDS) -> float | int:
    """`value` checked against bounds[field] (a number, finite, whole where required, within bounds)."""
    bound = bounds[field]
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(field, f"must be a number, got {short_repr(value)}")
    if isinstance(value, numbers.Integral):
        value = int(value)  # exact, however large (a float conversion could overflow)
    else:
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(field, f"must be a finite number, got {value}")
        if bound.integer and not value.is_integer():
            raise ConfigError(field, f"must be a whole number, got {value}")
    if not bound.lo <= value <= bound.hi:
        raise ConfigError(field, f"must be in {bound.describe()}, got {_num(value)}")
    return int(value) if bound.integer else float(value)


ECHO_CHARS = 64
"""At most this much of a client's value is repeated in an error message."""


def short_repr(value: Any) -> str:
    """repr(value) cut to ECHO_CHARS characters (a 10 kB name is not echoed back whole)."""
    text = repr(value)
    if len(text) <= ECHO_CHARS:
        return text
    size = len(value) if isinstance(value, str) else len(text)
    return f"{text[:ECHO_CHARS]}… ({size} characters)"


def check_planner(name: Any) -> str:
    """A planner name this build knows (core.planner_names.PLANNER_NAMES)."""
    if name not in PLANNER_NAMES:
        raise ConfigError("planner", f"unknown planner {short_repr(name)}; choose from {', '.join(PLANNER_NAMES)}")
    return str(name)


def check_episode(values: dict[str, Any]) -> None:
    """Check every bounded field present in `values` (None means "not given", e.g. plan_rho).

    The planner name is checked where it enters (check_planner: the CLIs, the API, job specs), not here: a job's
    Gymnasium policy cells (jobs.policy) carry a policy name in the same configuration."""
    for field in EPISODE_BOUNDS:
        if values.get(field) is not None:
            check_value(field, values[field])


def check_unvisited(value: Any) -> str:
    """`value` checked against UNVISITED_RULES (ConfigError naming the field ``unvisited``)."""
    if value not in UNVISITED_RULES:
        raise ConfigError("unvisited", f"must be one of {', '.join(UNVISITED_RULES)}, got {short_repr(value)}")
    return str(value)


def _num(v: float) -> str:
    """A bound or value as a short string (1e+06 rather than 1000000.0; integers as integers)."""
    if isinstance(v, int):
        return str(v) if abs(v) < 10**20 else f"an integer of {v.bit_length()} bits"
    if v.is_integer() and abs(v) < 1e6:
        return str(int(v))
    return f"{v:g}"
