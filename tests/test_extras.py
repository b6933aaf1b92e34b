"""The lean install's extras (issue 30 item 6): pyproject.toml and lanechange.extras agree, and each command whose
extra is missing stops at once with one line naming it (exit 2).  "Missing" is made real in a fresh interpreter
where the extra's modules cannot be found (importlib's finder answers None for them, as in a base install)."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import pytest
from server_helpers import REPO

from lanechange.extras import EXTRAS

RUN_HIDDEN = """
import importlib.util as u, sys
hidden = set(sys.argv[1].split(","))
real = u.find_spec
u.find_spec = lambda name, *a, **k: None if name.split(".")[0] in hidden else real(name, *a, **k)
from lanechange.cli.main import main
sys.exit(main(sys.argv[2:]))
"""


def test_every_optional_dependency_group_is_an_extra_the_code_knows() -> None:
    groups = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert set(groups) - {"all", "dev"} == set(EXTRAS)
    assert groups["all"] == [f"lanechange[{','.join(['serve', 'record', 'ray', 'human', 'plots'])}]"]
    assert "lanechange[all]" in groups["dev"]
    base = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    heavy = ("fastapi", "uvicorn", "viser", "rerun-sdk", "ray", "matplotlib", "pygame-ce", "torch")
    assert not [d for d in base if d.split("==")[0] in heavy]


@pytest.mark.parametrize(
    ("extra", "argv"),
    [
        ("serve", ["serve", "--port", "0"]),
        ("record", ["record", "--out", "x.rrd"]),
        ("serve", ["figure", "scene", "--out", "f"]),
        ("plots", ["report", "--all", "--out", "r"]),
        ("plots", ["evaluate", "--policy", "lanechange.core.gym_policies:heuristic", "--out", "r"]),
    ],
    ids=lambda v: v if isinstance(v, str) else v[0],
)
def test_a_command_without_its_extra_says_which_to_install(extra: str, argv: list[str], tmp_path) -> None:
    hidden = ",".join(EXTRAS[extra][:1])  # one module of the extra is enough to be missing
    done = subprocess.run(
        [sys.executable, "-c", RUN_HIDDEN, hidden, *argv], capture_output=True, text=True, cwd=tmp_path, timeout=300
    )
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr[-2000:]
    assert lines[0].startswith(f"lanechange {argv[0]}: error: ") and lines[0].endswith(f"'lanechange[{extra}]'")
    assert f"needs the '{extra}' extra ({EXTRAS[extra][0]} not installed)" in lines[0]
    assert not any(tmp_path.iterdir())  # stopped before doing anything: no store, no report


def test_the_ray_backend_without_ray_names_its_extra(tmp_path) -> None:
    done = subprocess.run(
        [sys.executable, "-c", RUN_HIDDEN, "ray", "sweep", "--planners", "heuristic", "--backend", "ray"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert done.returncode == 2 and done.stderr.strip().splitlines() == [
        "lanechange sweep: error: --backend ray needs the 'ray' extra (ray not installed): "
        "pip install 'lanechange[ray]'"
    ], done.stderr
