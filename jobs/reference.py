"""Reference points: published numbers that `lanechange fidelity --reference FILE` checks a run against (issue 22
item 4), the file format, its validation, and the job specs that measure them.

A reference file is JSON or CSV (by its suffix), one row per point.  A point is a study cell and a metric:

- ``planner`` (required): a planner name (``lanechange.core.planners.PLANNER_NAMES``);
- ``lam`` (required): λ (0: the λ = 0 studies, whose episodes also end on brake / speed, SPEC §5);
- ``rho`` (required): the world's ρ;
- ``plan_rho``: the ρ the planner assumes (default ``rho``);
- ``expansion``: the world's domain expansion factor f (default 1; the planners always plan with 1);
- ``terminate_unsafe``: whether episodes end on brake / speed.  This project does so exactly when λ = 0, so it may
  be left out, and a value that disagrees with λ is refused;
- ``metric`` (required): one of ``jobs.aggregate.METRICS``: success, safe_success, hard_brakes_per_km, unsafe,
  lane_reached;
- ``value`` (required): the published value (a fraction in [0, 1], or hard brakes per km >= 0);
- ``se`` and / or ``n``: the value's standard error, the episodes behind it.  A fraction without ``se`` takes the
  binomial ``sqrt(p (1 - p) / (n - 1))``; a mean (hard brakes per km) needs ``se``.  ``n`` also sets the spread z
  uses where a sample shows no variation (jobs.fidelity).

JSON is either a list of row objects or ``{"source": "...", "points": [...]}``; CSV has a header row of these names
(an empty cell is a field left out).  A bad file is refused with one line naming the row (1-based: the N-th point,
in a CSV the N-th line after the header) and the field.  The paper's Scenario 2 figure data is such a file,
package data ``jobs/reference_scenario2.json`` (``--points scenario2``; ``quick`` is its λ ∈ {1, 4} rows).

The points are measured by one job per (λ, ρ, ρ_plan, f) holding every planner the file names there (in the planner
table's order), so two files that share cells share their jobs, and ``quick`` is part of ``scenario2``; a planner
given more (or fewer) episodes (``episodes_for``) gets its own job per (λ, ρ, ρ_plan, f) besides it (job_specs).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from lanechange.core.bounds import ConfigError, check_planner, check_value, short_repr
from lanechange.jobs.aggregate import METRICS, fraction_se
from lanechange.jobs.spec import JobSpec, parse_spec

FIELDS: tuple[str, ...] = (
    "planner",
    "lam",
    "rho",
    "plan_rho",
    "expansion",
    "terminate_unsafe",
    "metric",
    "value",
    "se",
    "n",
)
REQUIRED: tuple[str, ...] = ("planner", "lam", "rho", "metric", "value")

PACKAGED = "reference_scenario2.json"
"""The paper's Scenario 2 (ρ = 1) figure data in the reference format (5000 episodes a point)."""
POINT_SETS: dict[str, tuple[float, ...] | None] = {"scenario2": None, "quick": (1.0, 4.0)}
"""Named subsets of the packaged file: the λ values they keep (None: every row)."""

_TRUE = ("true", "1", "yes")
_FALSE = ("false", "0", "no")


class ReferenceError(ValueError):
    """A reference file that cannot be used; the message is one line naming the row and the field."""


@dataclass(frozen=True)
class ReferencePoint:
    """One published value of one cell and metric, with its standard error (given, or binomial from n)."""

    row: int
    planner: str
    lam: float
    rho: float
    plan_rho: float
    expansion: float
    terminate_unsafe: bool
    metric: str
    value: float
    se: float
    n: int | None

    def cell_key(self) -> tuple[str, float, float, float, float]:
        """(planner, λ, ρ_sim, ρ_plan, f): CellStats.key() of the cell that measures it."""
        return (self.planner, self.lam, self.rho, self.plan_rho, self.expansion)

    def job_key(self) -> tuple[float, float, float, float]:
        """(λ, ρ_sim, ρ_plan, f): the job that measures it."""
        return (self.lam, self.rho, self.plan_rho, self.expansion)


@dataclass(frozen=True)
class Reference:
    """A parsed reference file: where it came from and its points in file order."""

    name: str
    source: str
    points: tuple[ReferencePoint, ...]


def _fail(row: int, field: str, message: str) -> ReferenceError:
    return ReferenceError(f"row {row}, {field}: {message}")


def _number(row: int, field: str, raw: Any) -> float:
    if isinstance(raw, str):
        try:
            raw = float(raw)
        except ValueError:
            raise _fail(row, field, f"must be a number, got {short_repr(raw)}") from None
    if isinstance(raw, bool) or not isinstance(raw, int | float) or not math.isfinite(raw):
        raise _fail(row, field, f"must be a finite number, got {short_repr(raw)}")
    return float(raw)


def _bounded(row: int, field: str, raw: Any) -> float:
    """A cell coordinate checked by the episode field's bounds (core.bounds)."""
    value = _number(row, field, raw)
    try:
        return float(check_value(field, value))
    except ConfigError as exc:
        raise _fail(row, field, exc.message) from None


def _flag(row: int, field: str, raw: Any) -> bool:
    if isinstance(raw, bool):
        return raw
    if isinstance(raw, str) and raw.strip().lower() in (*_TRUE, *_FALSE):
        return raw.strip().lower() in _TRUE
    raise _fail(row, field, f"must be true or false, got {short_repr(raw)}")


def _count(row: int, field: str, raw: Any) -> int:
    value = _number(row, field, raw)
    if not value.is_integer() or value < 1:
        raise _fail(row, field, f"must be a whole number >= 1, got {short_repr(raw)}")
    return int(value)


def parse_point(row: int, data: Mapping[str, Any]) -> ReferencePoint:
    """One row (1-based `row`, for the messages) as a ReferencePoint; ReferenceError naming the row and field."""
    if not isinstance(data, Mapping):
        raise _fail(row, "row", f"must be an object of {', '.join(REQUIRED)}, ..., got {short_repr(data)}")
    present = {k: v for k, v in data.items() if v is not None and v != ""}
    unknown = [k for k in present if k not in FIELDS]
    if unknown:
        raise _fail(row, str(unknown[0]), f"unknown field; the fields are {', '.join(FIELDS)}")
    for field in REQUIRED:
        if field not in present:
            raise _fail(row, field, "missing")
    planner = present["planner"]
    if not isinstance(planner, str):
        raise _fail(row, "planner", f"must be a planner name, got {short_repr(planner)}")
    try:
        check_planner(planner)
    except ConfigError as exc:
        raise _fail(row, "planner", exc.message) from None
    lam = _bounded(row, "lam", present["lam"])
    rho = _bounded(row, "rho", present["rho"])
    plan_rho = _bounded(row, "plan_rho", present["plan_rho"]) if "plan_rho" in present else rho
    expansion = _bounded(row, "expansion", present["expansion"]) if "expansion" in present else 1.0
    terminate = lam == 0.0
    if "terminate_unsafe" in present and _flag(row, "terminate_unsafe", present["terminate_unsafe"]) != terminate:
        raise _fail(
            row,
            "terminate_unsafe",
            f"{'true' if not terminate else 'false'} is not measured here: episodes end on brake / speed exactly "
            "when λ = 0 (SPEC §5)",
        )
    metric = present["metric"]
    if metric not in METRICS:
        raise _fail(row, "metric", f"unknown metric {short_repr(metric)}; choose from {', '.join(METRICS)}")
    fraction = METRICS[metric].fraction
    value = _number(row, "value", present["value"])
    if value < 0.0 or (fraction and value > 1.0):
        raise _fail(row, "value", f"must be in {'[0, 1]' if fraction else '[0, inf)'} for {metric}, got {value:g}")
    n = _count(row, "n", present["n"]) if "n" in present else None
    if "se" in present:
        se = _number(row, "se", present["se"])
        if se < 0.0:
            raise _fail(row, "se", f"must be >= 0, got {se:g}")
    elif not fraction:
        raise _fail(row, "se", f"missing: {metric} is a mean, its standard error does not follow from n")
    elif n is None or n < 2:
        raise _fail(row, "se", "missing: give the value's standard error, or n >= 2 episodes")
    else:
        se = fraction_se(value * n, n) or 0.0
    return ReferencePoint(row, planner, lam, rho, plan_rho, expansion, terminate, metric, value, se, n)


def parse_reference(rows: Sequence[Mapping[str, Any]], *, name: str, source: str = "") -> Reference:
    """Validate every row; a cell and metric given twice is refused (naming both rows)."""
    if not rows:
        raise ReferenceError(f"{name}: no points")
    points = []
    seen: dict[tuple[Any, ...], int] = {}
    for i, data in enumerate(rows, start=1):
        try:
            p = parse_point(i, data)
        except ReferenceError as exc:
            raise ReferenceError(f"{name}: {exc}") from None
        key = (*p.cell_key(), p.metric)
        if key in seen:
            raise ReferenceError(
                f"{name}: {_fail(i, 'metric', f'{p.metric} of this cell is already given by row {seen[key]}')}"
            )
        seen[key] = i
        points.append(p)
    return Reference(name, source, tuple(points))


def _json_rows(text: str, name: str) -> tuple[list[Any], str]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ReferenceError(f"{name}: not JSON ({exc.msg}, line {exc.lineno})") from None
    if isinstance(data, dict):
        unknown = [k for k in data if k not in ("source", "points")]
        if unknown or not isinstance(data.get("points"), list):
            raise ReferenceError(f"{name}: a JSON reference is a list of points or {{'source': ..., 'points': [...]}}")
        return data["points"], str(data.get("source", ""))
    if not isinstance(data, list):
        raise ReferenceError(f"{name}: a JSON reference is a list of points or {{'source': ..., 'points': [...]}}")
    return data, ""


def _csv_rows(text: str, name: str) -> list[dict[str, Any]]:
    reader = csv.DictReader(io.StringIO(text))
    header = reader.fieldnames or []
    unknown = [h for h in header if h not in FIELDS]
    if unknown:
        raise ReferenceError(f"{name}: header, {unknown[0]!r}: unknown column; the columns are {', '.join(FIELDS)}")
    rows = []
    for i, rec in enumerate(reader, start=1):
        if None in rec:
            raise ReferenceError(
                f"{name}: {_fail(i, 'row', f'has more cells than the header has columns ({len(header)})')}"
            )
        rows.append({k: v.strip() for k, v in rec.items() if v is not None})
    return rows


def read_reference(path: str | Path) -> Reference:
    """Read and validate a reference file (``.json`` or ``.csv``); ReferenceError (one line) when it is bad."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".json", ".csv"):
        raise ReferenceError(f"{p}: a reference file is .json or .csv, got {short_repr(p.suffix or p.name)}")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ReferenceError(f"{p}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    if suffix == ".json":
        rows, source = _json_rows(text, str(p))
        return parse_reference(rows, name=str(p), source=source)
    return parse_reference(_csv_rows(text, str(p)), name=str(p))


@cache
def packaged_reference() -> Reference:
    """The packaged Scenario 2 reference (package data PACKAGED)."""
    text = resources.files("lanechange.jobs").joinpath(PACKAGED).read_text()
    rows, source = _json_rows(text, PACKAGED)
    return parse_reference(rows, name=PACKAGED, source=source)


def point_set(name: str) -> Reference:
    """A named subset of the packaged reference (POINT_SETS); ValueError for an unknown name."""
    if name not in POINT_SETS:
        raise ValueError(f"unknown point set {name!r}; choose from {', '.join(POINT_SETS)}")
    ref = packaged_reference()
    lams = POINT_SETS[name]
    points = ref.points if lams is None else tuple(p for p in ref.points if p.lam in lams)
    return Reference(name, ref.source, points)


def job_specs(
    ref: Reference,
    *,
    episodes: int,
    iterations: int,
    depth: int,
    seed: int,
    unvisited: str | None = None,
    episodes_for: Mapping[str, int] | None = None,
) -> list[JobSpec]:
    """The jobs that measure a reference: per (λ, ρ, ρ_plan, f), in order of first appearance, one job of `episodes`
    episodes holding the planners the file names there in the planner table's order, searching with the `unvisited`
    rule (None: the spec's default; raises pydantic.ValidationError like parse_spec).

    `episodes_for` (planner -> N, `lanechange fidelity --episodes-for`) gives a planner its own job of N episodes
    per (λ, ρ, ρ_plan, f), shared by the planners given the same N.  The job of `episodes` stays as it is without
    `episodes_for`, so a store that already holds it is reused, unless every planner in it has its own N (then it is
    not made).  Episode k uses seed + k in every job, so the first episodes of a larger job are the smaller's."""
    from lanechange.core.planners import PLANNER_NAMES

    more = dict(episodes_for or {})
    groups: dict[tuple[float, float, float, float], list[str]] = {}
    for p in ref.points:
        planners = groups.setdefault(p.job_key(), [])
        if p.planner not in planners:
            planners.append(p.planner)
    specs = []
    for (lam, rho, plan_rho, f), planners in groups.items():
        by_n: dict[int, list[str]] = {}
        if any(more.get(p, episodes) == episodes for p in planners):
            by_n[episodes] = planners
        for p in planners:
            if more.get(p, episodes) != episodes:
                by_n.setdefault(more[p], []).append(p)
        for n, these in by_n.items():
            data: dict[str, Any] = {
                "study": "custom",
                "planners": sorted(these, key=PLANNER_NAMES.index),
                "lams": [lam],
                "rhos": [rho],
                "expansions": [f],
                "episodes": n,
                "seed": seed,
                "iterations": iterations,
                "depth": depth,
            }
            if plan_rho != rho:
                data["plan_rhos"] = [plan_rho]
            if unvisited is not None:
                data["unvisited"] = unvisited
            specs.append(parse_spec(data))
    return specs


def measures(spec: JobSpec, planner: str, *, episodes: int, episodes_for: Mapping[str, int] | None = None) -> bool:
    """Whether a job of job_specs is the one whose cell of `planner` the comparison reads (the job of the planner's
    own N where it has one, else the job of `episodes`)."""
    return planner in spec.planners and spec.episodes == (episodes_for or {}).get(planner, episodes)


def parse_episodes_for(values: Sequence[str], ref: Reference) -> dict[str, int]:
    """`--episodes-for PLANNER:N` values (each may list several, comma-separated) as planner -> N; ValueError (one
    line) for a bad form, a planner not among the reference's, a planner given twice, or N not a whole number >= 1."""
    named = list(dict.fromkeys(p.planner for p in ref.points))
    out: dict[str, int] = {}
    for value in values:
        for item in value.split(","):
            planner, sep, count = item.strip().partition(":")
            if not sep or not planner or not count:
                raise ValueError(f"{short_repr(item)}: expected PLANNER:N, e.g. naive-mdp:1500")
            if planner not in named:
                raise ValueError(
                    f"{short_repr(planner)} has no points in {ref.name}; its planners are {', '.join(named)}"
                )
            if planner in out:
                raise ValueError(f"{planner} is given twice")
            if not count.strip().isdecimal() or int(count) < 1:
                raise ValueError(f"{planner}: N must be a whole number >= 1, got {short_repr(count)}")
            out[planner] = int(count)
    return out


def curves(ref: Reference, x: str, y: str, rho: float) -> dict[str, list[tuple[float, float]]]:
    """Per planner, the (metric x, metric y) pairs of its points at world ρ = `rho` (ρ_plan = ρ, f = 1) in λ order,
    for the λ values that give both (the reference curves of jobs.plots)."""
    values: dict[tuple[str, float], dict[str, float]] = {}
    for p in ref.points:
        if p.rho == rho and p.plan_rho == rho and p.expansion == 1.0 and p.metric in (x, y):
            values.setdefault((p.planner, p.lam), {})[p.metric] = p.value
    out: dict[str, list[tuple[float, float]]] = {}
    for (planner, _lam), v in sorted(values.items(), key=lambda kv: kv[0][1]):
        if x in v and y in v:
            out.setdefault(planner, []).append((v[x], v[y]))
    return out
