"""Reports: for one or more stored jobs, the plots (SVG + PNG), cells.csv / cells.json and a Markdown summary."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lanechange.core.planners.registry import PLANNERS, Search
from lanechange.jobs.aggregate import BOOTSTRAP_LEVEL, CellStats, aggregate_job, rate_histograms, write_cells
from lanechange.jobs.labels import planner_label
from lanechange.jobs.provenance import code_label
from lanechange.jobs.store import Store


def _pm(v: float | None, e: float | None, digits: int = 3) -> str:
    if v is None:
        return "–"
    return f"{v:.{digits}f}" if e is None else f"{v:.{digits}f} ± {e:.{digits}f}"


def _interval(lo: float | None, hi: float | None, digits: int = 3) -> str:
    return "–" if lo is None or hi is None else f"{lo:.{digits}f} … {hi:.{digits}f}"


def summary_table(cells: Sequence[CellStats]) -> str:
    """A Markdown table of cells: success, unsafe, hard brakes/km (the per-episode mean, ± s.e., and its bootstrap
    interval), the ratio of totals and safe-and-successful (± Hoeffding)."""
    lines = [
        "| planner | λ | ρ_sim | ρ_plan | f | n | success | unsafe | hard brakes/km (per-episode mean) "
        f"| bootstrap {BOOTSTRAP_LEVEL:.0%} | hard brakes/km (ratio of totals) | safe & successful | errors |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        lines.append(
            f"| {planner_label(c.planner)} | {c.lam:g} | {c.rho_sim:g} | {c.rho_plan:g} | {c.expansion:g} | {c.n} | "
            f"{_pm(c.success_fraction, c.success_fraction_se)} | {_pm(c.unsafe_fraction, c.unsafe_fraction_se)} | "
            f"{_pm(c.hard_brakes_per_km, c.hard_brakes_per_km_se)} | "
            f"{_interval(c.hard_brakes_per_km_boot_lo, c.hard_brakes_per_km_boot_hi)} | "
            f"{_pm(c.hard_brakes_per_km_total, c.hard_brakes_per_km_total_se)} | "
            f"{_pm(c.safe_success_fraction, c.hoeffding_68)} | {c.errors} |"
        )
    return "\n".join(lines)


def _budget(spec: dict[str, Any]) -> str:
    """ ", 1000 iterations, depth 40" when a planner of the job searches; "" for a job of Gymnasium policies (their
    cells carry a policy name and no search budget: jobs.policy) or of the heuristic alone."""
    if not any(p in PLANNERS and PLANNERS[p].search is not Search.NONE for p in spec.get("planners", ())):
        return ""
    return f", {spec['iterations']} iterations, depth {spec['depth']}"


def write_report(store: Store, job_ids: Sequence[int], out_dir: str | Path) -> dict[str, Any]:
    """Write plots, cells.csv, cells.json and summary.md for the jobs into out_dir; returns what was written.

    The figures need matplotlib, the ``plots`` extra (lanechange.extras.MissingExtra naming it otherwise)."""
    from lanechange.extras import require

    require("plots", "the report's figures")
    from lanechange.jobs.plots import brake_histogram_figures, figures_for_job, save_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = []
    for job_id in job_ids:
        job = store.get_job(job_id)
        if job is None:
            raise KeyError(f"no job {job_id}")
        jobs.append(job)
    per_job = {job["id"]: aggregate_job(store, job["id"]) for job in jobs}
    all_cells = [c for cells in per_job.values() for c in cells]
    csv_path, json_path = write_cells(all_cells, out)
    used: set[str] = set()
    md = ["# Experiment report", ""]
    figures: list[dict[str, Any]] = []
    for job in jobs:
        cells = per_job[job["id"]]
        others = [c for c in all_cells if c.job_id != job["id"]] + cells
        spec = job["spec"]
        md += [
            f"## Job {job['id']}: {job['study']}",
            "",
            f"Status **{job['status']}**, {job['episodes_done']} of {job['total']} episodes stored"
            + (f", {job['episodes_failed']} raised" if job["episodes_failed"] else "")
            + f"; {spec['episodes']} episodes per cell, seeds {spec['seed']}…{spec['seed'] + spec['episodes'] - 1}"
            + _budget(spec)
            + f"; code: {code_label(job)}.",
            "",
            summary_table(cells),
            "",
        ]
        histograms = brake_histogram_figures(rate_histograms(store, job["id"]))
        for fs in [*figures_for_job(cells, others), *histograms]:
            stem = fs.stem if fs.stem not in used else f"job{job['id']}_{fs.stem}"  # two jobs, same figure
            used.add(stem)
            paths = save_figure(fs.figure, out, stem)
            figures.append({"job_id": job["id"], "stem": stem, "title": fs.title, "paths": [str(p) for p in paths]})
            md += [f"### {fs.title}", "", f"![{fs.title}]({stem}.png)", ""]
    md += [
        "Success, unsafe and hard brakes per km are given ± one standard error; safe & successful ± the 68 % "
        "Hoeffding radius sqrt(ln(2/0.32)/(2n)). Hard brakes per km is the paper's: the mean over a cell's "
        "episodes of each episode's 1000 × hard brakes / distance (m) (0 for an episode that drove no distance); "
        f"beside it its {BOOTSTRAP_LEVEL:.0%} bootstrap interval (a seeded percentile bootstrap over the cell's "
        "episodes: the rate is heavy-tailed, so the interval is lopsided where few episodes braked, and the "
        "histograms show that tail), and the ratio of totals (all hard brakes / all km driven, ± its delta-method "
        "standard error; hard_brakes_per_km_total in cells.csv).",
        "",
    ]
    md_path = out / "summary.md"
    md_path.write_text("\n".join(md))
    return {"summary": str(md_path), "csv": str(csv_path), "json": str(json_path), "figures": figures}
