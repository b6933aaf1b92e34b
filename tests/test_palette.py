"""The one palette of planners (issue 29 item 2, static/palette.json): Okabe-Ito hues, every planner's tone at a
contrast of at least 3:1 against its background, and the matplotlib figures drawing with it."""

from __future__ import annotations

import pytest
from test_jobs_report import fake_cells

from lanechange.core.planners.registry import PLANNER_LABELS
from lanechange.jobs.palette import contrast, palette, planner_color
from lanechange.jobs.plots import pareto_figure, planner_style

OKABE_ITO = {"#000000", "#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00", "#CC79A7"}


def test_every_planner_has_an_okabe_ito_hue_of_its_own():
    pal = palette()
    assert set(PLANNER_LABELS) <= set(pal["planners"])
    hues = [st["okabe_ito"] for st in pal["planners"].values()]
    assert set(hues) <= OKABE_ITO and len(hues) == len(set(hues))


@pytest.mark.parametrize("background", ["dark", "light"])
def test_every_tone_reads_against_its_background(background):
    pal = palette()
    bg = pal["backgrounds"][background]
    for name in [*pal["planners"], "a-policy-of-my-own"]:
        assert contrast(planner_color(name, background), bg) >= pal["min_contrast"], (name, background)


def test_contrast_matches_wcag():
    assert contrast("#000000", "#ffffff") == pytest.approx(21.0)
    assert contrast("#777777", "#ffffff") == pytest.approx(4.48, abs=0.01)


def test_figures_use_the_palette_and_give_the_paper_its_own_style():
    cells = fake_cells(["pomcpow", "qmdp"], lams=[0.5, 1, 2], rhos=[1.0])
    ax = pareto_figure(cells, 1.0, "brakes").axes[0]
    lines = {str(ln.get_gid()): ln for ln in ax.get_lines()}
    assert lines["curve-pomcpow"].get_color() == planner_color("pomcpow", "light") == planner_style("pomcpow")["color"]
    ref = lines["reference-pomcpow"]
    assert ref.get_color() == lines["curve-pomcpow"].get_color()
    assert ref.get_linestyle() != lines["curve-pomcpow"].get_linestyle() and ref.get_markerfacecolor() == "none"


def test_all_zero_x_gets_a_whole_unit():
    cells = fake_cells(["pomcpow"], lams=[0.5, 1], rhos=[0.0])
    for c in cells:
        c.unsafe_fraction, c.unsafe_fraction_se = 0.0, 0.0
    assert pareto_figure(cells, 0.0, "unsafe").axes[0].get_xlim() == (0.0, 1.0)
