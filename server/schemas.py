"""Request and response bodies of the HTTP API (pydantic), kept apart from the core dataclasses they are built from.

Length (about 550 lines, over the project's 500): every body of the API in one place, so the OpenAPI document has
one source; each model is a few lines, and splitting them by route would scatter the shared field types.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, create_model

from lanechange.core.bounds import EPISODE_BOUNDS, UNVISITED_INF, UNVISITED_RULES
from lanechange.core.record import EPISODE_RECORD

# Static schema bounds come from the one range definition (core.bounds); the configurable (usually tighter) limits
# of ServerSettings are checked per request.
DEPTH_MAX = int(EPISODE_BOUNDS["depth"].hi)
STEPS_MAX = 10_000


def _integral(value: Any) -> Any:
    """66.0 as 66: JSON Schema's `integer` includes integral numbers written with a fraction (issue 19, D9); 66.5,
    NaN, strings and booleans are left as they are, for the strict check to refuse."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


WholeNumber = Annotated[int, BeforeValidator(_integral)]
"""A request integer: an int, or a float with an integral value."""

OptionalWholeNumber = Annotated[int | None, BeforeValidator(_integral)]
"""WholeNumber or null. The validator wraps the union (not `WholeNumber | None`) so that a Field's bounds are published
as JSON Schema's minimum / maximum; on `WholeNumber | None` pydantic publishes them as its own `ge` / `le` keys, which
no client reads (issue 19, D9)."""


SERVER_CAPPED = ("iterations", "depth")
"""Fields whose upper limit is the service's own (ServerSettings.max_iterations / max_depth, never above core.bounds):
the route checks it with one message and OpenAPI shows it as the maximum, so a client meets one limit, not two."""


UNVISITED_HELP = "UCB of an unvisited action: inf (SPEC §7) or original (the original code's rule, issue 22 item 6)"


def _upper(field: str) -> dict[str, Any]:
    """The upper bound of EPISODE_BOUNDS[field] as pydantic Field arguments: `le`, or none for SERVER_CAPPED fields.

    OpenAPI numbers are read as doubles (FastAPI's own schema model and schemathesis among the readers), so every
    bound is one a double holds exactly (core.bounds.SEED_MAX); an exclusive maximum of 2⁶³ still let schemathesis
    generate seeds above it (issue 19, D9; issue 28)."""
    b = EPISODE_BOUNDS[field]
    if field in SERVER_CAPPED:
        return {}
    if b.integer and float(b.hi) != b.hi:
        raise ValueError(f"{field}: the bound {b.hi} is not exact as a double")
    return {"le": b.hi}


def grid_item(field: str) -> Any:
    """A grid list's item type: a float whose bounds, EPISODE_BOUNDS[field], are published as the items' minimum and
    maximum, so a schema-valid list is one the job spec takes (issue 28: `expansions: [0.0]` was schema-valid and
    refused).  The check itself stays the job spec's (jobs.spec, one message naming the list, as for every grid)."""
    b = EPISODE_BOUNDS[field]
    return Annotated[float, Field(json_schema_extra={"minimum": b.lo, "maximum": b.hi})]


def bounded(field: str, default: Any, description: str | None = None) -> Any:
    """A pydantic Field with the bounds and meaning of core.bounds.EPISODE_BOUNDS[field] (shown in OpenAPI); for the
    SERVER_CAPPED fields only the lower bound (the upper is the service's)."""
    b = EPISODE_BOUNDS[field]
    return Field(default, ge=b.lo, description=description or b.meaning, **_upper(field))


class Strict(BaseModel):
    """Request base: unknown fields, NaN / infinity and loose types ("1" or true for a number) are rejected."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class Out(BaseModel):
    """Response base."""

    model_config = ConfigDict(allow_inf_nan=True)


# ----------------------------------------------------------------------------------------------------------- errors
class FieldErrorOut(Out):
    """One invalid input: the field's dotted path, the message and pydantic's error type."""

    field: str
    message: str
    type: str = "value_error"


class ErrorOut(Out):
    """Every 4xx body: a one-line message naming the field where there is one, and the per-field list."""

    detail: str
    errors: list[FieldErrorOut] = Field(default_factory=list)


# ----------------------------------------------------------------------------------------------------------- meta
class HealthOut(Out):
    """Liveness and a few counters."""

    status: Literal["ok"] = "ok"
    version: str
    uptime_s: float
    live_episodes: int
    jobs_runner: bool = Field(
        description="whether this process's job runner can run jobs now: its thread is alive and the store takes "
        "writes (false while the disk is full, until a write probe succeeds)"
    )
    jobs_problem: str | None = Field(None, description="why jobs_runner is false (null when it is true)")
    auth: bool = Field(description="whether mutating endpoints require X-API-Key")
    warming: bool = Field(False, description="whether the planners' numba kernels are still compiling (start-up)")


class PlannerOut(Out):
    """One planner: its row of the planner table (core.planners.registry)."""

    name: str
    description: str
    search: str | None = Field(None, description="dpw, pomcpow or none")
    belief: str | None = Field(
        None, description="none, aggressiveness, or by-rho (aggressiveness at ρ = 1, else joint)"
    )
    needs_true_state: bool | None = Field(None, description="plans on the true state, behaviours included")
    root: str | None = Field(None, description="how the other cars' behaviours at the root are made")


class PlannerLimitsOut(Out):
    """The service's caps on the search budget."""

    max_iterations: int
    max_depth: int
    max_steps_per_request: int
    max_live_episodes: int
    max_job_episodes: int
    max_tree_nodes: int


class PlannersOut(Out):
    """Planner names, descriptions, default settings and the service's limits."""

    planners: list[PlannerOut]
    defaults: dict[str, float | int | bool | str | None]
    limits: PlannerLimitsOut


class PresetOut(Out):
    """One study preset (jobs.spec.PRESETS): the grid a job of that study gets for every field left out."""

    study: str
    planners: list[str]
    lams: list[float]
    rhos: list[float]
    plan_rhos: list[float] | None = Field(description="null: plan with the world's ρ (ρ_plan = ρ_sim)")
    expansions: list[float]


class PresetsOut(Out):
    """The study presets of SPEC §8 and the job defaults (episodes, seed, iterations, depth)."""

    presets: list[PresetOut]
    defaults: dict[str, int]


class ParameterOut(Out):
    """One row of the SPEC §2 behaviour-parameter table."""

    name: str
    meaning: str
    timid: float
    normal: float
    aggressive: float


class ScenarioOut(Out):
    """A behaviour distribution Θ of SPEC §3."""

    id: int
    name: str
    rho: float
    description: str


class ScenariosOut(Out):
    """The paper's three scenarios and the parameter table they share."""

    scenarios: list[ScenarioOut]
    parameters: list[ParameterOut]
    lams: list[float]
    expansions: list[float]


# ----------------------------------------------------------------------------------------------------------- episodes
class PlannerSettingsIn(Strict):
    """Search budget of one episode's planner."""

    iterations: WholeNumber = bounded("iterations", 1000)
    depth: WholeNumber = bounded("depth", 40)
    collect_tree: bool = Field(True, description="keep each decision's search tree for GET .../decision")
    collect_rollouts: bool = Field(False, description="also keep the rollout trajectories")
    unvisited: Literal[UNVISITED_RULES] = Field(UNVISITED_INF, description=UNVISITED_HELP)


class EpisodeCreate(Strict):
    """A new interactive episode."""

    planner: str = Field("heuristic", min_length=1, max_length=64, description="one of GET /api/planners")
    lam: float = bounded("lam", 1.0)
    rho: float = bounded("rho", 0.0)
    plan_rho: float | None = bounded("plan_rho", None, "ρ the planner assumes (default: rho)")
    expansion: float = bounded("expansion", 1.0)
    plan_expansion: float = bounded("plan_expansion", 1.0)
    terminate_unsafe: bool = Field(False, description="end on a hard brake or a too-slow car (the λ = 0 studies)")
    seed: WholeNumber = bounded("seed", 0)
    settings: PlannerSettingsIn = Field(default_factory=PlannerSettingsIn)


class StepRequest(Strict):
    """How many steps to play."""

    n: WholeNumber = Field(1, ge=1, le=STEPS_MAX, description="steps to play (stops early at the end of the episode)")


class CarOut(Out):
    """One car of the scene (x relative to the moving road section; the ego sits at x = 50)."""

    slot: int
    id: int
    x: float
    y: float
    v: float
    ydot: float
    ego: bool
    aggressiveness: float | None = Field(None, description="true aggressiveness in [0, 1] (0 timid, 1 aggressive)")


class StateOut(Out):
    """The world state."""

    distance: float
    time: float
    steps: int
    cars: list[CarOut]


class EpisodeConfigOut(Out):
    """The episode's configuration as it runs."""

    planner: str
    lam: float
    rho: float
    plan_rho: float | None
    expansion: float
    plan_expansion: float
    terminate_unsafe: bool
    seed: int
    iterations: int
    depth: int
    collect_tree: bool
    collect_rollouts: bool
    unvisited: str


class _RecordBase(Out):
    model_config = ConfigDict(extra="allow")


EpisodeRecordOut = create_model(
    "EpisodeRecordOut",
    __base__=_RecordBase,
    __doc__="The SPEC §8 per-episode record so far (fields: core.record.EPISODE_RECORD).",
    **{f.name: (f.type, Field(description=f.description)) for f in EPISODE_RECORD},
)


class EpisodeOut(Out):
    """A live episode."""

    id: str
    config: EpisodeConfigOut
    state: StateOut
    steps: int
    done: bool
    terminal: str = Field(description="'' while running, else distance / lane / steps / brake / speed")
    record: EpisodeRecordOut
    created_at: float
    evicted: list[str] = Field(default_factory=list, description="ids evicted to make room (POST only)")
    error: str | None = Field(None, description="set when the simulator failed on a step; the episode cannot go on")


class EpisodeSummaryOut(Out):
    """A live episode in the list."""

    id: str
    planner: str
    seed: int
    steps: int
    done: bool
    terminal: str
    last_used: float


class EpisodeListOut(Out):
    """The live episodes, most recently used last."""

    episodes: list[EpisodeSummaryOut]
    max_live_episodes: int


class StepOut(Out):
    """One played step: action, reward, flags and the resulting state."""

    step: int
    action: int
    action_name: str
    reward: float
    terminal: str
    hard_brakes: int
    unsafe: bool
    plan_ms: float
    done: bool
    state: StateOut


class StepsOut(Out):
    """The steps one request played."""

    id: str
    steps: list[StepOut]
    done: bool
    terminal: str
    record: EpisodeRecordOut


class DecisionSummaryOut(Out):
    """The last decision without its tree (what the episode stream sends per step)."""

    step: int = Field(description="the episode step this decision chose the action of")
    action: int
    action_name: str
    plan_ms: float
    iterations: int
    q: list[float | None] = Field(description="root action values by action index (null: pruned)")
    n: list[int] = Field(description="root action visit counts by action index")
    n_nodes: int = Field(0, description="nodes in the recorded tree (0: none recorded)")


class TreeOut(Out):
    """A search tree as flat arrays (core.planners.tree): node i of every list is node node_id[i]."""

    model_config = ConfigDict(extra="allow")

    n_nodes: int
    n_total: int
    node_id: list[int]
    kind: list[int] = Field(description="0 state / observation node, 1 action node")
    parent: list[int]
    action: list[int]
    visits: list[int]
    value: list[float | None]
    depth: list[int]
    edges: list[list[int]] = Field(default_factory=list, description="[parent, child] pairs of node ids")


class DecisionOut(Out):
    """The last decision of an episode with its search tree (null before the first step)."""

    id: str
    steps: int
    action_names: list[str]
    decision: DecisionSummaryOut | None
    tree: TreeOut | None


class HistogramOut(Out):
    """Weighted histogram of a car's particle aggressiveness over [0, 1]."""

    edges: list[float]
    weights: list[float] = Field(description="fraction of the particle weight per bin (sums to 1)")


class CarBeliefOut(Out):
    """One other car: its true behaviour and, when there is a belief, the filter's view of it."""

    slot: int
    id: int
    true_theta: dict[str, float]
    true_aggressiveness: float
    n_particles: int | None = None
    mean_theta: dict[str, float] | None = None
    mean_aggressiveness: float | None = None
    std_aggressiveness: float | None = None
    histogram: HistogramOut | None = None
    particles: list[float] | None = Field(None, description="a sample of particle aggressiveness values")


class BeliefOut(Out):
    """Per-car beliefs (empty belief fields for planners without a filter) and the true parameters."""

    id: str
    steps: int
    kind: str = Field(description="'none' when the planner keeps no belief, else the filter kind")
    parameters: list[str]
    cars: list[CarBeliefOut]


# ----------------------------------------------------------------------------------------------------------- jobs
class JobCreate(Strict):
    """A sweep (jobs.spec.JobSpec): a study preset fills every grid field left out; `custom` is a free grid."""

    study: Literal["pareto", "correlation", "correlation-robustness", "domain-robustness", "custom"] | None = Field(
        None, description="study preset (default custom)"
    )
    planners: list[str] | None = Field(
        None, min_length=1, description="planner names, or ['all'] for the six paper planners"
    )
    # Grid values are checked by JobSpec with the bounds of the episode field each becomes (core.bounds).
    lams: list[grid_item("lam")] | None = Field(  # type: ignore[valid-type]
        None, min_length=1, description="λ values; 0 also ends episodes on brake / speed"
    )
    rhos: list[grid_item("rho")] | None = Field(None, min_length=1, description="world correlations ρ_sim")  # type: ignore[valid-type]
    plan_rhos: list[grid_item("plan_rho")] | None = Field(  # type: ignore[valid-type]
        None, min_length=1, description="planning correlations ρ_plan (null: ρ_sim)"
    )
    expansions: list[grid_item("expansion")] | None = Field(  # type: ignore[valid-type]
        None, min_length=1, description="world domain expansion factors f"
    )
    episodes: OptionalWholeNumber = Field(None, ge=1, le=10**9, description="episodes per cell")
    seed: OptionalWholeNumber = bounded("seed", None, "base seed: episode k of every cell uses seed + k")
    iterations: OptionalWholeNumber = bounded("iterations", None)
    depth: OptionalWholeNumber = bounded("depth", None)
    unvisited: Literal[UNVISITED_RULES] | None = Field(None, description=f"{UNVISITED_HELP} (default inf)")
    force: bool = Field(False, description="run again even when an identical job has finished (default: return it)")
    allow_other_code: bool = Field(
        False,
        description="return or resume an identical job that another package version or kernel source ran (default: "
        "409 naming both codes)",
    )


class JobOut(Out):
    """A job: its spec, status, progress and ETA."""

    model_config = ConfigDict(extra="allow")

    id: int
    status: str = Field(description="queued / running / done / failed / cancelled")
    study: str
    spec: dict[str, Any]
    cells: int = Field(description="cells in the grid")
    total: int = Field(description="episodes in the job")
    done: int = Field(description="episodes stored")
    failed: int = Field(0, description="episodes that raised")
    progress: float = Field(description="done / total in [0, 1]")
    eta_s: float | None = Field(None, description="estimated seconds left (null: unknown)")
    rate: float | None = Field(None, description="episodes per second of the current run")
    created_at: float | None = None
    started_at: float | None = None
    finished_at: float | None = None
    code_version: str = Field(
        "unknown", description="package version(s) that ran the job, comma-separated (unknown: before provenance)"
    )
    kernel_hash: str = Field("unknown", description="kernel-source hash(es) that ran the job (core/jit.py's cache key)")
    updated_at: float | None = None
    error: str | None = None
    runs: int = Field(0, description="times a runner started this job")
    resumed: bool = Field(False, description="POST only: an identical unfinished job was resumed")
    existing: bool = Field(False, description="POST only: an identical finished job was returned, nothing runs")
    label: str | None = Field(None, description="the researcher's name for the job (PATCH /api/jobs/{id})")
    deleted: bool = Field(False, description="DELETE ?purge=true only: the job and its results were deleted")


class JobListOut(Out):
    """Jobs, newest first."""

    jobs: list[JobOut]


class CellsOut(Out):
    """Per-cell aggregates of a job (jobs.aggregate.CellStats)."""

    id: int
    cells: list[dict[str, Any]] = Field(
        description="one object per cell with the fields of jobs.aggregate.CellStats; hard_brakes_per_km is the "
        "paper's: the mean over the cell's episodes of 1000 * hard_brakes / distance (m), 0 for an episode with no "
        "distance, hard_brakes_per_km_se its standard error, hard_brakes_per_km_boot_se / _boot_lo / _boot_hi its "
        "seeded bootstrap over the episodes (standard deviation and 95 % percentile interval); "
        "hard_brakes_per_km_total is the ratio of totals (all hard brakes / all km), hard_brakes_per_km_total_se its "
        "delta-method standard error"
    )


class BrakeHistogramOut(Out):
    """One cell's distribution of per-episode hard brakes per km (jobs.aggregate.rate_histogram)."""

    cell: int
    planner: str
    lam: float
    rho_sim: float
    rho_plan: float
    expansion: float
    terminate_unsafe: bool
    n: int = Field(description="episodes stored for the cell")
    zero: int = Field(description="episodes without a hard brake (rate 0)")
    edges: list[float] = Field(description="bin edges (per km) of the braking episodes' rates, from 0; [] if none")
    counts: list[int] = Field(description="braking episodes per bin (len(edges) - 1 of them)")


class BrakeHistogramsOut(Out):
    """Per cell of a job, the histogram of its episodes' hard brakes per km: the tail that drives the mean."""

    id: int
    cells: list[BrakeHistogramOut]


class EpisodeRowsOut(Out):
    """Stored episode rows of a job (SPEC §8 fields plus cell, episode, elapsed_s, run), in (cell, episode) order."""

    id: int
    total: int = Field(description="rows stored for the job (or the cell)")
    offset: int
    rows: list[dict[str, Any]]


class JobErrorsOut(Out):
    """Episodes that raised, with their tracebacks."""

    id: int
    errors: list[dict[str, Any]]


class PlotOut(Out):
    """One plot of a job."""

    name: str
    title: str
    svg: str
    png: str


class PlotListOut(Out):
    """The plots a job's grid supports."""

    id: int
    plots: list[PlotOut]


class PlannerStyleOut(Out):
    """How the figures draw a planner (jobs.plots.planner_style), so the browser's plots use the same colours."""

    label: str
    color: str = Field(description="CSS colour, #rrggbb")
    marker: str = Field(description="matplotlib marker code")


class ReferencePointOut(Out):
    """One point of the paper's curve: its λ, means and standard errors."""

    lam: float
    hard_brakes_per_km: float
    hard_brakes_per_km_se: float
    success_fraction: float
    success_fraction_se: float


class ReferenceSeriesOut(Out):
    """The paper's curve of one planner."""

    planner: str
    label: str
    points: list[ReferencePointOut]


class PlotReferenceOut(Out):
    """The paper's Scenario 2 curves (success against hard brakes per km) and every planner's plot style."""

    source: str
    rho: float = Field(description="the scenario's correlation (the curves belong on plots of this ρ)")
    episodes_per_point: int
    series: list[ReferenceSeriesOut]
    styles: dict[str, PlannerStyleOut]
