"""`lanechange fidelity --reference FILE` (issue 22 item 4): a hand-made reference file in JSON and in CSV (the λ = 0
studies' form), the cells it names run on the job queue and judged, and bad files refused in one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lanechange.cli.main import main
from lanechange.jobs.reference import ReferenceError, read_reference
from lanechange.jobs.store import Store

EPISODES = 4
RUN = ("--episodes", str(EPISODES), "--iterations", "20", "--depth", "8", "--workers", "1", "--quiet")


def fidelity(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str, str]:
    code = main(["fidelity", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_a_hand_made_reference_passes_one_point_and_fails_another(tmp_path: Path, capsys) -> None:
    """The heuristic at λ = 1, ρ = 0: a success of 0.5 ± 0.5 passes whatever was measured; 1000 hard brakes per km
    ± 0.001 fails.  A second run reads the finished job back and runs nothing."""
    ref = tmp_path / "mine.json"
    points = [
        {"planner": "heuristic", "lam": 1, "rho": 0, "metric": "success", "value": 0.5, "se": 0.5},
        {"planner": "heuristic", "lam": 1, "rho": 0, "metric": "hard_brakes_per_km", "value": 1000, "se": 0.001},
    ]
    ref.write_text(json.dumps({"source": "a made-up table", "points": points}))
    db = str(tmp_path / "f.sqlite")
    code, out, _ = fidelity(capsys, "--reference", str(ref), *RUN, "--db", db, "--json")
    assert code == 1
    res = json.loads(out)
    assert res["reference"] == str(ref) and res["source"] == "a made-up table" and res["points"] is None
    success, brakes = res["rows"]
    assert success["metric"] == "success" and success["passed"] and success["n"] == EPISODES
    assert brakes["metric"] == "hard_brakes_per_km" and not brakes["passed"] and brakes["z"] < -3
    assert res["failing"] == ["heuristic λ=1 ρ=0 ρ_plan=0 f=1 hard_brakes_per_km"]
    assert (res["n_points"], res["n_failed"]) == (2, 1)
    store = Store(db)
    (job,) = res["jobs"]
    assert store.job_spec(job).planners == ["heuristic"] and store.count_episodes(job) == EPISODES
    code, table, _ = fidelity(capsys, "--reference", str(ref), *RUN, "--db", db)
    assert code == 1 and store.count_episodes(job) == EPISODES and len(store.list_jobs()) == 1
    assert "heuristic" in table and " pass" in table and "FAIL" in table and "brk/km" in table
    assert f"fidelity {ref}: FAIL (1/2 points pass)" in table
    # The original's UCB rule (issue 22 item 6) is another search, so other jobs.
    code, out, _ = fidelity(capsys, "--reference", str(ref), *RUN, "--db", db, "--json", "--unvisited", "original")
    other = json.loads(out)
    assert other["unvisited"] == "original" and other["jobs"] != [job] and other["rows"][0]["n"] == EPISODES
    assert store.job_spec(other["jobs"][0]).unvisited == "original"


def test_a_lambda_zero_study_in_csv(tmp_path: Path, capsys) -> None:
    """The correlation-robustness form: λ = 0 (episodes end on brake / speed), world ρ 0.4, planning ρ 0, the
    lane-reached and safe-and-successful fractions given by n alone (their binomial SE)."""
    ref = tmp_path / "robust.csv"
    ref.write_text(
        "planner,lam,rho,plan_rho,expansion,terminate_unsafe,metric,value,se,n\n"
        "heuristic,0,0.4,0,1,true,lane_reached,0.5,0.5,\n"
        "heuristic,0,0.4,0,,,safe_success,0.5,,3\n"
    )
    db = str(tmp_path / "f.sqlite")
    code, out, _ = fidelity(capsys, "--reference", str(ref), *RUN, "--db", db, "--json")
    res = json.loads(out)
    lane, safe = res["rows"]
    assert (lane["metric"], safe["metric"]) == ("lane_reached", "safe_success")
    assert all(r["terminate_unsafe"] and (r["lam"], r["rho"], r["plan_rho"]) == (0.0, 0.4, 0.0) for r in res["rows"])
    assert safe["paper_n"] == 3 and safe["paper_se"] == pytest.approx((0.25 / 2) ** 0.5)  # binomial, n - 1 = 2
    assert lane["passed"] and code == (0 if safe["passed"] else 1)
    store = Store(db)
    (job,) = res["jobs"]
    spec = store.job_spec(job)
    assert (spec.lams, spec.rhos, spec.plan_rhos) == ([0.0], [0.4], [0.0])
    (cell,) = store.cells(job)
    assert cell["terminate_unsafe"] and store.count_episodes(job) == EPISODES
    _, table, _ = fidelity(capsys, "--reference", str(ref), *RUN, "--db", db)
    head = table.splitlines()[0]
    assert "ρ" in head and "ρ_plan" in head and " lane " in table and "safe+ok" in table


GOOD = "planner,lam,rho,metric,value,se\nheuristic,1,0,success,0.5,0.1\n"


@pytest.mark.parametrize(
    ("name", "text", "where"),
    [
        ("a.csv", GOOD + "nosuch,1,0,success,0.5,0.1\n", "row 2, planner: unknown planner 'nosuch'"),
        ("a.csv", GOOD + "heuristic,-1,0,success,0.5,0.1\n", "row 2, lam: must be in [0, 1e+06]"),
        ("a.csv", GOOD + "heuristic,2,1.5,success,0.5,0.1\n", "row 2, rho: must be in [0, 1]"),
        ("a.csv", GOOD + "heuristic,2,0,speed,0.5,0.1\n", "row 2, metric: unknown metric 'speed'"),
        ("a.csv", GOOD + "heuristic,2,0,success,1.5,0.1\n", "row 2, value: must be in [0, 1]"),
        ("a.csv", GOOD + "heuristic,2,0,success,x,0.1\n", "row 2, value: must be a number"),
        ("a.csv", GOOD + "heuristic,2,0,hard_brakes_per_km,0.5,\n", "row 2, se: missing"),
        ("a.csv", GOOD + "heuristic,2,0,success,0.5,-1\n", "row 2, se: must be >= 0"),
        ("a.csv", GOOD + "heuristic,1,0,success,0.6,0.1\n", "row 2, metric: success of this cell is already given"),
        ("a.csv", GOOD + "heuristic,2,0,success,0.5,0.1,9\n", "row 2, row: has more cells than the header has columns"),
        ("a.csv", "planner,lam,rho,metric,value,colour\n", "header, 'colour': unknown column"),
        ("a.json", '[{"planner": "heuristic", "lam": 1, "rho": 0, "value": 0.5, "se": 0.1}]', "row 1, metric: missing"),
        ("a.json", '[{"planner": "heuristic", "lam": 0, "rho": 0, "terminate_unsafe": false, "metric": "success", '
         '"value": 0.5, "se": 0.1}]', "row 1, terminate_unsafe: false is not measured here"),
        ("a.json", '[{"planner": "heuristic", "lam": 1, "rho": 0, "metric": "success", "value": 0.5, "n": 0.5}]',
         "row 1, n: must be a whole number >= 1"),
        ("a.json", '[{"planner": "heuristic", "lam": 1, "rho": 0, "metric": "success", "value": 0.5, "x": 1}]',
         "row 1, x: unknown field"),
        ("a.json", '[{"planner": "heuristic", "lam": 1, "rho": 0, "metric": "success", "value": 0.5}]',
         "row 1, se: missing"),
        ("a.json", "[1]", "row 1, row: must be an object"),
        ("a.json", '{"points": 3}', "a JSON reference is a list of points"),
        ("a.json", "{not json", "not JSON"),
        ("a.json", "[]", "no points"),
        ("a.txt", GOOD, "a reference file is .json or .csv"),
    ],
)  # fmt: skip
def test_a_bad_file_is_one_line_naming_the_row_and_field(tmp_path: Path, capsys, name, text, where) -> None:
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ReferenceError, match="^.*$") as err:
        read_reference(path)
    assert where in str(err.value)
    code, out, err_text = fidelity(capsys, "--reference", str(path), "--db", str(tmp_path / "f.sqlite"))
    lines = err_text.strip().splitlines()
    assert code == 2 and out == "" and len(lines) == 1 and where in lines[0] and "--reference" in lines[0]
    assert not (tmp_path / "f.sqlite").exists()  # refused before anything ran or was stored


def test_a_missing_file_and_both_sources_are_refused(tmp_path: Path, capsys) -> None:
    code, _, err = fidelity(capsys, "--reference", str(tmp_path / "none.json"))
    assert code == 2 and "cannot read" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit) as exc:
        main(["fidelity", "--points", "quick", "--reference", str(tmp_path / "none.json")])
    assert exc.value.code == 2
