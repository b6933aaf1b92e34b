"""`lanechange evaluate` (issue 11 §2): policies defined here run through the job queue on the sweeps' seeds, the
rows equal a sweep's, the report shows them beside a planner, and bad references fail in one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from lanechange.cli.main import main
from lanechange.core import params as P
from lanechange.core.gym_policies import run_policy_episode
from lanechange.jobs.policy import PolicyError, load_policy
from lanechange.jobs.spec import parse_spec
from lanechange.jobs.store import Store

KEEP = 4  # acc 0, keep lane
MODULE = Path(__file__).stem  # pytest puts tests/ on sys.path; spawned workers inherit it


def keep_or_brake(obs: np.ndarray, info: dict) -> int:
    """Drive straight at constant speed when allowed, else brake (a 'script' policy)."""
    return KEEP if info["action_mask"][KEEP] else P.BRAKE


class Counting:
    """A class policy: instantiated once per episode, so its step counter restarts."""

    def __init__(self) -> None:
        self.n = 0

    def __call__(self, obs: np.ndarray, info: dict) -> int:
        assert self.n == info["steps"]  # fresh per episode
        self.n += 1
        return keep_or_brake(obs, info)


NOT_CALLABLE = 3


def rows(db: Path, job_id: int) -> list[dict]:
    with Store(db) as store:
        return sorted(store.episodes(job_id), key=lambda r: (r["cell"], r["seed"]))


def run_json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_evaluate_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "jobs.sqlite"
    grid = ["--lams", "1", "--rhos", "0,1", "--episodes", "3", "--seed", "40", "--workers", "1", "--db", str(db)]
    out = run_json(
        capsys,
        ["evaluate", "--policy", f"{MODULE}:keep_or_brake", "--policy", f"{MODULE}:Counting"]
        + grid
        + ["--json", "--quiet", "--out", str(tmp_path / "report")],
    )
    assert out["status"] == "done" and out["episodes"] == 12 and out["failed"] == 0
    stored = rows(db, out["job_id"])
    assert len(stored) == 12
    for r in stored[:6]:  # cells 0, 1: keep_or_brake at ρ = 0, 1; the records are the env loop's
        want = run_policy_episode(keep_or_brake, r["seed"], r["planner"], rho=r["rho"], lam=1.0)
        for key in ("planner", "terminal", "steps", "distance", "hard_brakes", "unsafe", "min_speed", "seed"):
            assert r[key] == pytest.approx(want[key]) if isinstance(want[key], float) else r[key] == want[key]
    assert {r["seed"] for r in stored} == {40, 41, 42}
    cells = {(c["planner"], c["rho_sim"]): c for c in out["cells"]}
    assert set(cells) == {(f"policy:{MODULE}:{n}", rho) for n in ("keep_or_brake", "Counting") for rho in (0.0, 1.0)}
    # Both policies take the same actions, so their rows agree seed by seed.
    assert [r["steps"] for r in stored[:6]] == [r["steps"] for r in stored[6:]]
    summary = (tmp_path / "report" / "summary.md").read_text()
    assert summary.count(f"policy:{MODULE}:keep_or_brake") >= 2
    assert "iterations" not in summary and "depth" not in summary  # policies have no search budget (issue 30)

    # Run again (a finished job is never reused: the policy's code may have changed): the same rows.
    again = run_json(
        capsys,
        ["evaluate", "--policy", f"{MODULE}:keep_or_brake", "--policy", f"{MODULE}:Counting"]
        + grid
        + ["--json", "--quiet"],
    )
    assert again["job_id"] != out["job_id"] and again["ran"] == 12
    strip = ("job_id", "elapsed_s", "mean_plan_ms", "max_plan_ms", "cpu_s", "id", "created", "finished")
    assert [{k: v for k, v in r.items() if k not in strip} for r in rows(db, again["job_id"])] == [
        {k: v for k, v in r.items() if k not in strip} for r in stored
    ]


def test_heuristic_policy_rows_equal_the_heuristic_sweep(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "jobs.sqlite"
    grid = ["--lams", "1,4", "--rhos", "0.75", "--episodes", "4", "--seed", "7", "--workers", "1", "--db", str(db)]
    ev = run_json(
        capsys, ["evaluate", "--policy", "lanechange.core.gym_policies:heuristic", *grid, "--json", "--quiet"]
    )
    sw = run_json(capsys, ["sweep", "--planners", "heuristic", *grid, "--json", "--quiet"])
    a, b = rows(db, ev["job_id"]), rows(db, sw["job_id"])
    assert len(a) == len(b) == 8
    for x, y in zip(a, b, strict=True):
        for key in ("lam", "rho", "seed", "terminal", "steps", "distance", "hard_brakes", "unsafe", "min_speed"):
            assert x[key] == y[key], key
    for x, y in zip(ev["cells"], sw["cells"], strict=True):
        assert x["success_fraction"] == y["success_fraction"]
        assert x["hard_brakes_per_km"] == y["hard_brakes_per_km"]
    out = tmp_path / "report"
    assert (
        main(["report", "--job", str(sw["job_id"]), "--job", str(ev["job_id"]), "--out", str(out), "--db", str(db)])
        == 0
    )
    summary = (out / "summary.md").read_text()
    assert "policy:lanechange.core.gym_policies:heuristic" in summary and "| Heuristic |" in summary
    assert list(out.glob("pareto_unsafe_*.svg"))  # two λ: the Pareto front, the policy and the planner on it


def test_planner_policy_gets_the_jobs_budget() -> None:
    policy = load_policy("lanechange.core.gym_policies:pomcpow", iterations=25, depth=5)
    assert policy.settings.iterations == 25 and policy.settings.depth == 5


@pytest.mark.parametrize(
    ("ref", "message"),
    [
        ("no_colon", "of the form"),
        ("nonexistent_module_xyz:f", "cannot import"),
        (f"{MODULE}:missing", "has no attribute"),
        (f"{MODULE}:NOT_CALLABLE", "is not callable"),
    ],
)
def test_bad_references_fail_in_one_line(ref: str, message: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(PolicyError, match=message):
        load_policy(ref)
    assert main(["evaluate", "--policy", ref, "--episodes", "1", "--db", "unused.sqlite"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lanechange evaluate: error: --policy") and message in err and "\n" not in err


def test_bad_grid_names_the_field(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(["evaluate", "--policy", "lanechange.core.gym_policies:heuristic", "--rhos", "2", "--db", "x.sqlite"]) == 2
    )
    assert "rhos" in capsys.readouterr().err


def test_the_console_command_finds_a_module_in_the_current_directory(tmp_path: Path) -> None:
    (tmp_path / "my_agent.py").write_text("def act(obs, info):\n    return 9\n")  # always brake
    cmd = [
        str(Path(sys.executable).parent / "lanechange"),
        "evaluate",
        "--policy",
        "my_agent:act",
        "--rhos",
        "0",
        "--episodes",
        "2",
        "--workers",
        "1",
        "--db",
        "j.sqlite",
        "--json",
        "--quiet",
    ]
    res = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["episodes"] == 2 and out["cells"][0]["success_fraction"] == 0.0  # braking never reaches the lane


def test_only_the_cli_accepts_policy_references() -> None:
    """The HTTP service validates without allow_policies: a request can never make it import a module."""
    spec = {"planners": ["policy:os:system"], "episodes": 1}
    with pytest.raises(ValidationError, match="unknown planner 'policy:os:system'"):
        parse_spec(spec)
    assert parse_spec(spec, context={"allow_policies": True}).planners == ["policy:os:system"]


def test_the_service_answers_422_for_a_policy_name(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient
    from server_helpers import make_settings

    from lanechange.server.app import create_app

    with TestClient(create_app(make_settings(tmp_path))) as client:
        r = client.post("/api/jobs", json={"planners": [f"policy:{MODULE}:keep_or_brake"], "episodes": 1})
    assert r.status_code == 422 and "planners" in r.text and "unknown planner" in r.text
