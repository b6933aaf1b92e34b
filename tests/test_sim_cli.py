"""`lanechange simulate`, `episode` and `bench` (issue 2 items 7, 8): output keys, safety counters, bad arguments."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lanechange.cli.main import main

SIM_KEYS = {
    "episodes",
    "success_fraction",
    "unsafe_fraction",
    "hard_brakes_per_km",
    "hard_brakes_per_km_total",
    "mean_steps",
    "crashes",
    "lane_change_reversals",
    "seconds",
}
BENCH_KEYS = {
    "rollout_step_us",
    "python_step_us",
    "batch5000_ms_1thread",
    "batch5000_ms_all_threads",
    "oracle_step_us",
    "speedup_vs_oracle",
    "heuristic_episode_ms",
}


def run_cli(capsys, *argv):
    """(exit code, stdout, stderr) of `lanechange ARGV` run in-process."""
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("policy", ["heuristic", "keep-lane"])
def test_simulate_json(capsys, policy):
    args = ["simulate", "--policy", policy, "--rho", "0.75", "--episodes", "30", "--seed", "4", "--json"]
    code, out, err = run_cli(capsys, *args)
    assert code == 0 and err == ""
    res = json.loads(out)
    assert SIM_KEYS <= res.keys()
    assert res["episodes"] == 30 and res["crashes"] == 0 and res["lane_change_reversals"] == 0
    assert 0.0 <= res["success_fraction"] <= 1.0 and 0.0 <= res["unsafe_fraction"] <= 1.0
    assert res["hard_brakes_per_km"] >= 0.0 and res["mean_steps"] >= 1 and res["seconds"] > 0
    if policy == "keep-lane":
        assert res["success_fraction"] == 0.0  # it never leaves lane 1
    again = json.loads(run_cli(capsys, *args)[1])
    assert {k: v for k, v in again.items() if k != "seconds"} == {k: v for k, v in res.items() if k != "seconds"}


def test_simulate_options_change_the_run(capsys):
    base = ["simulate", "--policy", "heuristic", "--episodes", "20", "--seed", "0", "--json"]
    a = json.loads(run_cli(capsys, *base, "--rho", "0")[1])
    b = json.loads(run_cli(capsys, *base, "--rho", "0", "--lam", "0", "--terminate-unsafe", "--expansion", "1.5")[1])
    assert b["lam"] == 0.0 and b["terminate_unsafe"] and b["expansion"] == 1.5
    assert a != b


def test_simulate_progress_bar_without_json(capsys):
    code, out, err = run_cli(
        capsys, "simulate", "--policy", "heuristic", "--rho", "1", "--episodes", "3", "--seed", "0"
    )
    assert code == 0 and "crashes 0" in out and "3/3" in err


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("--rho", "1.5"), "--rho must be in [0, 1]"),
        (("--rho", "-0.2"), "--rho must be in [0, 1]"),
        (("--episodes", "0"), "--episodes must be >= 1"),
        (("--expansion", "0"), "--expansion must be in [0.01, 10], got 0"),
        (("--expansion", "-1"), "--expansion must be in [0.01, 10], got -1"),
        (("--policy", "random"), "unknown policy 'random'"),
        (("--rho", "abc"), "invalid float value"),
    ],
)
def test_simulate_bad_arguments(capsys, change, message):
    args = {"--policy": "heuristic", "--rho": "0.5", "--episodes": "2", "--seed": "0"}
    args[change[0]] = change[1]
    code, out, err = run_cli(capsys, "simulate", *[x for kv in args.items() for x in kv], "--json")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and message in err and err.startswith("lanechange simulate: error:")


def test_simulate_missing_argument_is_one_line(capsys):
    code, _, err = run_cli(capsys, "simulate", "--policy", "heuristic", "--episodes", "2", "--seed", "0")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--rho" in err
    assert err.startswith("lanechange simulate: error: the following arguments are required: --rho")
    # The shared parser (cli.errors.OneLineParser, issue 19 D10): -inf is a value, refused by its bound in one line.
    code, _, err = run_cli(
        capsys, "simulate", "--policy", "heuristic", "--rho", "0", "--lam", "-inf", "--episodes", "1", "--seed", "0"
    )
    assert code == 2 and err.strip().startswith("lanechange simulate: error: --lam ") and "inf" in err, err


def test_console_exit_code_through_a_process():
    """The installed `lanechange` console script (or its entry point) exits with 2 and a one-line message."""
    script = Path(sys.executable).with_name("lanechange")
    entry = (
        [str(script)]
        if script.exists()
        else [sys.executable, "-c", "import sys; from cli.main import main; sys.exit(main())"]
    )
    proc = subprocess.run(
        [*entry, "simulate", "--policy", "x", "--rho", "0", "--episodes", "1", "--seed", "0"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert (
        proc.returncode == 2
        and proc.stderr.strip() == "lanechange simulate: error: unknown policy 'x' (choose from heuristic, keep-lane)"
    )


def test_bench_sim_quick_json(capsys):
    code, out, err = run_cli(capsys, "bench", "sim", "--quick", "--json")
    assert code == 0
    res = json.loads(out)
    assert set(res) == BENCH_KEYS
    assert all(v > 0 for v in res.values())
    assert res["speedup_vs_oracle"] > 5  # compiled beats pure Python by far


def test_bench_sim_peer_that_fails_is_skipped(capsys):
    code, out, err = run_cli(capsys, "bench", "sim", "--quick", "--json", "--peer", sys.executable + "-missing")
    assert code == 0 and json.loads(out)["peer_vehicle_steps_ratio"] is None and "peer skipped" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("bench", "nope"), "unknown benchmark 'nope'"),
        (("bench", "plan", "--peer", "python3"), "--peer applies"),
        (("bench", "sim", "--groups", "simulator"), "--groups applies to `bench compile` only"),
        (("bench", "compile", "--groups", "simulator,nope"), "--groups: unknown group nope (choose from simulator,"),
        (("bench", "compare"), "--against: name at least one commit"),
        (("bench", "compare", "--against", "no-such-commit"), "--against: 'no-such-commit' is not a commit of"),
        (("bench", "compare", "--against", "HEAD", "--what", "rollout,nope"), "--what: unknown measurement nope"),
        (("bench", "compare", "--against", "HEAD", "--rounds", "0"), "--rounds and --seeds must be at least 1"),
        (("bench", "plan", "--against", "HEAD"), "--against applies to `bench compare` only"),
        (("bench", "sim", "--rounds", "2"), "--rounds applies to `bench compare` only"),
    ],
)
def test_bench_bad_arguments(capsys, argv, message):
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--planner", "nope"], "--planner: unknown planner 'nope'"),
        (["--rho", "1.5"], "--rho must be in [0, 1]"),
        (["--plan-rho", "-0.1"], "--plan-rho must be in [0, 1]"),
        (["--expansion", "0"], "--expansion must be in [0.01, 10], got 0"),
        (["--seed", "-1"], "--seed must be in [0, "),
        (["--iterations", "0"], "--iterations must be in [1, 1000000], got 0"),
    ],
)
def test_episode_cli_rejects_bad_values(argv: list[str], message: str, capsys: pytest.CaptureFixture) -> None:
    assert main(["episode", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_episode_cli_json(capsys: pytest.CaptureFixture) -> None:
    assert main(["episode", "--planner", "qmdp", "--iterations", "30", "--depth", "8", "--seed", "2", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    keys = {"planner", "terminal", "success", "steps", "distance", "hard_brakes", "unsafe", "min_speed"}
    assert keys | {"mean_plan_ms", "max_plan_ms", "iterations"} <= set(rec)
    assert rec["planner"] == "qmdp" and rec["iterations"] == 30
