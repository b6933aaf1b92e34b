"""Figures laid out like the paper's (matplotlib, Agg): Pareto fronts, the correlation curve, both robustness studies.

Every planner curve is one errorbar line whose gid is ``curve-<planner>`` (robustness: ``curve-<planner>-plan<ρ>``);
reference curves from the paper use ``reference-<planner>``, so tests and tools can count them in the figure or SVG.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
from matplotlib.figure import Figure

from lanechange.jobs.aggregate import CellStats
from lanechange.jobs.labels import planner_label  # noqa: F401  (re-exported: the views and the report take it here)
from lanechange.jobs.palette import palette, planner_color, planner_marks
from lanechange.jobs.reference import curves, packaged_reference

# Figures are built with the object-oriented API (no pyplot state), so threads may build them concurrently;
# they are drawn by whatever backend savefig picks (Agg for PNG, the SVG backend for SVG).

SCENARIOS = {
    0.0: "Scenario 1: Uncorrelated",
    1.0: "Scenario 2: Fully Correlated",
    0.75: "Scenario 3: Partially Correlated",
}
SAFE_SUCCESS = "Fraction safe and successful"
DEGENERATE_SPAN = 1.0  # a fraction's or a per-km rate's whole unit
STAR_MARKER_SIZE = 9  # a star reads as large as the round markers only when drawn bigger
PAPER_MARKER_SIZE = 4  # the paper's curves: smaller hollow marks under ours


def planner_style(name: str) -> dict[str, Any]:
    """Colour (the palette's tone for figures on white, jobs.palette), marker and line style of a planner's curve."""
    marker, linestyle = planner_marks(name)
    style: dict[str, Any] = {"color": planner_color(name, "light"), "marker": marker, "linestyle": linestyle}
    if marker == "*":
        style["markersize"] = STAR_MARKER_SIZE
    return style


def paper_style(name: str) -> dict[str, Any]:
    """The paper's own curve of planner `name`: its planner's hue in the palette's ``paper`` line style with hollow
    markers, so the legend tells it from ours (issue 29 item 2)."""
    st = planner_style(name)
    paper = palette()["paper"]
    st.update(linestyle=paper["linestyle"], markerfacecolor=paper["marker_fill"], alpha=paper["alpha"])
    return st


def scenario_title(rho: float) -> str:
    """'Scenario 2: Fully Correlated (ρ = 1)' for the paper's scenarios, else 'ρ = r'."""
    name = SCENARIOS.get(round(rho, 6))
    return f"{name} (ρ = {rho:g})" if name else f"ρ = {rho:g}"


def _axes(width: float, height: float) -> tuple[Figure, Any]:
    fig = Figure(figsize=(width, height))
    return fig, fig.subplots()


def _v(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _curve(
    ax: Any,
    cells: Sequence[CellStats],
    x: str,
    y: str,
    xerr: str | None,
    yerr: str | None,
    *,
    gid: str,
    label: str,
    style: dict[str, Any],
) -> Any:
    xs = [_v(getattr(c, x)) for c in cells]
    ys = [_v(getattr(c, y)) for c in cells]
    xe = [_v(getattr(c, xerr)) for c in cells] if xerr else None
    ye = [_v(getattr(c, yerr)) for c in cells] if yerr else None
    cont = ax.errorbar(xs, ys, xerr=xe, yerr=ye, label=label, capsize=2, elinewidth=0.8, linewidth=1.4, **style)
    cont.lines[0].set_gid(gid)
    return cont


def _fraction_limits(ax: Any) -> None:
    """Clip a fraction axis to [0, 1] (error bars of tiny cells would reach beyond), keeping the data in view."""
    lows = [y for ln in ax.get_lines() for y in ln.get_ydata() if math.isfinite(y)]
    lo = min(lows, default=0.0)
    ax.set_ylim(max(0.0, lo - 0.05) if lo > 0.2 else 0.0, 1.02)


def _nonnegative_xlim(ax: Any) -> None:
    """Start a non-negative x axis at 0; when every point sits at x = 0 (e.g. no unsafe episode at all) span
    [0, DEGENERATE_SPAN] rather than matplotlib's ±0.05 around zero (issue 29 item 2)."""
    xs = [x for ln in ax.get_lines() for x in ln.get_xdata() if math.isfinite(x)]
    if xs and max(xs) <= 0.0:
        ax.set_xlim(0.0, DEGENERATE_SPAN)
    else:
        ax.set_xlim(left=0.0)


def _finish(ax: Any, fig: Figure, *, ncol: int = 2) -> None:
    ax.grid(True, which="both", alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=ncol, fontsize=8, frameon=False)
    fig.tight_layout()


def _by_planner(cells: Sequence[CellStats]) -> dict[str, list[CellStats]]:
    out: dict[str, list[CellStats]] = {}
    for c in cells:
        out.setdefault(c.planner, []).append(c)
    return out


def pareto_figure(cells: Sequence[CellStats], rho: float, metric: str = "unsafe", *, reference: bool = True) -> Figure:
    """Success fraction against unsafe fraction (metric='unsafe') or hard brakes per km ('brakes', the mean of the
    episodes' rates, as in the paper) at scenario ρ: one curve per planner through its λ values, standard-error bars
    on both axes; on the brakes plot each point's 95 % bootstrap interval too (_bootstrap_spans).  On the ρ = 1
    brakes plot the paper's curves (its per-episode means, so like with like) are overlaid in their planner's hue,
    dashed with hollow markers (one legend entry each)."""
    xkey = {"unsafe": "unsafe_fraction", "brakes": "hard_brakes_per_km"}[metric]
    fig, ax = _axes(5.2, 4.6)
    for planner, pc in _by_planner([c for c in cells if c.rho_sim == rho]).items():
        pc = sorted(pc, key=lambda c: c.lam)
        _curve(
            ax,
            pc,
            xkey,
            "success_fraction",
            f"{xkey}_se",
            "success_fraction_se",
            gid=f"curve-{planner}",
            label=planner_label(planner),
            style=planner_style(planner),
        )
        if metric == "brakes":
            _bootstrap_spans(ax, pc, planner)
    if metric == "brakes" and reference and rho == 1.0:
        ref = packaged_reference()
        n_ref = max(p.n or 0 for p in ref.points)
        for planner, pts in curves(ref, "hard_brakes_per_km", "success", rho).items():
            (line,) = ax.plot(
                [p[0] for p in pts],
                [p[1] for p in pts],
                label=f"{palette()['paper']['label_prefix']}{planner_label(planner)} ({n_ref} ep./point)",
                **(paper_style(planner) | {"linewidth": 1.0, "markersize": PAPER_MARKER_SIZE}),
            )
            line.set_gid(f"reference-{planner}")
    ax.set_xlabel(
        {
            "unsafe": "Fraction of episodes with a safety violation",
            "brakes": "Hard brakes per km (mean of per-episode rates)",
        }[metric]
    )
    ax.set_ylabel("Fraction successful")
    ax.set_ylim(0.0, 1.02)
    _nonnegative_xlim(ax)
    ax.set_title(scenario_title(rho), fontsize=10)
    _finish(ax, fig)
    return fig


def _bootstrap_spans(ax: Any, cells: Sequence[CellStats], planner: str) -> None:
    """Each cell's 95 % bootstrap interval of hard brakes per km (jobs.aggregate.bootstrap_mean) as a wide faint band
    at its success fraction, beside the standard-error bar: where few episodes braked it is lopsided towards the
    tail (issue 32).  gid ``bootstrap-<planner>``; cells without an interval are skipped."""
    spans = [
        (c.success_fraction, c.hard_brakes_per_km_boot_lo, c.hard_brakes_per_km_boot_hi)
        for c in cells
        if c.success_fraction is not None and c.hard_brakes_per_km_boot_lo is not None
    ]
    if spans:
        lines = ax.hlines(
            [y for y, _, _ in spans],
            [lo for _, lo, _ in spans],
            [hi for _, _, hi in spans],
            colors=planner_style(planner)["color"],
            linewidth=4,
            alpha=0.25,
            label="_nolegend_",
        )
        lines.set_gid(f"bootstrap-{planner}")


def _safe_success_curves(ax: Any, cells: Sequence[CellStats], x: str) -> None:
    """Safe-and-successful fraction against the cell field x, one curve per planner, 68 % Hoeffding error bars."""
    for planner, pc in _by_planner(cells).items():
        pc = sorted(pc, key=lambda c: getattr(c, x))
        _curve(
            ax,
            pc,
            x,
            "safe_success_fraction",
            None,
            "hoeffding_68",
            gid=f"curve-{planner}",
            label=planner_label(planner),
            style=planner_style(planner),
        )
    _fraction_limits(ax)


def correlation_figure(cells: Sequence[CellStats]) -> Figure:
    """Safe-and-successful fraction against ρ, one curve per planner, 68 % Hoeffding error bars."""
    fig, ax = _axes(5.2, 4.2)
    _safe_success_curves(ax, cells, "rho_sim")
    ax.set_xlabel("Correlation (ρ)")
    ax.set_ylabel(SAFE_SUCCESS)
    _finish(ax, fig)
    return fig


def correlation_robustness_figure(cells: Sequence[CellStats], upper: Sequence[CellStats] = ()) -> Figure:
    """Safe-and-successful fraction against ρ_sim for planners that plan with a fixed ρ_plan (one curve per
    planner and ρ_plan), with `upper` (e.g. Omniscient at ρ_plan = ρ_sim) dashed; Hoeffding error bars."""
    fig, ax = _axes(5.2, 4.2)
    groups: dict[tuple[str, float], list[CellStats]] = {}
    for c in cells:
        groups.setdefault((c.planner, c.rho_plan), []).append(c)
    plan_rhos = sorted({k[1] for k in groups})
    cmap = matplotlib.colormaps["coolwarm"]
    for (planner, rp), pc in sorted(groups.items()):
        pc = sorted(pc, key=lambda c: c.rho_sim)
        t = 0.0 if len(plan_rhos) == 1 else plan_rhos.index(rp) / (len(plan_rhos) - 1)
        st = planner_style(planner)
        st.update(color=cmap(0.05 + 0.9 * t), linestyle="-", marker="s" if planner == "pomcpow" else st["marker"])
        _curve(
            ax,
            pc,
            "rho_sim",
            "safe_success_fraction",
            None,
            "hoeffding_68",
            gid=f"curve-{planner}-plan{rp:g}",
            label=f"{planner_label(planner)} (ρ_plan = {rp:g})",
            style=st,
        )
    for planner, pc in _by_planner(upper).items():
        pc = sorted(pc, key=lambda c: c.rho_sim)
        st = planner_style(planner)
        st.update(color="black", linestyle="--", marker="D")
        _curve(
            ax,
            pc,
            "rho_sim",
            "safe_success_fraction",
            None,
            "hoeffding_68",
            gid=f"upper-{planner}",
            label=planner_label(planner),
            style=st,
        )
    _fraction_limits(ax)
    ax.set_xlabel("True correlation (ρ_sim)")
    ax.set_ylabel(SAFE_SUCCESS)
    _finish(ax, fig)
    return fig


def domain_robustness_figure(cells: Sequence[CellStats]) -> Figure:
    """Safe-and-successful fraction against the world's expansion factor f (planners use 1), one curve per
    planner, Hoeffding error bars."""
    fig, ax = _axes(5.2, 4.4)
    _safe_success_curves(ax, cells, "expansion")
    ax.axvline(1.0, color="gray", linewidth=0.8, alpha=0.5)
    ax.set_xlabel("Parameter domain expansion factor\n(true domain / domain used for planning)")
    ax.set_ylabel(SAFE_SUCCESS)
    _finish(ax, fig)
    return fig


@dataclass
class FigureSpec:
    """A figure the report writes: file stem, title for the summary, and the figure."""

    stem: str
    title: str
    figure: Figure


def _distinct(values: Sequence[float]) -> list[float]:
    out: list[float] = []
    for v in values:
        if v not in out:
            out.append(v)
    return out


def figures_for_job(cells: Sequence[CellStats], others: Sequence[CellStats] = (), prefix: str = "") -> list[FigureSpec]:
    """The figures a job's grid supports (by its shape):

    - ≥ 2 λ values: Pareto fronts (unsafe and brakes) for each ρ_sim, using cells with ρ_plan = ρ_sim and f = 1;
    - one λ and ≥ 2 ρ_sim at ρ_plan = ρ_sim, f = 1: the correlation curve;
    - a fixed ρ_plan against ≥ 2 ρ_sim: correlation robustness (with Omniscient from `others` as the upper bound);
    - ≥ 2 expansion factors: domain robustness, per (λ, ρ_sim).
    """
    figs: list[FigureSpec] = []
    lams = _distinct([c.lam for c in cells])
    matched = [c for c in cells if c.rho_plan == c.rho_sim and c.expansion == 1.0]
    if len(lams) >= 2:
        for rho in _distinct([c.rho_sim for c in matched]):
            for metric, what in (("unsafe", "success vs unsafe fraction"), ("brakes", "success vs hard brakes/km")):
                figs.append(
                    FigureSpec(
                        f"{prefix}pareto_{metric}_rho{rho:g}",
                        f"Pareto front, {what}, {scenario_title(rho)}",
                        pareto_figure(matched, rho, metric),
                    )
                )
    elif len(_distinct([c.rho_sim for c in matched])) >= 2 and not any(c.rho_plan != c.rho_sim for c in cells):
        for lam in lams:
            sel = [c for c in matched if c.lam == lam]
            figs.append(
                FigureSpec(
                    f"{prefix}correlation_lam{lam:g}", f"Correlation study (λ = {lam:g})", correlation_figure(sel)
                )
            )
    if any(c.rho_plan != c.rho_sim for c in cells):
        sims: dict[tuple[str, float, float, float], set[float]] = {}
        for c in cells:
            sims.setdefault((c.planner, c.lam, c.rho_plan, c.expansion), set()).add(c.rho_sim)
        fixed: dict[tuple[float, float], list[CellStats]] = {}
        for c in cells:
            if len(sims[(c.planner, c.lam, c.rho_plan, c.expansion)]) >= 2:
                fixed.setdefault((c.lam, c.expansion), []).append(c)
        for (lam, f), sel in fixed.items():
            sims_here = {c.rho_sim for c in sel}
            upper = [
                c
                for c in others
                if c.planner == "omniscient"
                and c.lam == lam
                and c.expansion == f
                and c.rho_plan == c.rho_sim
                and c.rho_sim in sims_here
            ]
            tag = f"lam{lam:g}" + ("" if f == 1.0 else f"_f{f:g}")
            figs.append(
                FigureSpec(
                    f"{prefix}correlation_robustness_{tag}",
                    f"Correlation robustness (λ = {lam:g})",
                    correlation_robustness_figure(sel, _dedupe(upper)),
                )
            )
    dom: dict[tuple[float, float, float], list[CellStats]] = {}
    for c in cells:
        dom.setdefault((c.lam, c.rho_sim, c.rho_plan), []).append(c)
    for (lam, rho, rp), sel in dom.items():
        if len(_distinct([c.expansion for c in sel])) >= 2:
            tag = f"lam{lam:g}_rho{rho:g}" + ("" if rp == rho else f"_plan{rp:g}")
            figs.append(
                FigureSpec(
                    f"{prefix}domain_robustness_{tag}",
                    f"Domain robustness (λ = {lam:g}, ρ = {rho:g})",
                    domain_robustness_figure(sel),
                )
            )
    return figs


def _dedupe(cells: Sequence[CellStats]) -> list[CellStats]:
    best: dict[tuple[str, float, float, float, float], CellStats] = {}
    for c in cells:
        if c.key() not in best or c.n > best[c.key()].n:
            best[c.key()] = c
    return list(best.values())


REPORT_DPI = 150  # the report's PNGs (the SVGs scale to any size; `lanechange figure` writes print resolution)


def save_figure(fig: Figure, out_dir: str | Path, stem: str, dpi: int = REPORT_DPI) -> list[Path]:
    """Write stem.svg and stem.png (`dpi`), then clear the figure; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{stem}.svg", out / f"{stem}.png"]
    fig.savefig(paths[0], bbox_inches="tight", facecolor=fig.get_facecolor())
    fig.savefig(paths[1], dpi=dpi, bbox_inches="tight", facecolor=fig.get_facecolor())
    fig.clear()
    return paths


def curve_gids(fig: Figure) -> list[str]:
    """The gids of the figure's planner curves (``curve-*``), in drawing order."""
    return [
        str(line.get_gid()) for ax in fig.axes for line in ax.get_lines() if str(line.get_gid()).startswith("curve-")
    ]


HISTOGRAM_COLUMNS = 4
"""Panels per row of the per-episode hard-brakes histograms."""
HISTOGRAM_PAGE = 24
"""Most cells in one histogram figure (a larger job gets several figures)."""
HISTOGRAM_PANEL = (2.6, 1.9)
"""Width and height (inches) of one cell's panel."""


def brake_histogram_figure(hists: Sequence[dict[str, Any]]) -> Figure:
    """One panel per cell (jobs.aggregate.rate_histograms: its coordinates, n, zero, edges, counts): a bar at 0 of
    the episodes that never braked, then the histogram of the braking episodes' hard brakes per km, counts on a log
    axis so one braking episode stays visible beside hundreds that did not.  The panel's title gives the cell and
    how many of its episodes braked: the tail that drives the per-episode mean (issue 32 item 4)."""
    ncols = min(HISTOGRAM_COLUMNS, max(len(hists), 1))
    nrows = max(1, math.ceil(len(hists) / ncols))
    fig = Figure(figsize=(HISTOGRAM_PANEL[0] * ncols, HISTOGRAM_PANEL[1] * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax, h in zip(axes, hists, strict=False):
        style = planner_style(h["planner"])
        edges, counts = h["edges"], h["counts"]
        # The zero bar is as wide as a rate bin, drawn left of 0 so it never hides the first bin.
        width = (edges[1] - edges[0]) if len(edges) > 1 else 1.0
        ax.bar([-width / 2], [h["zero"]], width=width * 0.9, color="lightgray", edgecolor="gray")
        if counts:
            ax.bar(edges[:-1], counts, width=width * 0.9, align="edge", color=style["color"])
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_title(
            f"{planner_label(h['planner'])}, λ = {h['lam']:g}"
            + ("" if h["rho_sim"] == h["rho_plan"] == 1.0 and h["expansion"] == 1.0 else f", ρ = {h['rho_sim']:g}")
            + f"\n{h['n'] - h['zero']} of {h['n']} episodes braked",
            fontsize=8,
        )
        ax.tick_params(labelsize=7)
        ax.grid(True, axis="y", alpha=0.3)
    for ax in axes[len(hists) :]:
        ax.set_visible(False)
    fig.supxlabel("hard brakes per km in one episode (bar at 0: episodes without one)", fontsize=8)
    fig.supylabel("episodes (log)", fontsize=8)
    fig.tight_layout()
    return fig


def brake_histogram_figures(hists: Sequence[dict[str, Any]], prefix: str = "") -> list[FigureSpec]:
    """brake_histogram_figure of a job's cells, HISTOGRAM_PAGE cells to a figure."""
    pages = [hists[i : i + HISTOGRAM_PAGE] for i in range(0, len(hists), HISTOGRAM_PAGE)]
    return [
        FigureSpec(
            f"{prefix}brake_histograms" + ("" if len(pages) == 1 else f"_{k + 1}"),
            "Hard brakes per km, episode by episode" + ("" if len(pages) == 1 else f" ({k + 1} of {len(pages)})"),
            brake_histogram_figure(page),
        )
        for k, page in enumerate(pages)
    ]
