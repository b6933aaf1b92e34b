"""Aggregates against hand-computed values, exports, plots (one curve per planner), reports and `sweep --json`."""

from __future__ import annotations

import csv
import json
import math
import re

import pytest

from lanechange.cli.main import main
from lanechange.jobs.aggregate import (
    CELL_COLUMNS,
    CellStats,
    aggregate_job,
    aggregate_records,
    cells_to_csv,
    cells_to_json,
    hoeffding_radius,
    mean_se,
)
from lanechange.jobs.plots import (
    HISTOGRAM_PAGE,
    brake_histogram_figure,
    brake_histogram_figures,
    correlation_figure,
    correlation_robustness_figure,
    curve_gids,
    domain_robustness_figure,
    figures_for_job,
    pareto_figure,
    planner_style,
    save_figure,
)
from lanechange.jobs.spec import parse_spec
from lanechange.jobs.store import Store


def rec(success: bool, unsafe: bool, hb: int, dist: float, **kw) -> dict:
    """A SPEC §8 record with the fields aggregation reads."""
    base = {"planner": "qmdp", "lam": 1.0, "rho": 0.0, "plan_rho": 0.0, "expansion": 1.0, "plan_expansion": 1.0}
    base |= {"seed": 0, "terminal": "lane" if success else "distance", "steps": 40, "min_speed": 20.0}
    base |= {"mean_plan_ms": 2.0, "max_plan_ms": 3.0, "iterations": 100}
    return base | {"success": success, "unsafe": unsafe, "hard_brakes": hb, "distance": dist} | kw


def test_aggregates_match_hand_computed_values():
    records = [
        rec(True, False, 0, 1000.0),
        rec(True, True, 2, 500.0),
        rec(False, True, 1, 1000.0),
        rec(True, False, 0, 1500.0, max_plan_ms=9.0),
    ]
    (c,) = aggregate_records(records)
    n = 4
    assert c.n == n and c.planner == "qmdp" and c.key() == ("qmdp", 1.0, 0.0, 0.0, 1.0)
    # Fractions and their standard errors sqrt(p(1-p)/(n-1)).
    assert c.success_fraction == 0.75 and c.success_fraction_se == pytest.approx(math.sqrt(0.75 * 0.25 / 3))
    assert c.unsafe_fraction == 0.5 and c.unsafe_fraction_se == pytest.approx(math.sqrt(0.25 / 3))
    assert c.safe_success_fraction == 0.5 and c.safe_success_fraction_se == pytest.approx(math.sqrt(0.25 / 3))
    # Hard brakes per km (the paper's): the mean of the rates 0, 4, 1, 0 per km, s.e. std(ddof=1) / sqrt(n).
    rates = [0.0, 2 / 0.5, 1 / 1.0, 0.0]
    m = sum(rates) / n
    assert c.hard_brakes_per_km == pytest.approx(1.25)
    sd = math.sqrt(sum((x - m) ** 2 for x in rates) / (n - 1))
    assert c.hard_brakes_per_km_se == pytest.approx(sd / math.sqrt(n))
    # The ratio of totals = 3 brakes / 4 km; delta-method s.e. of the ratio of means.
    r = 3 / 4.0
    b, d = [0, 2, 1, 0], [1.0, 0.5, 1.0, 1.5]
    se = math.sqrt(sum((bi - r * di) ** 2 for bi, di in zip(b, d, strict=True)) / (n * (n - 1))) / (sum(d) / n)
    assert c.hard_brakes_per_km_total == pytest.approx(0.75) and c.hard_brakes_per_km_total_se == pytest.approx(se)
    assert c.hard_brakes == 3 and c.km == pytest.approx(4.0)
    # The 68 % Hoeffding radius sqrt(ln(2/0.32)/(2n)).
    assert c.hoeffding_68 == pytest.approx(math.sqrt(math.log(2 / 0.32) / 8)) == hoeffding_radius(4)
    assert hoeffding_radius(5000) == pytest.approx(0.01354, abs=1e-5)
    assert c.mean_steps == 40 and c.mean_plan_ms == pytest.approx(2.0) and c.max_plan_ms == 9.0


def test_small_and_split_cells():
    cells = aggregate_records([rec(True, False, 1, 0.0), rec(False, False, 0, 800.0, planner="pomcpow")])
    assert [c.planner for c in cells] == ["qmdp", "pomcpow"]
    one = cells[0]
    assert one.n == 1 and one.success_fraction == 1.0 and one.success_fraction_se is None
    # No distance driven: the episode's rate counts as 0; the ratio of totals is undefined.
    assert one.hard_brakes_per_km == 0.0 and one.hard_brakes_per_km_se is None
    assert one.hard_brakes_per_km_total is None and one.hard_brakes_per_km_total_se is None
    text = cells_to_json(cells)
    assert json.loads(text)[0]["hard_brakes_per_km"] == 0.0 and json.loads(text)[0]["hard_brakes_per_km_total"] is None
    rows = list(csv.DictReader(cells_to_csv(cells).splitlines()))
    assert (
        list(rows[0]) == list(CELL_COLUMNS) and rows[1]["planner"] == "pomcpow" and rows[0]["success_fraction_se"] == ""
    )


# (hard brakes, distance in m) of three episodes: rates 1000 * 1 / 500 = 2, 0, 1000 * 2 / 2500 = 0.8 per km.
BRAKE_EPISODES = [(1, 500.0), (0, 1000.0), (2, 2500.0)]


def check_brake_definitions(c: CellStats) -> None:
    """The paper's per-episode mean and the ratio of totals of BRAKE_EPISODES, by hand."""
    n = 3
    mean = (2.0 + 0.0 + 0.8) / 3  # 0.9333...
    sd = math.sqrt(((2.0 - mean) ** 2 + (0.0 - mean) ** 2 + (0.8 - mean) ** 2) / (n - 1))
    assert c.n == n
    assert c.hard_brakes_per_km == pytest.approx(0.9333333333333333)
    assert c.hard_brakes_per_km == pytest.approx(mean)
    assert c.hard_brakes_per_km_se == pytest.approx(sd / math.sqrt(3))
    assert c.hard_brakes_per_km_se == pytest.approx(0.5811865258054231)
    # Ratio of totals: 3 brakes / 4 km, with the delta-method s.e. (km: 0.5, 1, 2.5).
    r = 3 / 4.0
    se = math.sqrt(((1 - r * 0.5) ** 2 + (0 - r * 1.0) ** 2 + (2 - r * 2.5) ** 2) / (n * (n - 1))) / (4.0 / n)
    assert c.hard_brakes_per_km_total == pytest.approx(0.75)
    assert c.hard_brakes_per_km_total_se == pytest.approx(se)
    assert c.hard_brakes == 3 and c.km == pytest.approx(4.0)


def test_hard_brakes_per_km_is_the_mean_of_episode_rates_in_memory_and_in_sql(tmp_path):
    records = [rec(True, False, hb, dist, seed=k, depth=40) for k, (hb, dist) in enumerate(BRAKE_EPISODES)]
    (mem,) = aggregate_records(records)
    check_brake_definitions(mem)
    # The SQL path: the same episodes stored in a real job store and aggregated from Store.cell_sums().
    store = Store(tmp_path / "jobs.sqlite")
    spec = {"planners": ["qmdp"], "lams": [1.0], "rhos": [0.0], "episodes": 3, "seed": 0}
    job_id = store.create_job(parse_spec(spec))
    assert store.write_results(job_id, [(0, k, r, 0.01) for k, r in enumerate(records)]) == (3, 0)
    (sql,) = aggregate_job(store, job_id)
    check_brake_definitions(sql)
    keys = ("hard_brakes_per_km", "hard_brakes_per_km_se", "hard_brakes_per_km_total", "hard_brakes_per_km_total_se")
    keys += ("hard_brakes_per_km_boot_se", "hard_brakes_per_km_boot_lo", "hard_brakes_per_km_boot_hi")  # the same rates
    assert sql.hard_brakes_per_km_boot_lo <= sql.hard_brakes_per_km <= sql.hard_brakes_per_km_boot_hi
    for k in keys:
        assert getattr(sql, k) == pytest.approx(getattr(mem, k), rel=1e-12)
    # A job with no episode stored yet: every cell there, no rates, no bootstrap.
    empty = store.create_job(parse_spec(spec | {"lams": [2.0]}))
    assert store.cell_rates(empty) == {}
    (none,) = aggregate_job(store, empty)
    assert none.n == 0 and none.hard_brakes_per_km_boot_lo is None
    store.close()


def test_brake_histograms_have_a_panel_per_cell_and_split_into_pages():
    """One panel per cell with the zero bar and one bar per rate bin; HISTOGRAM_PAGE cells to a figure."""
    hist = {"planner": "qmdp", "lam": 1.0, "rho_sim": 1.0, "rho_plan": 1.0, "expansion": 1.0}
    one = hist | {"cell": 0, "n": 6, "zero": 3, "edges": [0.0, 4.0, 8.0, 12.0], "counts": [0, 2, 1]}
    none = hist | {"cell": 1, "n": 2, "zero": 2, "edges": [], "counts": []}
    fig = brake_histogram_figure([one, none])
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == 2 and [len(ax.patches) for ax in panels] == [1 + 3, 1]
    assert [p.get_height() for p in panels[0].patches] == [3, 0, 2, 1]
    assert "3 of 6 episodes braked" in panels[0].get_title() and "0 of 2" in panels[1].get_title()
    many = brake_histogram_figures([one | {"cell": k} for k in range(HISTOGRAM_PAGE + 1)])
    assert [f.stem for f in many] == ["brake_histograms_1", "brake_histograms_2"]


def test_mean_se():
    assert mean_se(0, 0.0, 0.0) is None and mean_se(1, 2.0, 4.0) is None
    assert mean_se(2, 1.0 + 3.0, 1.0 + 9.0) == pytest.approx(math.sqrt(2.0 / 2))  # var (ddof=1) of 1, 3 is 2
    assert mean_se(3, 3.0, 3.0 * (1.0 + 1e-16)) == 0.0  # a constant (rounding may go negative: clamped)


def fake_cells(planners: list[str], **grid) -> list[CellStats]:
    """Synthetic aggregates over a grid (lams × rhos × plan_rhos × expansions)."""
    out = []
    for p in planners:
        for lam in grid.get("lams", [1.0]):
            for rho in grid.get("rhos", [0.0]):
                for rp in grid.get("plan_rhos", [None]):
                    for f in grid.get("expansions", [1.0]):
                        recs = [
                            rec(
                                k % 3 != 0,
                                k % 5 == 0,
                                k % 2,
                                900.0 + k,
                                planner=p,
                                lam=lam,
                                rho=rho,
                                expansion=f,
                                plan_rho=rho if rp is None else rp,
                            )
                            for k in range(10)
                        ]
                        out += aggregate_records(recs)
    return [CellStats(**(c.to_dict() | {"cell": i})) for i, c in enumerate(out)]


PLANNERS = ["qmdp", "pomcpow", "omniscient"]


def test_pareto_plots_have_one_curve_per_planner_and_the_reference(tmp_path):
    cells = fake_cells(PLANNERS, lams=[0.5, 1, 2, 4, 8], rhos=[0.0, 1.0])
    fig = pareto_figure(cells, 1.0, "brakes")
    assert sorted(curve_gids(fig)) == sorted(f"curve-{p}" for p in PLANNERS)
    ax = fig.axes[0]
    refs = [ln for ln in ax.get_lines() if str(ln.get_gid()).startswith("reference-")]
    assert len(refs) == 6 and all(ln.get_linestyle() == "--" and ln.get_markerfacecolor() == "none" for ln in refs)
    labels = ax.get_legend_handles_labels()[1]
    assert {"QMDP", "POMCPOW", "Omniscient"} <= set(labels)
    # The paper's curve of a planner has our curve's hue, in its own legend entry (issue 29 item 2).
    ours = {str(ln.get_gid())[len("curve-") :]: ln for ln in ax.get_lines() if str(ln.get_gid()).startswith("curve-")}
    for ln in refs:
        planner = str(ln.get_gid())[len("reference-") :]
        assert ln.get_color() == planner_style(planner)["color"]
        if planner in ours:
            assert ln.get_color() == ours[planner].get_color() and ln.get_linestyle() != ours[planner].get_linestyle()
    assert sum(label.startswith("paper: ") for label in labels) == 6
    curve = next(ln for ln in ax.get_lines() if ln.get_gid() == "curve-qmdp")
    assert len(curve.get_xdata()) == 5  # one point per λ
    # Each point's 95 % bootstrap interval of hard brakes per km, a band at its success fraction (issue 32).
    (band,) = [c for c in ax.collections if c.get_gid() == "bootstrap-qmdp"]
    qmdp = sorted((c for c in cells if c.planner == "qmdp" and c.rho_sim == 1.0), key=lambda c: c.lam)
    ends = [(seg[0][0], seg[1][0]) for seg in band.get_segments()]
    assert ends == [(c.hard_brakes_per_km_boot_lo, c.hard_brakes_per_km_boot_hi) for c in qmdp]
    assert not [c for c in pareto_figure(cells, 1.0, "unsafe").axes[0].collections if c.get_gid()]
    paths = save_figure(fig, tmp_path, "p")
    assert [p.name for p in paths] == ["p.svg", "p.png"] and all(p.stat().st_size > 1000 for p in paths)
    svg = paths[0].read_text()
    assert sorted(re.findall(r'id="(curve-[a-z-]+)"', svg)) == sorted(f"curve-{p}" for p in PLANNERS)
    assert len(re.findall(r'id="reference-', svg)) == 6
    assert paths[1].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # No paper overlay away from ρ = 1 or on the unsafe plot.
    assert not [
        ln for ln in pareto_figure(cells, 0.0, "brakes").axes[0].get_lines() if "reference" in str(ln.get_gid())
    ]
    assert sorted(curve_gids(pareto_figure(cells, 0.0, "unsafe"))) == sorted(f"curve-{p}" for p in PLANNERS)


def test_study_figures_chosen_by_grid_shape():
    pareto = figures_for_job(fake_cells(PLANNERS, lams=[0.5, 1, 2], rhos=[0.0, 1.0, 0.75]))
    assert [f.stem for f in pareto] == [f"pareto_{m}_rho{r}" for r in ("0", "1", "0.75") for m in ("unsafe", "brakes")]
    corr = fake_cells(PLANNERS, lams=[0.0], rhos=[0, 0.2, 0.4, 0.6, 0.8, 1.0])
    (fs,) = figures_for_job(corr)
    assert fs.stem == "correlation_lam0" and sorted(curve_gids(fs.figure)) == sorted(f"curve-{p}" for p in PLANNERS)
    assert curve_gids(correlation_figure(corr)) == curve_gids(fs.figure)
    rob = fake_cells(["pomcpow", "qmdp"], lams=[0.0], rhos=[0, 0.5, 1.0], plan_rhos=[0.0, 1.0])
    (fs,) = figures_for_job(rob, others=corr)
    assert fs.stem == "correlation_robustness_lam0"
    assert sorted(curve_gids(fs.figure)) == [
        "curve-pomcpow-plan0",
        "curve-pomcpow-plan1",
        "curve-qmdp-plan0",
        "curve-qmdp-plan1",
    ]
    assert [str(ln.get_gid()) for ln in fs.figure.axes[0].get_lines() if "upper" in str(ln.get_gid())] == [
        "upper-omniscient"
    ]
    assert len(curve_gids(correlation_robustness_figure(rob))) == 4
    dom = fake_cells(PLANNERS, lams=[0.0], rhos=[0.75], expansions=[0.2, 1.0, 2.0])
    (fs,) = figures_for_job(dom)
    assert fs.stem == "domain_robustness_lam0_rho0.75"
    assert sorted(curve_gids(domain_robustness_figure(dom))) == sorted(f"curve-{p}" for p in PLANNERS)


def test_sweep_json_and_report_end_to_end(tmp_path, capsys):
    db, out = tmp_path / "j.sqlite", tmp_path / "report"
    args = ["sweep", "--planners", "heuristic", "--lams", "1,2", "--rhos", "0,1", "--episodes", "6"]
    assert main([*args, "--workers", "1", "--db", str(db), "--json", "--quiet"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["job_id"] == 1 and res["status"] == "done" and res["episodes"] == 24 and len(res["cells"]) == 4
    keys = {"planner", "lam", "rho_sim", "rho_plan", "expansion", "n", "success_fraction", "unsafe_fraction",
            "hard_brakes_per_km", "safe_success_fraction", "success_fraction_se", "unsafe_fraction_se",
            "hard_brakes_per_km_se", "hard_brakes_per_km_total", "hard_brakes_per_km_total_se",
            "safe_success_fraction_se"}  # fmt: skip
    assert all(keys <= set(c) and c["n"] == 6 for c in res["cells"])
    (c,) = [c for c in aggregate_job(Store(db), 1) if (c.lam, c.rho_sim) == (2.0, 1.0)]
    assert res["cells"][3]["success_fraction"] == c.success_fraction

    assert main(["jobs", "show", "1", "--db", str(db), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["status"] == "done" and len(shown["cells"]) == 4
    assert main(["report", "--job", "1", "--out", str(out), "--db", str(db)]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"summary.md", "cells.csv", "cells.json"} <= names
    assert {f"pareto_{m}_rho{r}.{x}" for m in ("unsafe", "brakes") for r in (0, 1) for x in ("svg", "png")} <= names
    md = (out / "summary.md").read_text()
    assert "| Heuristic | 2 | 1 | 1 | 1 | 6 |" in md and "pareto_brakes_rho1.png" in md
    # Per cell, the histogram of its episodes' hard brakes per km (issue 32 item 4), and the bootstrap interval.
    assert {"brake_histograms.svg", "brake_histograms.png"} <= names and "brake_histograms.png" in md
    assert "bootstrap 95%" in md and "ratio of totals" in md
    assert "iterations" not in md  # the heuristic searches nothing: no budget is claimed for it
    assert len(list(csv.DictReader((out / "cells.csv").open()))) == 4
