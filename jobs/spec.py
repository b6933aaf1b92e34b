"""Job specs (SPEC §8): study presets, the custom grid, validation and the cells of a sweep.

A cell is (planner, λ, ρ_sim, ρ_plan, f).  Episode k of every cell uses seed ``seed + k``, so every planner sees the
same scenes and the same world noise (common random numbers).  The planning model always uses expansion factor 1;
``f`` is the world's.  λ = 0 cells end episodes on ``brake``/``speed`` as well (SPEC §5, the λ = 0 studies).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from lanechange.core.bounds import SEED_MAX, UNVISITED_INF, ConfigError, check_unvisited, check_value, short_repr
from lanechange.jobs.policy import is_policy

if TYPE_CHECKING:
    from lanechange.core.episode import EpisodeConfig

PAPER_PLANNERS: tuple[str, ...] = ("omniscient", "assume-normal", "naive-mdp", "mean-state-mdp", "qmdp", "pomcpow")
ALL_PLANNERS = "all"
"""The planners entry that means PAPER_PLANNERS (alone in the list, or as the whole CLI value)."""
STUDIES: tuple[str, ...] = ("pareto", "correlation", "correlation-robustness", "domain-robustness", "custom")
StudyName = Literal["pareto", "correlation", "correlation-robustness", "domain-robustness", "custom"]

_RHO_GRID = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
_F_GRID = [0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0]

# SPEC §8 grids.  `plan_rhos: None` means "plan with the world's ρ" (ρ_plan = ρ_sim).
PRESETS: dict[str, dict[str, Any]] = {
    "pareto": {
        "planners": list(PAPER_PLANNERS),
        "lams": [0.5, 1.0, 2.0, 4.0, 8.0],
        "rhos": [0.0, 1.0, 0.75],
        "plan_rhos": None,
        "expansions": [1.0],
    },
    # The paper's figure leaves Naive MDP out ("significantly lower than the other approaches").
    "correlation": {
        "planners": ["qmdp", "pomcpow", "mean-state-mdp", "assume-normal", "omniscient"],
        "lams": [0.0],
        "rhos": list(_RHO_GRID),
        "plan_rhos": None,
        "expansions": [1.0],
    },
    "correlation-robustness": {
        "planners": ["pomcpow", "qmdp"],
        "lams": [0.0],
        "rhos": list(_RHO_GRID),
        "plan_rhos": [0.0, 1.0],
        "expansions": [1.0],
    },
    "domain-robustness": {
        "planners": list(PAPER_PLANNERS),
        "lams": [0.0],
        "rhos": [0.75],
        "plan_rhos": None,
        "expansions": list(_F_GRID),
    },
    "custom": {
        "planners": ["heuristic"],
        "lams": [1.0],
        "rhos": [0.0],
        "plan_rhos": None,
        "expansions": [1.0],
    },
}

DEFAULT_MAX_EPISODES = 2_000_000
"""Default cap on a job's total episodes (cells × episodes); override with LANECHANGE_MAX_EPISODES or the
validation context ``{"max_episodes": N}``."""


def max_episodes_limit(context: dict[str, Any] | None = None) -> int:
    """The configured maximum number of episodes in one job."""
    if context and context.get("max_episodes") is not None:
        return int(context["max_episodes"])
    env = os.environ.get("LANECHANGE_MAX_EPISODES")
    return int(env) if env else DEFAULT_MAX_EPISODES


def known_planners(context: dict[str, Any] | None = None) -> tuple[str, ...]:
    """Planner names accepted now: core.planners.PLANNER_NAMES, read at validation time."""
    if context and context.get("known_planners") is not None:
        return tuple(context["known_planners"])
    from lanechange.core.planners import PLANNER_NAMES

    return tuple(PLANNER_NAMES)


@dataclass(frozen=True)
class Cell:
    """One point of a sweep grid."""

    index: int
    planner: str
    lam: float
    rho_sim: float
    rho_plan: float
    expansion: float

    @property
    def terminate_unsafe(self) -> bool:
        """λ = 0 studies end episodes on brake/speed (SPEC §5)."""
        return self.lam == 0.0

    def key(self) -> tuple[str, float, float, float, float]:
        """(planner, λ, ρ_sim, ρ_plan, f)."""
        return (self.planner, self.lam, self.rho_sim, self.rho_plan, self.expansion)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict, as stored and served."""
        return {
            "cell": self.index,
            "planner": self.planner,
            "lam": self.lam,
            "rho_sim": self.rho_sim,
            "rho_plan": self.rho_plan,
            "expansion": self.expansion,
            "terminate_unsafe": self.terminate_unsafe,
        }


GRID_FIELDS = {"lams": "lam", "rhos": "rho", "plan_rhos": "plan_rho", "expansions": "expansion"}
"""The EpisodeConfig field each grid list becomes: its values are checked by that field's bounds (core.bounds)."""


def _checked(name: str, field: str, value: Any) -> float | int:
    """lanechange.core.bounds.check_value, its error naming the spec field `name` (a ValueError for pydantic)."""
    try:
        return check_value(field, value)
    except ConfigError as exc:
        raise ValueError(f"{name}: {exc.message}") from None


def _float_list(value: Any) -> Any:
    if isinstance(value, str):
        value = [v for v in value.replace(" ", "").split(",") if v != ""]
    return value


HASH_NEUTRAL = ("unvisited",)
"""Spec fields added after jobs were stored: at their default they are not part of the canonical JSON or the hash."""


class JobSpec(BaseModel):
    """A sweep: a study preset (whose grid fills every field left out) or a custom grid."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    study: StudyName = Field(
        "custom", description="pareto, correlation, correlation-robustness, domain-robustness, or custom"
    )
    planners: list[str] = Field(description="planner names; 'all' means the six paper planners")
    lams: list[float] = Field(description="λ values (safety weight); 0 also ends episodes on brake/speed")
    rhos: list[float] = Field(description="world (simulation) correlations ρ_sim in [0, 1]")
    plan_rhos: list[float] | None = Field(None, description="planning correlations ρ_plan; null: plan with ρ_sim")
    expansions: list[float] = Field(description="world parameter-domain expansion factors f > 0; planners use 1")
    episodes: int = Field(100, description="episodes per cell")
    seed: int = Field(0, description="base seed: episode k of every cell uses seed + k")
    iterations: int = Field(1000, description="search iterations per decision")
    depth: int = Field(40, description="search depth")
    unvisited: str = Field(
        UNVISITED_INF,
        description="UCB of an unvisited action: inf (SPEC §7) or original (the original code's, issue 22 item 6)",
    )

    @model_validator(mode="before")
    @classmethod
    def _fill_from_preset(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        data = {k: v for k, v in data.items() if v is not None}
        study = data.get("study", "custom")
        # An unknown study takes the custom grid, so it is reported on its own, not with every grid field missing.
        preset = PRESETS.get(study, PRESETS["custom"]) if isinstance(study, str) else PRESETS["custom"]
        for key, value in preset.items():
            if key not in data:
                data[key] = value
        planners = data.get("planners")
        if planners == ALL_PLANNERS or planners == [ALL_PLANNERS]:
            data["planners"] = list(PAPER_PLANNERS)
        elif isinstance(planners, str):
            data["planners"] = [p for p in planners.replace(" ", "").split(",") if p]
        for key in ("lams", "rhos", "plan_rhos", "expansions"):
            if key in data:
                data[key] = _float_list(data[key])
        return data

    @field_validator("planners")
    @classmethod
    def _check_planners(cls, value: list[str], info: ValidationInfo) -> list[str]:
        if not value:
            raise ValueError("planners must not be empty")
        names = known_planners(info.context)
        allow_policies = bool(info.context and info.context.get("allow_policies"))  # jobs.policy: CLI only
        unknown = [p for p in value if p not in names and not (allow_policies and is_policy(p))]
        if unknown:
            raise ValueError(
                f"unknown planner {short_repr(unknown[0])}; choose from {', '.join(names)} (or {ALL_PLANNERS!r})"
            )
        if len(set(value)) != len(value):
            raise ValueError("planners contains a duplicate")
        return value

    @field_validator("lams", "rhos", "plan_rhos", "expansions")
    @classmethod
    def _check_grid(cls, value: list[float] | None, info: ValidationInfo) -> list[float] | None:
        name = info.field_name
        if value is None:
            return None
        if not value:
            raise ValueError(f"{name} must not be empty")
        if len(set(value)) != len(value):
            raise ValueError(f"{name} contains a duplicate")
        # + 0.0 turns -0.0 into 0.0: the two are one value, and must make one canonical JSON and one hash (issue 28).
        return [float(_checked(name, GRID_FIELDS[name], v)) + 0.0 for v in value]

    @field_validator("episodes")
    @classmethod
    def _check_episodes(cls, value: int) -> int:
        if value < 1:
            raise ValueError(f"episodes must be >= 1, got {value}")
        return value

    @field_validator("seed", "iterations", "depth")
    @classmethod
    def _check_scalar(cls, value: int, info: ValidationInfo) -> int:
        return int(_checked(info.field_name, info.field_name, value))

    @field_validator("unvisited")
    @classmethod
    def _check_unvisited(cls, value: str) -> str:
        try:
            return check_unvisited(value)
        except ConfigError as exc:
            raise ValueError(exc.message) from None

    @model_validator(mode="after")
    def _check_size(self, info: ValidationInfo) -> JobSpec:
        last_seed = self.seed + self.episodes - 1
        if last_seed > SEED_MAX:
            raise ValueError(f"seed: the last episode's seed {last_seed} (seed + episodes - 1) exceeds {SEED_MAX}")
        limit = max_episodes_limit(info.context)
        total = self.n_cells * self.episodes
        if total > limit:
            raise ValueError(
                f"episodes: {self.episodes} per cell × {self.n_cells} cells = {total} exceeds the maximum of {limit}"
            )
        return self

    @property
    def n_cells(self) -> int:
        """Number of cells in the grid."""
        n_plan = 1 if self.plan_rhos is None else len(self.plan_rhos)
        return len(self.planners) * len(self.lams) * len(self.rhos) * n_plan * len(self.expansions)

    @property
    def total_episodes(self) -> int:
        """Cells × episodes per cell."""
        return self.n_cells * self.episodes

    def cells(self) -> list[Cell]:
        """The grid in a fixed order: planner, λ, ρ_sim, ρ_plan, f (last varies fastest)."""
        out: list[Cell] = []
        for planner in self.planners:
            for lam in self.lams:
                for rho in self.rhos:
                    for rho_plan in [rho] if self.plan_rhos is None else self.plan_rhos:
                        for f in self.expansions:
                            out.append(Cell(len(out), planner, lam, rho, rho_plan, f))
        return out

    def episode_config(self, cell: Cell, episode: int) -> EpisodeConfig:
        """The closed-loop configuration of episode `episode` (0-based) of `cell`."""
        from lanechange.core.episode import EpisodeConfig

        return EpisodeConfig(
            planner=cell.planner,
            lam=cell.lam,
            rho=cell.rho_sim,
            plan_rho=cell.rho_plan,
            expansion=cell.expansion,
            plan_expansion=1.0,
            terminate_unsafe=cell.terminate_unsafe,
            seed=self.seed + episode,
            iterations=self.iterations,
            depth=self.depth,
            collect_tree=False,
            collect_rollouts=False,
            unvisited=self.unvisited,
        )

    def canonical_json(self) -> str:
        """Deterministic JSON of the fully resolved spec (what is stored and hashed).  A field added later
        (HASH_NEUTRAL) is left out at its default, so the specs stored before it keep their hash."""
        data = self.model_dump(mode="json")
        for name in HASH_NEUTRAL:
            if data[name] == type(self).model_fields[name].default:
                del data[name]
        return json.dumps(data, sort_keys=True, separators=(",", ":"))

    def spec_hash(self) -> str:
        """SHA-256 of canonical_json(): identical specs share it."""
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()


def parse_spec(data: dict[str, Any], *, context: dict[str, Any] | None = None) -> JobSpec:
    """Validate a spec from a dict (CLI flags or a JSON body); raises pydantic.ValidationError."""
    return JobSpec.model_validate(data, context=context)


def spec_error_message(exc: Exception) -> str:
    """One line naming the offending field(s) of a pydantic ValidationError."""
    errors = getattr(exc, "errors", None)
    if not callable(errors):
        return str(exc)
    parts = []
    for err in exc.errors():  # type: ignore[attr-defined]
        loc = ".".join(str(x) for x in err.get("loc", ()) if not isinstance(x, int))
        msg = str(err.get("msg", "")).removeprefix("Value error, ")
        if loc and not msg.startswith(loc):
            msg = f"{loc}: {msg}"
        parts.append(msg)
    return "; ".join(parts)
