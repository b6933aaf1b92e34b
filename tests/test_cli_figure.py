"""`lanechange figure` (issue 29 item 4): a step's scene and an episode's time-series as SVG and 300-dpi PNG with
--json, a job's result plots, and one-line errors (exit 2) for bad input."""

from __future__ import annotations

import json

import pytest
from test_cli_errors import one_line_error

from lanechange.cli.main import main

FAST = ["--iterations", "30", "--depth", "10", "--seed", "1"]


def written(capsys: pytest.CaptureFixture[str], argv: list[str]) -> list[dict]:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)["figures"]


def test_scene_and_timeseries_as_svg_and_print_png(capsys, tmp_path):
    from PIL import Image

    (scene,) = written(capsys, ["figure", "scene", *FAST, "--step", "2", "--out", str(tmp_path), "--json"])
    svg = open(scene["svg"]).read()
    assert scene["name"].endswith("step2_scene") and "<svg" in svg and "across the road" in svg and "ego " in svg
    with Image.open(scene["png"]) as im:
        assert scene["dpi"] == 300 and im.size[0] > 2000
    (ts,) = written(capsys, ["figure", "timeseries", *FAST, "--step", "3", "--out", str(tmp_path), "--json"])
    assert "plan time (ms)" in open(ts["svg"]).read()


def test_result_plots_of_a_job(capsys, tmp_path):
    db = tmp_path / "j.sqlite"
    sweep = [
        "sweep",
        "--planners",
        "heuristic",
        "--lams",
        "0.5,2",
        "--episodes",
        "1",
        "--db",
        str(db),
        "--json",
        "--workers",
        "1",
    ]
    assert main(sweep) == 0
    job = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["job_id"]
    figs = written(capsys, ["figure", "result", "--job", str(job), "--db", str(db), "--out", str(tmp_path), "--json"])
    assert {f["name"] for f in figs} >= {f"job{job}_pareto_unsafe_rho0", f"job{job}_pareto_brakes_rho0"}


def test_bad_input_is_one_line(capsys, tmp_path):
    out = ["--out", str(tmp_path)]
    assert "--range" in one_line_error(capsys, ["figure", "scene", "--range", "5", *out])
    assert "--step" in one_line_error(capsys, ["figure", "scene", "--step", "-1", *out])
    assert "--job" in one_line_error(capsys, ["figure", "result", *out, "--db", str(tmp_path / "j.sqlite")])
    assert "planner" in one_line_error(capsys, ["figure", "scene", "--planner", "nope", *out])
