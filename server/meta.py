"""GET /health, /api/planners, /api/scenarios and /api/presets."""

from __future__ import annotations

import functools
import time
from dataclasses import asdict
from importlib import metadata

from fastapi import APIRouter, Request

from lanechange.core import params as P
from lanechange.server.schemas import HealthOut, PlannersOut, PresetsOut, ScenariosOut

router = APIRouter()

PARAM_MEANINGS = {
    "v0": "desired speed (m/s)",
    "T": "desired time gap (s)",
    "s0": "jam distance (m)",
    "a": "max acceleration (m/s²)",
    "b": "comfortable deceleration (m/s²)",
    "p": "MOBIL politeness",
    "b_safe": "MOBIL safe braking (m/s²)",
    "a_thr": "MOBIL acceleration threshold (m/s²)",
}

SCENARIOS = [
    {"id": 1, "name": "Scenario 1: independent", "rho": 0.0, "description": "the 8 parameters independent uniform"},
    {"id": 2, "name": "Scenario 2: correlated", "rho": 1.0, "description": "one aggressiveness u ~ U(0,1) for all 8"},
    {
        "id": 3,
        "name": "Scenario 3: partially correlated",
        "rho": 0.75,
        "description": "Gaussian copula with Σ = ρ11ᵀ + (1-ρ)I, ρ = 0.75",
    },
]


@functools.cache
def _version() -> str:
    """Installed package version, looked up once: importlib.metadata scans the installed distributions, about 8 ms
    of the event loop's time on a loaded 2-core machine, which every /health paid (issue 28 item 3)."""
    try:
        return metadata.version("lanechange")
    except metadata.PackageNotFoundError:
        return "0+unknown"


@router.head("/health", include_in_schema=False)  # HEAD for load balancers; the schema lists the GET once
@router.get("/health", response_model=HealthOut, tags=["meta"], operation_id="health")
async def health(request: Request) -> dict:
    """Liveness: answers from the event loop even while planning runs in worker threads (HEAD too)."""
    st = request.app.state
    runner_ok, runner_problem = (
        (False, "the job runner is off on this server") if st.runner is None else st.runner.health()
    )
    return {
        "status": "ok",
        "version": _version(),
        "uptime_s": time.time() - st.started_at,
        "live_episodes": len(st.episodes),
        "jobs_runner": runner_ok,
        "jobs_problem": runner_problem,
        "auth": bool(st.settings.api_key),
        "warming": st.warmup.warming,
    }


@router.get("/api/planners", response_model=PlannersOut, tags=["meta"], operation_id="listPlanners")
async def planners(request: Request) -> dict:
    """Planner names, descriptions, default search settings and the service's limits."""
    from lanechange.core import planners as core_planners
    from lanechange.core.planners.registry import VARIANTS

    s = request.app.state.settings
    defaults = asdict(core_planners.PlannerSettings())
    return {
        "planners": [
            {
                "name": v.name,
                "description": v.description,
                "search": v.search.value,
                "belief": v.belief.value,
                "needs_true_state": v.needs_true_state,
                "root": v.root.value,
            }
            for v in VARIANTS
        ],
        "defaults": defaults,
        "limits": {
            "max_iterations": s.max_iterations,
            "max_depth": s.max_depth,
            "max_steps_per_request": s.max_steps_per_request,
            "max_live_episodes": s.max_live_episodes,
            "max_job_episodes": s.max_job_episodes,
            "max_tree_nodes": s.max_tree_nodes,
        },
    }


@router.get("/api/scenarios", response_model=ScenariosOut, tags=["meta"], operation_id="listScenarios")
async def scenarios() -> dict:
    """The paper's three scenarios (ρ = 0, 1, 0.75) with the timid / normal / aggressive parameter table."""
    params = [
        {
            "name": name,
            "meaning": PARAM_MEANINGS.get(name, ""),
            "timid": float(P.TIMID[k]),
            "normal": float(P.NORMAL[k]),
            "aggressive": float(P.AGGRESSIVE[k]),
        }
        for k, name in enumerate(P.THETA_NAMES)
    ]
    return {
        "scenarios": SCENARIOS,
        "parameters": params,
        "lams": [0.5, 1.0, 2.0, 4.0, 8.0],
        "expansions": [round(0.2 * i, 1) for i in range(1, 11)],
    }


@router.get("/api/presets", response_model=PresetsOut, tags=["meta"], operation_id="listPresets")
async def presets() -> dict:
    """The study presets (jobs.spec.PRESETS, their one home) and the defaults of a job's other fields."""
    from lanechange.jobs.spec import PRESETS, JobSpec

    defaults = {k: int(JobSpec.model_fields[k].default) for k in ("episodes", "seed", "iterations", "depth")}
    return {"presets": [{"study": k, **v} for k, v in PRESETS.items()], "defaults": defaults}
