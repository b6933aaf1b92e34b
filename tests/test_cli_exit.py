"""Exit codes of `lanechange evaluate` / `sweep` (issue 18 item 5): any raised episode makes the run exit 1, and its
last line names the command that shows the errors, which then does."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lanechange.cli.main import main

MODULE = Path(__file__).stem  # pytest puts tests/ on sys.path; spawned workers inherit it
KEEP = 4  # acc 0, keep lane
BRAKE = 0


class OddSeedError(RuntimeError):
    """What the policy below raises."""


def raises_on_odd_seeds(obs: np.ndarray, info: dict) -> int:
    """A policy that fails its episodes of odd seed at their first step, and drives the others."""
    if info["seed"] % 2:
        raise OddSeedError(f"seed {info['seed']} refused")
    return KEEP if info["action_mask"][KEEP] else BRAKE


def _argv(db: Path, *extra: str) -> list[str]:
    ref = f"{MODULE}:raises_on_odd_seeds"
    grid = ["--lams", "1", "--rhos", "0", "--episodes", "2", "--seed", "0", "--workers", "1", "--quiet"]
    return ["evaluate", "--policy", ref, *grid, "--db", str(db), *extra]


def test_a_raised_episode_exits_1_naming_the_errors_command(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    db = tmp_path / "jobs.sqlite"
    assert main(_argv(db)) == 1
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("1 episode raised: `lanechange jobs show ")
    command = last.split("`")[1].split()
    assert command[:2] == ["lanechange", "jobs"] and "--errors" in command and str(db) in command

    assert main(command[1:] + ["--json"]) == 0  # the named command works, and shows the error
    shown = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(shown["errors"]) == 1 and "OddSeedError" in json.dumps(shown["errors"])

    assert main(_argv(db, "--json")) == 1  # resumed: nothing left to run, still one raised episode
    captured = capsys.readouterr()
    assert json.loads(captured.out.strip().splitlines()[-1])["failed"] == 1
    assert captured.err.strip().splitlines()[-1].startswith("1 episode raised: `lanechange jobs show ")
