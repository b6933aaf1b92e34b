"""The check against published numbers (`lanechange fidelity`): reference points (jobs.reference: the paper's
Scenario 2 figure data, packaged, or any file in that format) compared with this project's cells by z-score.

A point is a study cell (planner, λ, ρ, ρ_plan, f) and a metric (jobs.aggregate.METRICS).  For each

    z = (ours - reference) / sqrt(se_ours² + se_reference²)

and the point passes when |z| <= Z_PASS.  For a metric with a bootstrap interval (hard brakes per km, a heavy-tailed
mean: jobs.aggregate.bootstrap_mean) se_ours is the larger of

- the bootstrap's spread on the reference's side: the distance from our value to the end of the BOOTSTRAP_LEVEL
  percentile interval that faces the reference, over that level's normal quantile (1.96 for 95 %), and
- the reference's own per-episode spread at our n (null_se: the spread our mean would have if our episodes came
  from the reference's distribution, the test's null hypothesis).

The floor is needed because a bootstrap resamples only the tail a sample has: seven brakes in 300 episodes
bootstrap to 2 … 12 events, as narrow as the normal SE, while the rate's true spread is wider.  On a heavy-tailed
population of known spread (tests/test_fidelity_bootstrap.py) the normal SE and the bootstrap side alone each fail
the true value in about 4 % of 300-episode samples at |z| <= 3 (nominal 0.3 %); with the floor, in none (issue 32).
Every point is reported, failing ones included; the run passes only when
every point does.  The cells are measured on the job queue, one job per (λ, ρ, ρ_plan, f) (jobs.reference.job_specs),
so a later, larger set resumes the episodes a smaller one already ran (`quick` is a subset of `scenario2`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from statistics import NormalDist
from typing import Any

from lanechange.jobs.aggregate import BOOTSTRAP_LEVEL, METRICS, CellStats, fraction_se, metric_interval, metric_value
from lanechange.jobs.reference import Reference, ReferencePoint

Z_PASS = 3.0
"""A point passes when its |z| is at most this (the issue's threshold: 3 combined standard errors)."""

DEFAULT_EPISODES = 300
DEFAULT_SEED = 40001
"""Episode k of every point uses seed DEFAULT_SEED + k (common random numbers across planners and λ)."""

SCENARIO2_CELL = {"rho": 1.0, "expansion": 1.0}
"""Scenario 2's cell coordinates: the table shows a ρ / ρ_plan / f column only where some point leaves them."""


def null_se(n: int, paper_se: float, paper_n: int) -> float:
    """The standard error of a mean of n episodes if they came from the paper's distribution:
    the paper's per-episode standard deviation (paper_se * sqrt(paper_n)) over sqrt(n)."""
    return paper_se * math.sqrt(paper_n / n) if n > 0 else math.inf


BOOTSTRAP_Z = NormalDist().inv_cdf((1.0 + BOOTSTRAP_LEVEL) / 2.0)
"""The normal quantile of the bootstrap interval's level: its half-width on one side over this is that side's SE."""


def bootstrap_side_se(value: float, lo: float, hi: float, paper: float) -> float:
    """The bootstrap's standard error on the paper's side of `value`: (hi - value) / BOOTSTRAP_Z when the paper is
    above, (value - lo) / BOOTSTRAP_Z when below (the upper side when they are equal)."""
    return ((hi - value) if paper >= value else (value - lo)) / BOOTSTRAP_Z


def z_score(value: float, se: float | None, paper: float, paper_se: float) -> float:
    """(value - paper) / combined standard error; ±inf when both errors are 0 and the values differ."""
    combined = math.sqrt((se or 0.0) ** 2 + paper_se**2)
    diff = value - paper
    if combined > 0.0:
        return diff / combined
    return 0.0 if diff == 0.0 else math.copysign(math.inf, diff)


@dataclass(frozen=True)
class FidelityRow:
    """One point and metric: this project's value and the reference's (``paper``: the published value, whichever
    the source), both standard errors, this project's bootstrap interval where the metric has one (``boot_lo`` …
    ``boot_hi``), the error z used (``se_used``), z and the verdict."""

    planner: str
    lam: float
    rho: float
    plan_rho: float
    expansion: float
    terminate_unsafe: bool
    metric: str
    n: int
    value: float | None
    se: float | None
    boot_lo: float | None
    boot_hi: float | None
    se_used: float | None
    paper: float
    paper_se: float
    paper_n: int | None
    z: float | None
    passed: bool

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if d["z"] is not None and not math.isfinite(d["z"]):
            d["z"] = None if math.isnan(d["z"]) else (1e308 if d["z"] > 0 else -1e308)
        return d


def null_se_of(point: ReferencePoint, n: int) -> float:
    """The spread z uses where this project's sample of n episodes shows no variation: the reference's
    per-episode spread at n (null_se) when it gives its n; else, for a fraction, the binomial SE of the reference's
    value at n; else (a mean without n) nothing beyond the reference's own standard error (0)."""
    if point.n is not None:
        return null_se(n, point.se, point.n)
    if METRICS[point.metric].fraction:
        return fraction_se(point.value * n, n) or 0.0
    return 0.0


def compare_point(cell: CellStats | None, point: ReferencePoint) -> FidelityRow:
    """This project's cell against one reference point.

    A cell without episodes (or not measured at all: None) has value None and fails.  A metric with a bootstrap
    interval uses the larger of its side towards the paper (bootstrap_side_se, where the cell has one; else the
    standard error) and the reference's spread at n (``null_se_of``; see the module's docstring).  Where the sample
    shows no variation at all (every episode successful, or no hard brake in any episode) its error of 0 says
    nothing about the spread; z then uses ``null_se_of`` too.  The error z used is ``se_used``.
    """
    n = cell.n if cell is not None else 0
    value, se = metric_value(cell, point.metric) if cell is not None else (None, None)
    heavy = METRICS[point.metric].interval is not None
    lo, hi = (metric_interval(cell, point.metric) if cell is not None else None) or (None, None)
    spread = se
    if value is not None and lo is not None and hi is not None:
        spread = bootstrap_side_se(value, lo, hi, point.value)
    if heavy and spread is not None and n > 1:
        spread = max(spread, null_se_of(point, n))
    se_used = spread if spread else (null_se_of(point, n) if n > 1 else None)
    z = None if value is None or se_used is None else z_score(value, se_used, point.value, point.se)
    return FidelityRow(
        point.planner,
        point.lam,
        point.rho,
        point.plan_rho,
        point.expansion,
        point.terminate_unsafe,
        point.metric,
        n,
        value,
        se,
        lo,
        hi,
        se_used,
        point.value,
        point.se,
        point.n,
        z,
        z is not None and abs(z) <= Z_PASS,
    )


def compare(cells: Iterable[CellStats], reference: Reference) -> list[FidelityRow]:
    """One row per reference point, in the reference's order, each against the cell of its (planner, λ, ρ, ρ_plan,
    f) among `cells` (a point whose cell is not among them fails, unmeasured)."""
    by_key = {c.key(): c for c in cells}
    return [compare_point(by_key.get(p.cell_key()), p) for p in reference.points]


def _off_scenario2(r: FidelityRow) -> str:
    """ " ρ=… ρ_plan=… f=…" for a row off Scenario 2's cell, else ""."""
    if r.rho == SCENARIO2_CELL["rho"] and r.plan_rho == r.rho and r.expansion == SCENARIO2_CELL["expansion"]:
        return ""
    return f" ρ={r.rho:g} ρ_plan={r.plan_rho:g} f={r.expansion:g}"


def verdict(rows: list[FidelityRow]) -> dict[str, Any]:
    """Overall verdict: passed iff every row passed; the counts and the failing points."""
    failed = [r for r in rows if not r.passed]
    return {
        "passed": bool(rows) and not failed,
        "n_points": len(rows),
        "n_failed": len(failed),
        "failing": [f"{r.planner} λ={r.lam:g}{_off_scenario2(r)} {r.metric}" for r in failed],
    }


def _cell_columns(rows: list[FidelityRow]) -> list[tuple[str, str]]:
    """(header, FidelityRow field) of the ρ, ρ_plan and f columns some row needs (off Scenario 2's cell)."""
    out = []
    if any(r.rho != SCENARIO2_CELL["rho"] for r in rows):
        out.append(("ρ", "rho"))
    if any(r.plan_rho != r.rho for r in rows):
        out.append(("ρ_plan", "plan_rho"))
    if any(r.expansion != SCENARIO2_CELL["expansion"] for r in rows):
        out.append(("f", "expansion"))
    return out


def format_table(rows: list[FidelityRow]) -> str:
    """A fixed-width table, one line per point and metric (the bootstrap interval where the metric has one; z uses
    it), failing lines marked."""
    extra = _cell_columns(rows)
    boot_head = f"bootstrap {BOOTSTRAP_LEVEL:.0%}"
    head = (
        f"{'planner':<15} {'λ':>4} {''.join(f'{h:>7}' for h, _ in extra)}{' ' if extra else ''}{'metric':<8} "
        f"{'n':>5} {'ours':>7} {'± se':>6} {boot_head:>15} {'paper':>7} {'± se':>6} {'z':>6}  verdict"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        cols = "".join(f"{getattr(r, f):>7g}" for _, f in extra) + (" " if extra else "")
        val = "—" if r.value is None else f"{r.value:.3f}"
        se = "—" if r.se is None else f"{r.se:.3f}"
        z = "—" if r.z is None else f"{r.z:+.1f}"
        boot = "" if r.boot_lo is None or r.boot_hi is None else f"{r.boot_lo:.3f} … {r.boot_hi:.3f}"
        lines.append(
            f"{r.planner:<15} {r.lam:>4g} {cols}{METRICS[r.metric].label:<8} {r.n:>5} {val:>7} {se:>6} {boot:>15} "
            f"{r.paper:>7.3f} {r.paper_se:>6.3f} {z:>6}  {'pass' if r.passed else 'FAIL'}"
        )
    return "\n".join(lines)
