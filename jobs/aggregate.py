"""Per-cell aggregates (SPEC §8) with standard errors and the 68 % Hoeffding radius; CSV and JSON export.

For n episodes of a cell:

- a fraction p = k / n (success, unsafe, safe-and-successful) has standard error ``sqrt(p (1 - p) / (n - 1))``
  (the sample standard deviation, ddof = 1, over sqrt(n));
- hard brakes per km (``hard_brakes_per_km``) is the paper's: the mean over the cell's episodes of each episode's
  rate r_i = 1000 b_i / d_i (b_i hard brakes, d_i metres driven; the original pipeline's ``mean(nb_brakes ./
  distance)``), with the standard error of that mean, ``std(r, ddof=1) / sqrt(n)``.  An episode with d_i <= 0
  contributes the rate 0;
- the ratio of totals R = Σ b_i / Σ km driven is kept as ``hard_brakes_per_km_total``, with the delta-method
  standard error ``sqrt(Σ (b_i - R d_i)² / (n (n - 1))) / mean(d)`` (d_i in km);
- the per-episode rate is heavy-tailed (most episodes brake never, one brake in a short episode adds several per
  km), so a cell's hard brakes per km also carries a seeded bootstrap over its episodes (``bootstrap_mean``):
  ``hard_brakes_per_km_boot_se`` (the standard deviation of BOOTSTRAP_RESAMPLES resampled means) and the
  BOOTSTRAP_LEVEL percentile interval ``hard_brakes_per_km_boot_lo`` … ``_hi``.  A sample with few brakes
  understates its own spread under the normal SE; the percentile interval is skewed towards the tail it lacks
  (issue 32; the fidelity verdict for this metric uses it, jobs.fidelity);
- the 68 % Hoeffding radius of a mean of [0, 1] variables is ``sqrt(ln(2 / 0.32) / (2 n))``.

Standard errors and intervals are None below two episodes; everything is None for an empty cell.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from lanechange.jobs.provenance import code_fields
from lanechange.jobs.store import Store

HOEFFDING_DELTA = 0.32  # 1 - 0.68

BOOTSTRAP_RESAMPLES = 4000
"""Resampled means per bootstrap: each tail of the 95 % interval then rests on 100 of them."""
BOOTSTRAP_LEVEL = 0.95
"""The central coverage of the reported bootstrap interval."""
BOOTSTRAP_SEED = 32
"""Every cell's bootstrap draws from np.random.default_rng(BOOTSTRAP_SEED): the same episodes give the same interval
(in any order of cells, on any machine)."""
BOOTSTRAP_CHUNK = 1 << 21
"""Most resampled values drawn at once (bounds the bootstrap's memory for large cells)."""
HISTOGRAM_BINS = 12
"""Bins of a cell's histogram of per-episode hard brakes per km (over its episodes that braked)."""


def hoeffding_radius(n: int, delta: float = HOEFFDING_DELTA) -> float | None:
    """sqrt(ln(2/δ) / (2n)): the (1 - δ) Hoeffding half-width for a mean of n [0, 1] variables."""
    return math.sqrt(math.log(2.0 / delta) / (2.0 * n)) if n > 0 else None


def fraction_se(k: float, n: int) -> float | None:
    """Standard error of a fraction k/n: sqrt(p(1-p)/(n-1))."""
    if n < 2:
        return None
    p = k / n
    return math.sqrt(max(p * (1.0 - p), 0.0) / (n - 1))


def mean_se(n: int, s: float, ss: float) -> float | None:
    """Standard error of a mean from n, Σx and Σx²: sqrt(var / n) with the sample variance (ddof = 1)
    ``(Σx² - (Σx)² / n) / (n - 1)``, clamped at 0 against rounding; None below two values."""
    if n < 2:
        return None
    var = max((ss - s * s / n) / (n - 1), 0.0)
    return math.sqrt(var / n)


def episode_rate(hard_brakes: float, distance: float) -> float:
    """One episode's hard brakes per km, 1000 * hard_brakes / distance (distance in metres); 0 when distance <= 0."""
    return 1000.0 * hard_brakes / distance if distance > 0 else 0.0


@dataclass(frozen=True)
class Bootstrap:
    """A bootstrap of a sample mean: the standard deviation of the resampled means and their percentile interval."""

    se: float
    lo: float
    hi: float


def bootstrap_mean(
    values: Sequence[float] | np.ndarray,
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    level: float = BOOTSTRAP_LEVEL,
    seed: int = BOOTSTRAP_SEED,
) -> Bootstrap | None:
    """The nonparametric bootstrap of the mean of `values` (resampling the episodes with replacement), seeded.

    Drawn exactly as n indices with replacement per resample, but only the nonzero values are touched: the number
    of the n draws landing on one of the k nonzero values is Binomial(n, k / n), and given that number they are
    uniform over those k.  A cell of hard brakes per km is mostly zeros, so this costs ~resamples * k draws instead of
    resamples * n.  None below two values; an all-zero sample gives (0, 0, 0)."""
    x = np.asarray(values, dtype=np.float64).ravel()
    n = x.size
    if n < 2:
        return None
    nonzero = x[x != 0.0]
    if nonzero.size == 0:
        return Bootstrap(0.0, 0.0, 0.0)
    rng = np.random.default_rng(seed)
    hits = rng.binomial(n, nonzero.size / n, size=resamples)
    sums = np.empty(resamples)
    start = 0
    while start < resamples:
        # As many resamples as fit in one draw of at most BOOTSTRAP_CHUNK values (at least one).
        stop = start + max(1, int(np.searchsorted(np.cumsum(hits[start:]), BOOTSTRAP_CHUNK, side="right")))
        counts = hits[start:stop]
        picks = nonzero[rng.integers(0, nonzero.size, size=int(counts.sum()))]
        owner = np.repeat(np.arange(counts.size), counts)
        sums[start:stop] = np.bincount(owner, weights=picks, minlength=counts.size)
        start = stop
    means = sums / n
    lo, hi = np.quantile(means, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return Bootstrap(float(means.std(ddof=1)), float(lo), float(hi))


def rate_histogram(rates: Sequence[float] | np.ndarray, bins: int = HISTOGRAM_BINS) -> dict[str, Any]:
    """A cell's distribution of per-episode hard brakes per km: n, how many episodes never braked (``zero``), and a
    histogram of the others' rates (``edges``, bins + 1 of them from 0 to the largest rate, and ``counts``), so a
    reader sees the tail that drives the mean (issue 32 item 4)."""
    x = np.asarray(rates, dtype=np.float64).ravel()
    nonzero = x[x != 0.0]
    if nonzero.size == 0:
        return {"n": int(x.size), "zero": int(x.size), "edges": [], "counts": []}
    counts, edges = np.histogram(nonzero, bins=bins, range=(0.0, float(nonzero.max())))
    return {
        "n": int(x.size),
        "zero": int(x.size - nonzero.size),
        "edges": [float(e) for e in edges],
        "counts": [int(c) for c in counts],
    }


def ratio_se(n: int, sx: float, sy: float, sxx: float, syy: float, sxy: float) -> float | None:
    """Delta-method standard error of R = Σx / Σy from the sums of x, y, x², y², xy."""
    if n < 2 or sy <= 0:
        return None
    r = sx / sy
    ss = max(sxx - 2.0 * r * sxy + r * r * syy, 0.0)
    return math.sqrt(ss / (n * (n - 1))) / (sy / n)


@dataclass
class CellStats:
    """Aggregates of one cell (planner, λ, ρ_sim, ρ_plan, f), with the code that ran its job (jobs.provenance).

    ``hard_brakes_per_km`` is the mean of the episodes' rates 1000 * hard_brakes / distance (an episode with
    distance <= 0 counts as 0), ``hard_brakes_per_km_se`` its standard error, ``hard_brakes_per_km_boot_se`` /
    ``_boot_lo`` / ``_boot_hi`` its bootstrap over the episodes (bootstrap_mean; None where the rates were not
    given); ``hard_brakes_per_km_total`` is the ratio of totals (all hard brakes / all km),
    ``hard_brakes_per_km_total_se`` its delta-method standard error.
    """

    job_id: int | None
    cell: int
    planner: str
    lam: float
    rho_sim: float
    rho_plan: float
    expansion: float
    terminate_unsafe: bool
    n: int
    errors: int
    success_fraction: float | None
    success_fraction_se: float | None
    unsafe_fraction: float | None
    unsafe_fraction_se: float | None
    hard_brakes_per_km: float | None
    hard_brakes_per_km_se: float | None
    hard_brakes_per_km_boot_se: float | None
    hard_brakes_per_km_boot_lo: float | None
    hard_brakes_per_km_boot_hi: float | None
    hard_brakes_per_km_total: float | None
    hard_brakes_per_km_total_se: float | None
    safe_success_fraction: float | None
    safe_success_fraction_se: float | None
    hoeffding_68: float | None
    hard_brakes: int
    km: float
    mean_steps: float | None
    mean_plan_ms: float | None
    max_plan_ms: float | None
    study: str = ""
    code_version: str = ""  # the code that ran the job (jobs.provenance; "" for records aggregated in memory)
    kernel_hash: str = ""

    def key(self) -> tuple[str, float, float, float, float]:
        """(planner, λ, ρ_sim, ρ_plan, f)."""
        return (self.planner, self.lam, self.rho_sim, self.rho_plan, self.expansion)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-ready)."""
        return asdict(self)


CELL_COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(CellStats))


@dataclass(frozen=True)
class Metric:
    """A per-cell metric by the name published tables (and `lanechange fidelity --reference`) use: the CellStats
    fields of its value and standard error, whether it is a fraction of episodes, its short table label, and the
    fields of its bootstrap interval where it has one (a heavy-tailed mean: hard brakes per km)."""

    name: str
    value: str
    se: str
    fraction: bool
    label: str
    meaning: str
    interval: tuple[str, str] | None = None


METRICS: dict[str, Metric] = {
    m.name: m
    for m in (
        Metric("success", "success_fraction", "success_fraction_se", True, "success", "fraction successful"),
        Metric(
            "safe_success",
            "safe_success_fraction",
            "safe_success_fraction_se",
            True,
            "safe+ok",
            "fraction successful without a safety violation",
        ),
        Metric(
            "hard_brakes_per_km",
            "hard_brakes_per_km",
            "hard_brakes_per_km_se",
            False,
            "brk/km",
            "hard brakes per km, the mean of per-episode rates",
            ("hard_brakes_per_km_boot_lo", "hard_brakes_per_km_boot_hi"),
        ),
        Metric("unsafe", "unsafe_fraction", "unsafe_fraction_se", True, "unsafe", "fraction with a safety violation"),
        # The record's success is exactly "the episode ended in the target lane" (terminal 'lane', SPEC §8), so the
        # λ = 0 studies' lane-reached fraction is the same aggregate under the name their figures use.
        Metric(
            "lane_reached",
            "success_fraction",
            "success_fraction_se",
            True,
            "lane",
            "fraction that reached the target lane",
        ),
    )
}
"""The one home of the metric names (issue 22 item 4)."""


def metric_value(cell: CellStats, metric: str) -> tuple[float | None, float | None]:
    """(value, standard error) of a METRICS entry in a cell."""
    m = METRICS[metric]
    return getattr(cell, m.value), getattr(cell, m.se)


def metric_interval(cell: CellStats, metric: str) -> tuple[float | None, float | None] | None:
    """(lo, hi) of a METRICS entry's bootstrap interval in a cell; None for a metric without one."""
    m = METRICS[metric]
    if m.interval is None:
        return None
    return getattr(cell, m.interval[0]), getattr(cell, m.interval[1])


def stats_from_sums(
    s: dict[str, Any],
    job_id: int | None = None,
    study: str = "",
    code: dict[str, str] | None = None,
    rates: np.ndarray | None = None,
) -> CellStats:
    """CellStats from the per-cell sums of Store.cell_sums() (n, success, unsafe, safe_success, hb, hb2, km, ...,
    hbr = Σ per-episode rate, hbr2 = Σ rate²) and, for the bootstrap, the cell's per-episode rates (None: no
    bootstrap fields)."""
    n = int(s["n"])
    boot = bootstrap_mean(rates) if rates is not None else None

    def frac(k: float) -> float | None:
        return k / n if n else None

    km = float(s["km"])
    return CellStats(
        job_id=job_id,
        cell=int(s["cell"]),
        planner=s["planner"],
        lam=float(s["lam"]),
        rho_sim=float(s["rho_sim"]),
        rho_plan=float(s["rho_plan"]),
        expansion=float(s["expansion"]),
        terminate_unsafe=bool(s["terminate_unsafe"]),
        n=n,
        errors=int(s.get("errors", 0) or 0),
        success_fraction=frac(s["success"]),
        success_fraction_se=fraction_se(s["success"], n),
        unsafe_fraction=frac(s["unsafe"]),
        unsafe_fraction_se=fraction_se(s["unsafe"], n),
        hard_brakes_per_km=(s["hbr"] / n) if n else None,
        hard_brakes_per_km_se=mean_se(n, s["hbr"], s["hbr2"]),
        hard_brakes_per_km_boot_se=boot.se if boot else None,
        hard_brakes_per_km_boot_lo=boot.lo if boot else None,
        hard_brakes_per_km_boot_hi=boot.hi if boot else None,
        hard_brakes_per_km_total=(s["hb"] / km) if km > 0 else None,
        hard_brakes_per_km_total_se=ratio_se(n, s["hb"], km, s["hb2"], s["km2"], s["hb_km"]),
        safe_success_fraction=frac(s["safe_success"]),
        safe_success_fraction_se=fraction_se(s["safe_success"], n),
        hoeffding_68=hoeffding_radius(n),
        hard_brakes=int(s["hb"]),
        km=km,
        mean_steps=(s["steps"] / n) if n else None,
        mean_plan_ms=(s["plan_ms_total"] / s["steps"]) if s.get("steps") else None,
        max_plan_ms=s.get("max_plan_ms"),
        study=study,
        **(code or {}),
    )


def _cell_of(rec: dict[str, Any]) -> tuple[str, float, float, float, float]:
    return (rec["planner"], float(rec["lam"]), float(rec["rho"]), float(rec["plan_rho"]), float(rec["expansion"]))


def aggregate_records(records: Iterable[dict[str, Any]], *, job_id: int | None = None) -> list[CellStats]:
    """Aggregate SPEC §8 episode records (in memory) into one CellStats per (planner, λ, ρ, ρ_plan, f)."""
    sums: dict[tuple[str, float, float, float, float], dict[str, Any]] = {}
    rates: dict[tuple[str, float, float, float, float], list[float]] = {}
    for rec in records:
        key = _cell_of(rec)
        s = sums.get(key)
        if s is None:
            s = sums[key] = {
                "cell": len(sums),
                "planner": key[0],
                "lam": key[1],
                "rho_sim": key[2],
                "rho_plan": key[3],
                "expansion": key[4],
                "terminate_unsafe": bool(rec.get("terminate_unsafe", key[1] == 0.0)),
                "n": 0,
                "success": 0,
                "unsafe": 0,
                "safe_success": 0,
                "hb": 0,
                "hb2": 0.0,
                "km": 0.0,
                "km2": 0.0,
                "hb_km": 0.0,
                "hbr": 0.0,
                "hbr2": 0.0,
                "steps": 0,
                "plan_ms_total": 0.0,
                "max_plan_ms": None,
                "errors": 0,
            }
        ok, bad = bool(rec["success"]), bool(rec["unsafe"])
        hb, dist = int(rec["hard_brakes"]), float(rec["distance"])
        km, rate = dist / 1000.0, episode_rate(hb, dist)
        s["n"] += 1
        s["success"] += ok
        s["unsafe"] += bad
        s["safe_success"] += ok and not bad
        s["hb"] += hb
        s["hb2"] += hb * hb
        s["km"] += km
        s["km2"] += km * km
        s["hb_km"] += hb * km
        s["hbr"] += rate
        s["hbr2"] += rate * rate
        rates.setdefault(key, []).append(rate)
        s["steps"] += int(rec["steps"])
        s["plan_ms_total"] += float(rec["mean_plan_ms"]) * int(rec["steps"])
        mx = float(rec["max_plan_ms"])
        s["max_plan_ms"] = mx if s["max_plan_ms"] is None else max(s["max_plan_ms"], mx)
    return [stats_from_sums(s, job_id, rates=np.asarray(rates[key])) for key, s in sums.items()]


def aggregate_job(store: Store, job_id: int) -> list[CellStats]:
    """Aggregates of every cell of a stored job (one SQL pass), in cell order."""
    job = store.get_job(job_id)
    study = job["study"] if job else ""
    code = code_fields(job) if job else None
    rates = store.cell_rates(job_id)
    return [
        stats_from_sums(s, job_id, study, code, rates.get(int(s["cell"]), np.zeros(0))) for s in store.cell_sums(job_id)
    ]


def rate_histograms(store: Store, job_id: int) -> list[dict[str, Any]]:
    """Per cell of a stored job (in cell order): its coordinates (Store.cells) and rate_histogram of its episodes."""
    rates = store.cell_rates(job_id)
    return [c | rate_histogram(rates.get(c["cell"], np.zeros(0))) for c in store.cells(job_id)]


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def cells_to_json(cells: Sequence[CellStats]) -> str:
    """JSON array of the cells' dicts (NaN/inf as null)."""
    return json.dumps([{k: _clean(v) for k, v in c.to_dict().items()} for c in cells], indent=1)


def cells_to_csv(cells: Sequence[CellStats]) -> str:
    """CSV with a header row of CELL_COLUMNS; None as an empty field."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(CELL_COLUMNS), lineterminator="\n")
    w.writeheader()
    for c in cells:
        w.writerow({k: ("" if v is None else v) for k, v in c.to_dict().items()})
    return buf.getvalue()


def write_cells(cells: Sequence[CellStats], out_dir: str | Path, stem: str = "cells") -> tuple[Path, Path]:
    """Write `stem`.csv and `stem`.json into out_dir; returns both paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = out / f"{stem}.csv", out / f"{stem}.json"
    csv_path.write_text(cells_to_csv(cells))
    json_path.write_text(cells_to_json(cells))
    return csv_path, json_path


SUMMARY_KEYS = (
    "planner",
    "lam",
    "rho_sim",
    "rho_plan",
    "expansion",
    "n",
    "success_fraction",
    "success_fraction_se",
    "unsafe_fraction",
    "unsafe_fraction_se",
    "hard_brakes_per_km",
    "hard_brakes_per_km_se",
    "hard_brakes_per_km_boot_lo",
    "hard_brakes_per_km_boot_hi",
    "hard_brakes_per_km_total",
    "hard_brakes_per_km_total_se",
    "safe_success_fraction",
    "safe_success_fraction_se",
)
"""The keys of each cell in `lanechange sweep --json`."""


def cell_summary(c: CellStats) -> dict[str, Any]:
    """The SUMMARY_KEYS subset of a cell (plus errors and the Hoeffding radius)."""
    d = {k: _clean(getattr(c, k)) for k in SUMMARY_KEYS}
    d["hoeffding_68"] = c.hoeffding_68
    d["errors"] = c.errors
    return d
