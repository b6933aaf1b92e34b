"""`lanechange fidelity`, the check against the paper: the paper's data, z-score verdicts, the command end to end."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import fields

import pytest

from lanechange.core.planners.registry import PLANNER_LABELS
from lanechange.jobs.aggregate import CellStats
from lanechange.jobs.fidelity import Z_PASS, FidelityRow, compare_point, null_se, verdict, z_score
from lanechange.jobs.plots import planner_label
from lanechange.jobs.reference import POINT_SETS, ReferencePoint, curves, job_specs, point_set
from lanechange.jobs.spec import PAPER_PLANNERS
from lanechange.jobs.store import Store

SCENARIO2_LAMS = (0.5, 1.0, 2.0, 4.0, 8.0)


def paper_point(planner: str, lam: float, metric: str = "success") -> ReferencePoint:
    """The packaged Scenario 2 point of (planner, λ, metric) (StopIteration when the figure lacks it)."""
    return next(p for p in point_set("scenario2").points if (p.planner, p.lam, p.metric) == (planner, lam, metric))


def compare_cell(c: CellStats) -> list[FidelityRow]:
    """The success and hard-brakes-per-km rows of a Scenario 2 cell, as the command compares them."""
    return [compare_point(c, paper_point(c.planner, c.lam, m)) for m in ("success", "hard_brakes_per_km")]


def cell(planner: str = "qmdp", lam: float = 1.0, n: int = 300, **values: float | None) -> CellStats:
    """A made-up Scenario 2 cell: every field None / 0 except those given."""
    base: dict = {f.name: None for f in fields(CellStats)}
    base.update(
        job_id=1, cell=0, planner=planner, lam=lam, rho_sim=1.0, rho_plan=1.0, expansion=1.0,
        terminate_unsafe=False, n=n, errors=0, hard_brakes=0, km=0.0,
    )  # fmt: skip
    base.update(values)
    return CellStats(**base)


def test_paper_points_are_the_figure_data():
    p, brakes = paper_point("qmdp", 1.0), paper_point("qmdp", 1.0, "hard_brakes_per_km")
    assert (p.n, p.value, brakes.value) == (5000, 0.947, 0.031232783596988736)
    assert p.se == pytest.approx(math.sqrt(0.947 * 0.053 / 5000), rel=0.01)  # a binomial SE
    assert paper_point("naive-mdp", 8.0).value < paper_point("naive-mdp", 0.5).value  # the trade-off
    ref = point_set("scenario2")
    assert len(ref.points) == 2 * len(PAPER_PLANNERS) * len(SCENARIO2_LAMS)
    assert {(p.planner, p.lam) for p in ref.points} == {(pl, lam) for pl in PAPER_PLANNERS for lam in SCENARIO2_LAMS}
    assert all(0.0 <= p.value <= 1.0 for p in ref.points if p.metric == "success")
    assert all(p.rho == p.plan_rho == 1.0 and p.expansion == 1.0 and not p.terminate_unsafe for p in ref.points)
    with pytest.raises(StopIteration):
        paper_point("qmdp", 3.0)


def test_planner_labels_come_from_the_planner_table():
    """Plots and reports use the table's one label per planner; the paper's curves are the packaged points."""
    assert all(planner_label(name) == label for name, label in PLANNER_LABELS.items())
    assert planner_label("my_module:policy") == "my_module:policy"  # a policy reference is shown as it is
    curve = curves(point_set("scenario2"), "hard_brakes_per_km", "success", 1.0)
    assert set(curve) == set(PAPER_PLANNERS) and all(len(c) == len(SCENARIO2_LAMS) for c in curve.values())
    assert curve["qmdp"][1] == (0.031232783596988736, 0.947)  # λ order


def test_z_score_is_the_difference_over_the_combined_error():
    assert z_score(0.95, 0.03, 0.91, 0.04) == pytest.approx(0.04 / 0.05)
    assert z_score(0.5, 0.0, 0.5, 0.0) == 0.0
    assert z_score(0.6, 0.0, 0.5, 0.0) == math.inf
    assert null_se(500, 0.01, 5000) == pytest.approx(0.01 * math.sqrt(10))


def test_a_point_four_standard_errors_away_fails_and_two_away_passes():
    ref, brakes = paper_point("pomcpow", 4.0), paper_point("pomcpow", 4.0, "hard_brakes_per_km")
    se = 0.02
    combined = math.hypot(se, ref.se)
    far = cell(
        "pomcpow", 4.0, success_fraction=ref.value + 4 * combined, success_fraction_se=se,
        hard_brakes_per_km=brakes.value, hard_brakes_per_km_se=0.01,
    )  # fmt: skip
    near = cell(
        "pomcpow", 4.0, success_fraction=ref.value - 2 * combined, success_fraction_se=se,
        hard_brakes_per_km=brakes.value, hard_brakes_per_km_se=0.01,
    )  # fmt: skip
    f_success, f_brakes = compare_cell(far)
    assert f_success.metric == "success" and f_success.z == pytest.approx(4.0) and not f_success.passed
    assert f_brakes.z == 0.0 and f_brakes.passed
    n_success, _ = compare_cell(near)
    assert n_success.z == pytest.approx(-2.0) and n_success.passed and abs(n_success.z) <= Z_PASS
    overall = verdict(compare_cell(far) + compare_cell(near))
    assert overall == {"passed": False, "n_points": 4, "n_failed": 1, "failing": ["pomcpow λ=4 success"]}
    assert verdict(compare_cell(near))["passed"] and not verdict([])["passed"]


def test_a_sample_without_variation_is_judged_with_the_papers_spread():
    """No hard brake in 300 episodes has a sample SE of 0; z then uses the paper's per-episode spread at n = 300."""
    ref, ref_brakes = paper_point("omniscient", 1.0), paper_point("omniscient", 1.0, "hard_brakes_per_km")
    c = cell("omniscient", 1.0, success_fraction=1.0, success_fraction_se=0.0, hard_brakes_per_km=0.0,
             hard_brakes_per_km_se=0.0)  # fmt: skip
    success, brakes = compare_cell(c)
    assert brakes.se == 0.0 and brakes.se_used == pytest.approx(null_se(300, ref_brakes.se, 5000))
    assert brakes.z == pytest.approx(-ref_brakes.value / math.hypot(brakes.se_used, ref_brakes.se))
    assert success.se_used == pytest.approx(null_se(300, ref.se, 5000))
    empty = cell("omniscient", 1.0, n=0)
    assert all(not r.passed and r.value is None and r.z is None for r in compare_cell(empty))


def test_point_sets_are_jobs_per_lambda_and_quick_is_part_of_scenario2():
    budget = dict(episodes=300, iterations=1000, depth=40, seed=40001)
    full = job_specs(point_set("scenario2"), **budget)
    quick = job_specs(point_set("quick"), **budget)
    assert [s.lams for s in full] == [[lam] for lam in SCENARIO2_LAMS]
    assert all(s.planners == list(PAPER_PLANNERS) and s.rhos == [1.0] and s.episodes == 300 for s in full)
    assert [s.lams for s in quick] == [[lam] for lam in POINT_SETS["quick"]]
    hashes = {s.spec_hash() for s in full}
    assert {s.spec_hash() for s in quick} <= hashes  # `scenario2` resumes what `quick` ran
    # The jobs `lanechange fidelity` ran before the reference format are the same jobs (stores keep their results).
    assert full[1].spec_hash() == "c841b79f1ae27b72018ed58de7653d54238307235c35c8350dee745ed7ca2ecb"
    with pytest.raises(ValueError, match="unknown point set"):
        point_set("nope")


def lanechange(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "lanechange.cli.main", *args], capture_output=True, text=True, timeout=600, check=False
    )


def test_fidelity_command_runs_end_to_end(tmp_path):
    db = str(tmp_path / "f.sqlite")
    flags = ("--points", "quick", "--episodes", "4", "--iterations", "20", "--workers", "2", "--db", db)
    res = lanechange("fidelity", *flags, "--json", "--quiet")
    assert res.returncode in (0, 1), res.stderr
    out = json.loads(res.stdout)
    assert out["points"] == "quick" and out["episodes"] == 4 and out["iterations"] == 20 and not out["incomplete_jobs"]
    assert len(out["rows"]) == 2 * len(PAPER_PLANNERS) * len(POINT_SETS["quick"])
    keys = {"planner", "lam", "rho", "metric", "n", "value", "se", "se_used", "paper", "paper_se", "z", "passed"}
    assert all(keys <= set(r) and r["n"] == 4 for r in out["rows"])
    assert out["passed"] == (res.returncode == 0) == all(r["passed"] for r in out["rows"])
    assert out["n_failed"] == sum(not r["passed"] for r in out["rows"]) and out["n_points"] == len(out["rows"])
    # Re-running resumes: nothing left to run, the same numbers, and the table names every point.
    again = lanechange("fidelity", *flags, "--quiet")
    assert again.returncode == res.returncode
    assert json.loads(lanechange("fidelity", *flags, "--json", "--quiet").stdout)["jobs"] == out["jobs"]
    assert Store(db).count_episodes(out["jobs"][0]) == 4 * len(PAPER_PLANNERS)  # nothing ran twice
    assert again.stdout.count("FAIL") + again.stdout.count("pass") >= len(out["rows"])
    assert "fidelity quick:" in again.stdout


@pytest.mark.parametrize(
    ("flag", "value", "field"), [("--episodes", "0", "episodes"), ("--iterations", "-3", "iterations")]
)
def test_fidelity_bad_input_is_one_line_and_exit_2(tmp_path, flag, value, field):
    res = lanechange("fidelity", "--points", "quick", flag, value, "--db", str(tmp_path / "f.sqlite"))
    assert res.returncode == 2 and field in res.stderr and len(res.stderr.strip().splitlines()) == 1
