"""Job plots rendered on request (jobs.plots figures), cached per job version; matplotlib runs under one lock."""

from __future__ import annotations

import io
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

_LOCK = threading.Lock()  # pyplot keeps global state: one rendering at a time
_CACHE: OrderedDict[tuple[int, float], dict[str, _Plot]] = OrderedDict()
_CACHE_JOBS = 16
MEDIA = {"svg": "image/svg+xml", "png": "image/png"}


@dataclass
class _Plot:
    """One figure of a job version and the bytes rendered from it so far."""

    title: str
    figure: Any
    rendered: dict[str, bytes] = field(default_factory=dict)


def _figures(store: Any, job: dict[str, Any]) -> dict[str, _Plot]:
    """The job's figures by stem (built once per job version); call with _LOCK held."""
    from lanechange.jobs.aggregate import aggregate_job
    from lanechange.jobs.plots import figures_for_job

    key = (int(job["id"]), float(job.get("updated_at") or 0.0))
    plots = _CACHE.get(key)
    if plots is not None:
        _CACHE.move_to_end(key)
        return plots
    for old in [k for k in _CACHE if k[0] == key[0]]:
        _close(_CACHE.pop(old))
    cells = aggregate_job(store, key[0])
    plots = {fs.stem: _Plot(fs.title, fs.figure) for fs in figures_for_job(cells, cells)}
    _CACHE[key] = plots
    while len(_CACHE) > _CACHE_JOBS:
        _close(_CACHE.popitem(last=False)[1])
    return plots


def _close(plots: dict[str, _Plot]) -> None:
    import matplotlib.pyplot as plt

    for p in plots.values():
        plt.close(p.figure)


def list_plots(store: Any, job: dict[str, Any]) -> list[tuple[str, str]]:
    """(name, title) of every plot the job's grid supports."""
    with _LOCK:
        return [(stem, p.title) for stem, p in _figures(store, job).items()]


def render_plot(store: Any, job: dict[str, Any], name: str, fmt: str) -> bytes | None:
    """The plot `name` as SVG or PNG bytes, or None when the job has no such plot."""
    with _LOCK:
        plot = _figures(store, job).get(name)
        if plot is None:
            return None
        if fmt not in plot.rendered:
            buf = io.BytesIO()
            plot.figure.savefig(buf, format=fmt, bbox_inches="tight", **({"dpi": 150} if fmt == "png" else {}))
            plot.rendered[fmt] = buf.getvalue()
        return plot.rendered[fmt]


def reference_curves() -> dict[str, Any]:
    """The paper's Scenario 2 curves (jobs.reference.packaged_reference) by planner name, with each planner's figure
    style, as schemas.PlotReferenceOut: the browser draws them as a toggle on its own plots (issue 21 item 2)."""
    from matplotlib.colors import to_hex

    from lanechange.core.planners.registry import PLANNER_LABELS
    from lanechange.jobs.plots import SCENARIOS, planner_label, planner_style
    from lanechange.jobs.reference import packaged_reference

    (rho,) = (r for r, title in SCENARIOS.items() if title.startswith("Scenario 2"))
    ref = packaged_reference()
    by_planner: dict[str, dict[float, dict[str, float]]] = {}
    counts = set()
    for p in ref.points:
        if p.rho != rho or p.metric not in ("success", "hard_brakes_per_km"):
            continue
        key = "success_fraction" if p.metric == "success" else "hard_brakes_per_km"
        point = by_planner.setdefault(p.planner, {}).setdefault(p.lam, {"lam": p.lam})
        point[key], point[f"{key}_se"] = p.value, p.se
        if p.n is not None:
            counts.add(p.n)
    series = [
        {
            "planner": name,
            "label": planner_label(name),
            "points": [points[lam] for lam in sorted(points)],
        }
        for name, points in by_planner.items()
    ]
    styles = {}
    for name in PLANNER_LABELS:
        st = planner_style(name)
        styles[name] = {"label": planner_label(name), "color": to_hex(st["color"]), "marker": st["marker"]}
    return {
        "source": ref.source,
        "rho": rho,
        "episodes_per_point": max(counts),
        "series": series,
        "styles": styles,
    }
