"""The check against the paper (`lanechange fidelity`): named sets of the paper's points, run on the job queue and
compared with the paper's values by z-score.

A point is (planner, λ, ρ) and a metric, success fraction or hard brakes per km (SPEC §8: the mean of per-episode
rates, the paper's definition).  The paper's values and their standard errors are the Scenario 2 (ρ = 1) figure
data shipped as package data (``jobs/paper_scenario2_brakes_per_km.json``, 5000 episodes a point).  For each point

    z = (ours - paper) / sqrt(se_ours² + se_paper²)

and the point passes when |z| <= Z_PASS.  Every point is reported, failing ones included; the run passes only when
every point does.  Each λ of a set is one job of the six planners (cells of a custom grid), so a later, larger set
resumes the episodes a smaller one already ran (`quick` is a subset of `scenario2`).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from functools import cache
from importlib import resources
from typing import Any

from lanechange.core.planners.registry import PLANNER_LABELS
from lanechange.jobs.aggregate import CellStats
from lanechange.jobs.spec import PAPER_PLANNERS, JobSpec, parse_spec

Z_PASS = 3.0
"""A point passes when its |z| is at most this (the issue's threshold: 3 combined standard errors)."""

DEFAULT_EPISODES = 300
DEFAULT_SEED = 40001
"""Episode k of every point uses seed DEFAULT_SEED + k (common random numbers across planners and λ)."""

SCENARIO2_RHO = 1.0
POINT_SETS: dict[str, tuple[float, ...]] = {
    "scenario2": (0.5, 1.0, 2.0, 4.0, 8.0),
    "quick": (1.0, 4.0),
}
"""Named point sets: the λ values of the paper's Scenario 2 curve, all six planners, ρ = 1."""

METRICS = ("success", "hard_brakes_per_km")

PAPER_SERIES = {name: PLANNER_LABELS[name] for name in PAPER_PLANNERS}
"""Planner name -> its series in the paper's figure data, which names each series by the planner's label in the
planner table (core.planners.registry)."""


@cache
def load_reference() -> dict[str, Any]:
    """The paper's Scenario 2 (ρ = 1) success vs hard-brakes-per-km curve for the six planners (package data)."""
    text = resources.files("lanechange.jobs").joinpath("paper_scenario2_brakes_per_km.json").read_text()
    return json.loads(text)


@dataclass(frozen=True)
class PaperPoint:
    """The paper's value of one (planner, λ) of Scenario 2: means and standard errors of both metrics."""

    planner: str
    lam: float
    n: int
    success: float
    success_se: float
    hard_brakes_per_km: float
    hard_brakes_per_km_se: float


def paper_point(planner: str, lam: float) -> PaperPoint:
    """The paper's Scenario 2 point of `planner` at `lam` (KeyError for a planner or λ the figure lacks)."""
    ref = load_reference()
    row = ref["series"][PAPER_SERIES[planner]][list(ref["lambda_order"]).index(lam)]
    # columns: hard_brakes_per_km, fraction_successful, se_x, se_x, se_y, se_y
    return PaperPoint(planner, lam, int(ref["episodes_per_point"]), row[1], row[4], row[0], row[2])


def point_specs(
    points: str, *, episodes: int = DEFAULT_EPISODES, iterations: int = 1000, depth: int = 40, seed: int = DEFAULT_SEED
) -> list[JobSpec]:
    """One job spec per λ of the named point set: the six planners at ρ = 1 (ValueError for an unknown set)."""
    if points not in POINT_SETS:
        raise ValueError(f"unknown point set {points!r}; choose from {', '.join(POINT_SETS)}")
    return [
        parse_spec(
            {
                "study": "custom",
                "planners": list(PAPER_PLANNERS),
                "lams": [lam],
                "rhos": [SCENARIO2_RHO],
                "episodes": episodes,
                "seed": seed,
                "iterations": iterations,
                "depth": depth,
            }
        )
        for lam in POINT_SETS[points]
    ]


def null_se(n: int, paper_se: float, paper_n: int) -> float:
    """The standard error of a mean of n episodes if they came from the paper's distribution:
    the paper's per-episode standard deviation (paper_se * sqrt(paper_n)) over sqrt(n)."""
    return paper_se * math.sqrt(paper_n / n) if n > 0 else math.inf


def z_score(value: float, se: float | None, paper: float, paper_se: float) -> float:
    """(value - paper) / combined standard error; ±inf when both errors are 0 and the values differ."""
    combined = math.sqrt((se or 0.0) ** 2 + paper_se**2)
    diff = value - paper
    if combined > 0.0:
        return diff / combined
    return 0.0 if diff == 0.0 else math.copysign(math.inf, diff)


@dataclass(frozen=True)
class FidelityRow:
    """One point and metric: this project's value and the paper's, both standard errors, z and the verdict."""

    planner: str
    lam: float
    rho: float
    metric: str
    n: int
    value: float | None
    se: float | None
    se_used: float | None
    paper: float
    paper_se: float
    paper_n: int
    z: float | None
    passed: bool

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if d["z"] is not None and not math.isfinite(d["z"]):
            d["z"] = None if math.isnan(d["z"]) else (1e308 if d["z"] > 0 else -1e308)
        return d


def compare_cell(cell: CellStats) -> list[FidelityRow]:
    """The success and hard-brakes-per-km rows of one Scenario 2 cell against the paper.

    A cell without episodes has value None and fails (nothing was measured there).  Where the sample shows no
    variation at all (every episode successful, or no hard brake in any episode) its standard error of 0 says
    nothing about the spread; z then uses ``null_se``, the spread the paper's distribution would give at this n,
    reported as ``se_used`` (otherwise ``se_used == se``).
    """
    ref = paper_point(cell.planner, cell.lam)
    ours = {
        "success": (cell.success_fraction, cell.success_fraction_se),
        "hard_brakes_per_km": (cell.hard_brakes_per_km, cell.hard_brakes_per_km_se),
    }
    theirs = {
        "success": (ref.success, ref.success_se),
        "hard_brakes_per_km": (ref.hard_brakes_per_km, ref.hard_brakes_per_km_se),
    }
    rows = []
    for metric in METRICS:
        value, se = ours[metric]
        paper, paper_se = theirs[metric]
        se_used = se if se else (null_se(cell.n, paper_se, ref.n) if cell.n > 1 else None)
        z = None if value is None or se_used is None else z_score(value, se_used, paper, paper_se)
        passed = z is not None and abs(z) <= Z_PASS
        rows.append(
            FidelityRow(
                cell.planner,
                cell.lam,
                cell.rho_sim,
                metric,
                cell.n,
                value,
                se,
                se_used,
                paper,
                paper_se,
                ref.n,
                z,
                passed,
            )
        )
    return rows


def verdict(rows: list[FidelityRow]) -> dict[str, Any]:
    """Overall verdict: passed iff every row passed; the counts and the failing points."""
    failed = [r for r in rows if not r.passed]
    return {
        "passed": bool(rows) and not failed,
        "n_points": len(rows),
        "n_failed": len(failed),
        "failing": [f"{r.planner} λ={r.lam:g} {r.metric}" for r in failed],
    }


def format_table(rows: list[FidelityRow]) -> str:
    """A fixed-width table, one line per point and metric, failing lines marked."""
    head = (
        f"{'planner':<15} {'λ':>4} {'metric':<8} {'n':>5} {'ours':>7} {'± se':>6} "
        f"{'paper':>7} {'± se':>6} {'z':>6}  verdict"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        metric = "success" if r.metric == "success" else "brk/km"
        val = "—" if r.value is None else f"{r.value:.3f}"
        se = "—" if r.se is None else f"{r.se:.3f}"
        z = "—" if r.z is None else f"{r.z:+.1f}"
        lines.append(
            f"{r.planner:<15} {r.lam:>4g} {metric:<8} {r.n:>5} {val:>7} {se:>6} "
            f"{r.paper:>7.3f} {r.paper_se:>6.3f} {z:>6}  {'pass' if r.passed else 'FAIL'}"
        )
    return "\n".join(lines)
