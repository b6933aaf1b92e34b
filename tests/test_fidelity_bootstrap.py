"""Issue 32: the bootstrap interval of hard brakes per km (a heavy-tailed per-episode mean), the fidelity verdict
that uses it, `--episodes-for PLANNER:N`, and the per-cell histograms of per-episode rates.

The bootstrap is checked on samples whose spread is known by hand: a sample of k equal rates and n - k zeros,
whose bootstrap mean is exactly rate * Binomial(n, k / n) / n, and a three-point population with a known standard
deviation (the bootstrap SE must find sigma / sqrt(n), and its interval must cover the true mean about as often as
it says)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_fidelity import cell, paper_point

from lanechange.cli.main import main
from lanechange.jobs.aggregate import (
    BOOTSTRAP_LEVEL,
    aggregate_records,
    bootstrap_mean,
    rate_histogram,
)
from lanechange.jobs.fidelity import BOOTSTRAP_Z, Z_PASS, compare_point, format_table, null_se, z_score
from lanechange.jobs.reference import (
    Reference,
    job_specs,
    measures,
    parse_episodes_for,
    parse_reference,
    point_set,
)


def binomial_quantile(n: int, p: float, q: float) -> int:
    """The smallest b with P(Binomial(n, p) <= b) >= q, summed by hand."""
    total = 0.0
    for b in range(n + 1):
        total += math.comb(n, b) * p**b * (1.0 - p) ** (n - b)
        if total >= q:
            return b
    return n


def test_seven_brakes_in_300_episodes_have_the_binomials_spread():
    """7 episodes of 250 m with one hard brake (4 per km) among 300: the bootstrap mean is 4 * Binomial(300, 7/300)
    / 300, so its SE is 4 sqrt(300 p (1 - p)) / 300 = 0.0349 and its interval the binomial's quantiles (2 … 12
    events around 7: no wider than the normal SE, which is why the verdict has a floor, jobs.fidelity)."""
    n, k, rate = 300, 7, 4.0
    sample = np.zeros(n)
    sample[:k] = rate
    p = k / n
    boot = bootstrap_mean(sample)
    assert boot is not None
    assert boot.se == pytest.approx(rate * math.sqrt(n * p * (1 - p)) / n, rel=0.05)
    step = rate / n  # one event more or less
    lo = rate * binomial_quantile(n, p, (1 - BOOTSTRAP_LEVEL) / 2) / n
    hi = rate * binomial_quantile(n, p, (1 + BOOTSTRAP_LEVEL) / 2) / n
    assert abs(boot.lo - lo) <= step * 1.001 and abs(boot.hi - hi) <= step * 1.001
    mean = sample.mean()
    assert boot.hi - mean >= mean - boot.lo  # the upper side is never the shorter
    # Seeded: the same sample gives the same interval, in any order of its episodes.
    again = bootstrap_mean(sample[::-1].copy())
    assert again == boot
    zero = bootstrap_mean(np.zeros(n))
    assert zero is not None and (zero.se, zero.lo, zero.hi) == (0.0, 0.0, 0.0)
    assert bootstrap_mean([3.0]) is None


# A heavy-tailed population of per-episode rates: 97 % of episodes never brake, 2 % brake at 4 per km, 1 % at 12.
RATES, PROBS = np.array([0.0, 4.0, 12.0]), np.array([0.97, 0.02, 0.01])
TRUE_MEAN = float(RATES @ PROBS)  # 0.2
TRUE_SD = math.sqrt(float(RATES**2 @ PROBS) - TRUE_MEAN**2)  # sqrt(1.76 - 0.04) = 1.311


def test_the_bootstrap_finds_a_known_spread_and_the_verdict_holds_its_level():
    """300 samples of 300 episodes from the three-point population (about 9 braking episodes a sample): the
    bootstrap SE averages sigma / sqrt(300) = 0.0757 and its 95 % interval covers the true mean 0.2 in at least 90 %
    of the samples.  At |z| <= 3 (nominal 0.27 % false failures) the normal SE and the bootstrap's side alone fail the
    true value in more than 1 % of the samples; the verdict's rule (that side, floored at the reference's spread at
    n) in at most 0.5 %."""
    rng = np.random.default_rng(2026)
    n, trials = 300, 300
    true_se = TRUE_SD / math.sqrt(n)
    ses, covered, normal, side_only, rule = [], 0, 0, 0, 0
    for _ in range(trials):
        sample = rng.choice(RATES, size=n, p=PROBS)
        boot = bootstrap_mean(sample)
        assert boot is not None
        ses.append(boot.se)
        covered += boot.lo <= TRUE_MEAN <= boot.hi
        mean = float(sample.mean())
        side = ((boot.hi - mean) if TRUE_MEAN >= mean else (mean - boot.lo)) / BOOTSTRAP_Z
        normal += abs(z_score(mean, float(sample.std(ddof=1)) / math.sqrt(n), TRUE_MEAN, 0.0)) > Z_PASS
        side_only += abs(z_score(mean, side, TRUE_MEAN, 0.0)) > Z_PASS
        rule += abs(z_score(mean, max(side, true_se), TRUE_MEAN, 0.0)) > Z_PASS
    assert np.mean(ses) == pytest.approx(true_se, rel=0.06)
    assert covered / trials >= 0.90
    assert normal / trials > 0.01 and side_only / trials > 0.01
    assert rule / trials <= 0.005


def test_cells_carry_the_bootstrap_and_the_ratio_of_totals_beside_it():
    """aggregate_records: the mean of per-episode rates, its SE, its bootstrap, and the ratio of totals apart."""
    recs = []
    for i in range(40):
        brakes, dist = (1, 250.0) if i < 3 else (0, 1000.0)
        recs.append(
            {"planner": "qmdp", "lam": 1.0, "rho": 1.0, "plan_rho": 1.0, "expansion": 1.0, "success": True,
             "unsafe": False, "hard_brakes": brakes, "distance": dist, "steps": 10, "mean_plan_ms": 1.0,
             "max_plan_ms": 1.0}
        )  # fmt: skip
    (c,) = aggregate_records(recs)
    assert c.hard_brakes_per_km == pytest.approx(3 * 4.0 / 40)
    assert c.hard_brakes_per_km_total == pytest.approx(3 / (3 * 0.25 + 37 * 1.0))  # not the same number
    boot = bootstrap_mean(np.r_[np.full(3, 4.0), np.zeros(37)])
    assert (c.hard_brakes_per_km_boot_se, c.hard_brakes_per_km_boot_lo, c.hard_brakes_per_km_boot_hi) == (
        boot.se,
        boot.lo,
        boot.hi,
    )
    assert c.hard_brakes_per_km_boot_lo < c.hard_brakes_per_km < c.hard_brakes_per_km_boot_hi


def test_the_verdict_on_brakes_uses_the_bootstrap_side_or_the_papers_spread():
    """The issue's case: Naive MDP λ = 0.5 at 0.036 ± 0.0137 (7 events in 300) against the paper's 0.086 ± 0.007.
    With the normal SE z = -3.3 (fail).  Its bootstrap's upper side is no wider; the paper's per-episode spread at
    n = 300 (0.0287) is the larger, and z = -1.7 (pass).  A wide bootstrap side is used where it is the larger; a
    value above the paper uses the lower side; success keeps its binomial SE."""
    ref = paper_point("naive-mdp", 0.5, "hard_brakes_per_km")
    floor = null_se(300, ref.se, 5000)
    lo, hi = 0.012, 0.062
    c = cell("naive-mdp", 0.5, hard_brakes_per_km=0.036, hard_brakes_per_km_se=0.0137,
             hard_brakes_per_km_boot_lo=lo, hard_brakes_per_km_boot_hi=hi)  # fmt: skip
    row = compare_point(c, ref)
    assert (hi - 0.036) / BOOTSTRAP_Z < floor
    assert (row.boot_lo, row.boot_hi, row.se) == (lo, hi, 0.0137) and row.se_used == pytest.approx(floor)
    assert row.z == pytest.approx((0.036 - ref.value) / math.hypot(floor, ref.se)) and row.passed
    assert abs(z_score(0.036, 0.0137, ref.value, ref.se)) > Z_PASS  # the normal SE would have failed it
    wide = compare_point(
        cell("naive-mdp", 0.5, hard_brakes_per_km=0.036, hard_brakes_per_km_se=0.0137, hard_brakes_per_km_boot_lo=lo,
             hard_brakes_per_km_boot_hi=0.2), ref)  # fmt: skip
    assert wide.se_used == pytest.approx((0.2 - 0.036) / BOOTSTRAP_Z)
    high = compare_point(
        cell("naive-mdp", 0.5, hard_brakes_per_km=0.3, hard_brakes_per_km_se=0.01, hard_brakes_per_km_boot_lo=0.15,
             hard_brakes_per_km_boot_hi=0.6), ref)  # fmt: skip
    assert high.se_used == pytest.approx((0.3 - 0.15) / BOOTSTRAP_Z)
    success = compare_point(
        cell("naive-mdp", 0.5, success_fraction=0.77, success_fraction_se=0.024), paper_point("naive-mdp", 0.5)
    )
    assert success.se_used == 0.024 and success.boot_lo is None
    table = format_table([row, success])
    assert "bootstrap 95%" in table and "0.012 … 0.062" in table


def test_rate_histogram_counts_the_episodes_that_never_braked_apart():
    h = rate_histogram([0.0, 0.0, 0.0, 4.0, 4.0, 12.0], bins=3)
    assert (h["n"], h["zero"]) == (6, 3)
    assert h["edges"] == [0.0, 4.0, 8.0, 12.0] and h["counts"] == [0, 2, 1]
    assert rate_histogram([0.0, 0.0]) == {"n": 2, "zero": 2, "edges": [], "counts": []}


BUDGET = dict(episodes=300, iterations=1000, depth=40, seed=40001)
BRAKES_1500 = Path("/work/data/brakes-1500.json")


def two_planner_reference() -> Reference:
    """The packaged Scenario 2 rows of Omniscient and the Naive MDP at λ 0.5 and 1 (the lead's 1500-episode run)."""
    rows = [
        {"planner": p.planner, "lam": p.lam, "rho": p.rho, "metric": p.metric, "value": p.value, "se": p.se, "n": p.n}
        for p in point_set("scenario2").points
        if p.planner in ("omniscient", "naive-mdp") and p.lam in (0.5, 1.0)
    ]
    return parse_reference(rows, name="brakes-1500")


def test_episodes_for_keeps_the_base_jobs_and_adds_the_larger_ones():
    """--points scenario2 --episodes-for omniscient:1500,naive-mdp:1500: the five six-planner jobs of 300 episodes
    (the same specs, so a store that ran them reuses them), plus one two-planner job of 1500 per λ, the same spec as
    `--reference <those rows> --episodes 1500`; given for every planner of a file, no 300-episode job is made."""
    ref = point_set("scenario2")
    more = parse_episodes_for(["omniscient:1500,naive-mdp:1500"], ref)
    assert more == {"omniscient": 1500, "naive-mdp": 1500}
    base = job_specs(ref, **BUDGET)
    specs = job_specs(ref, **BUDGET, episodes_for=more)
    assert [s.spec_hash() for s in specs if s.episodes == 300] == [s.spec_hash() for s in base]
    large = [s for s in specs if s.episodes == 1500]
    assert [s.lams for s in large] == [[lam] for lam in (0.5, 1.0, 2.0, 4.0, 8.0)]
    assert all(s.planners == ["omniscient", "naive-mdp"] for s in large)
    two = two_planner_reference()
    lead = job_specs(two, **(BUDGET | {"episodes": 1500}))
    assert [s.spec_hash() for s in large[:2]] == [s.spec_hash() for s in lead]
    assert [s.spec_hash() for s in job_specs(two, **BUDGET, episodes_for=more)] == [s.spec_hash() for s in lead]
    if BRAKES_1500.exists():  # the lead's reference file itself, where this machine has it
        from lanechange.jobs.reference import read_reference

        assert [s.spec_hash() for s in job_specs(read_reference(BRAKES_1500), **(BUDGET | {"episodes": 1500}))] == [
            s.spec_hash() for s in lead
        ]
    # The comparison reads a planner from the job of its own N only.
    assert measures(large[0], "naive-mdp", episodes=300, episodes_for=more)
    assert not measures(base[0], "naive-mdp", episodes=300, episodes_for=more)
    assert measures(base[0], "qmdp", episodes=300, episodes_for=more)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("naive-mdp", "expected PLANNER:N"),
        ("naive-mdp:0", "naive-mdp: N must be a whole number >= 1, got '0'"),
        ("naive-mdp:1.5", "N must be a whole number"),
        ("nope:10", "'nope' has no points in scenario2"),
        ("naive-mdp:10,naive-mdp:20", "naive-mdp is given twice"),
    ],
)
def test_a_bad_episodes_for_is_one_line_and_exit_2(tmp_path: Path, capsys, value: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_episodes_for([value], point_set("scenario2"))
    code = main(["fidelity", "--episodes-for", value, "--db", str(tmp_path / "f.sqlite")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("lanechange fidelity: error: --episodes-for: ")
    assert message in err and len(err.splitlines()) == 1


def test_episodes_for_runs_more_episodes_on_the_chosen_planner(tmp_path: Path, capsys) -> None:
    """A reference of the heuristic and the Naive MDP at λ = 1, ρ = 0: --episodes 2 --episodes-for heuristic:5 runs
    one job of both planners (2 episodes) and one of the heuristic (5); the heuristic's rows count 5, the other's 2,
    and a re-run runs nothing more."""
    ref = tmp_path / "two.json"
    points = [
        {"planner": planner, "lam": 1, "rho": 0, "metric": metric, "value": value, "se": 0.5}
        for planner in ("naive-mdp", "heuristic")
        for metric, value in (("success", 0.5), ("hard_brakes_per_km", 0.1))
    ]
    ref.write_text(json.dumps(points))
    db = str(tmp_path / "f.sqlite")
    run = ("--reference", str(ref), "--episodes", "2", "--episodes-for", "heuristic:5", "--iterations", "20",
           "--depth", "8", "--workers", "1", "--quiet", "--db", db, "--json")  # fmt: skip
    assert main(["fidelity", *run]) in (0, 1)
    out = json.loads(capsys.readouterr().out)
    assert out["episodes_for"] == {"heuristic": 5} and len(out["jobs"]) == 2
    assert {r["planner"]: r["n"] for r in out["rows"]} == {"naive-mdp": 2, "heuristic": 5}
    brakes = [r for r in out["rows"] if r["metric"] == "hard_brakes_per_km"]
    assert all(r["boot_lo"] is not None and r["boot_lo"] <= r["value"] <= r["boot_hi"] for r in brakes)
    assert main(["fidelity", *run]) in (0, 1)
    assert json.loads(capsys.readouterr().out)["jobs"] == out["jobs"]
