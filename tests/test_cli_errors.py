"""One-line CLI errors (issue 19, D10): argparse's own errors without the usage block, `-inf` read as a value, an
empty comma-list item or an empty --db refused by name, --workers bounded by the CPU count unless forced, a Ray
address that is not Ray (issue 28 item 5)."""

from __future__ import annotations

import socket
import time

import pytest

from lanechange.cli.main import main
from lanechange.jobs.executors import cpu_count
from lanechange.jobs.spec import parse_spec
from lanechange.jobs.store import Store

RAY_CHECK_SLACK_S = 10.0  # the CLI's own start before the check (imports on a loaded machine): a bound, not a timing


def one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """Run the CLI; it must exit 2 with exactly one stderr line; that line."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "usage:" not in err, (code, err)
    return err


def test_argparse_errors_are_one_line(capsys):
    assert one_line_error(capsys, ["sweep", "--bogus"]) == "lanechange: error: unrecognized arguments: --bogus"
    err = one_line_error(capsys, ["sweep", "--episodes", "many"])
    assert err.startswith("lanechange sweep: error: argument --episodes: invalid int value")
    assert one_line_error(capsys, ["nope"]).startswith("lanechange: error: argument command: invalid choice")


def test_minus_inf_is_a_value_and_refused_by_its_bound(capsys, tmp_path):
    err = one_line_error(capsys, ["sweep", "--lams", "-inf", "--db", str(tmp_path / "j.sqlite")])
    assert "expected one argument" not in err and "lams" in err, err


def test_empty_items_and_paths_are_named(capsys, tmp_path):
    db = str(tmp_path / "j.sqlite")
    assert one_line_error(capsys, ["sweep", "--lams", "1,,2", "--db", db]) == (
        "lanechange sweep: error: --lams: item 2 of '1,,2' is empty"
    )
    err = one_line_error(capsys, ["sweep", "--db", ""])
    assert (
        err == "lanechange sweep: error: argument --db: the store path is empty; give a file such as data/jobs.sqlite"
    )
    err = one_line_error(capsys, ["sweep", "--workers", str(cpu_count() + 1), "--db", db])
    assert f"more than the {cpu_count()} CPUs" in err and "--force-workers" in err


def test_a_port_that_is_not_ray_fails_within_the_timeout_and_leaves_the_job_queued(capsys, tmp_path):
    """Issue 28 item 5: a --ray-address that accepts TCP but is not Ray hung past 100 s with --ray-timeout 30, and the
    job was already claimed; the check is a Ray handshake now, bounded by --ray-timeout, before any job is touched."""
    pytest.importorskip("ray")
    db = str(tmp_path / "j.sqlite")
    spec = {"planners": ["heuristic"], "lams": [1.0], "rhos": [0.0], "episodes": 2}
    with Store(db) as store:
        job_id = store.create_job(parse_spec(spec))
    grid = ["sweep", "--planners", "heuristic", "--lams", "1", "--rhos", "0", "--episodes", "2", "--db", db]
    with socket.socket() as listener:  # the kernel completes TCP connects to it; nothing ever answers
        listener.bind(("127.0.0.1", 0))
        listener.listen(16)
        address = f"127.0.0.1:{listener.getsockname()[1]}"
        started = time.monotonic()
        err = one_line_error(capsys, [*grid, "--backend", "ray", "--ray-address", address, "--ray-timeout", "5"])
        elapsed = time.monotonic() - started
    assert f"{address} accepts connections but did not answer as a Ray cluster within 5 s" in err, err
    assert elapsed < 5 + RAY_CHECK_SLACK_S, elapsed  # bounded by the timeout (plus start-up), not 100 s
    with Store(db) as store:
        assert store.status(job_id) == "queued" and store.count_episodes(job_id) == 0


def test_an_unreachable_ray_address_is_one_line_and_leaves_the_job_as_it_was(capsys, tmp_path):
    """D6: the address is checked (bounded by --ray-timeout) before the job is touched; a job from before stays."""
    pytest.importorskip("ray")
    db = str(tmp_path / "j.sqlite")
    grid = ["sweep", "--planners", "heuristic", "--lams", "1", "--rhos", "0", "--episodes", "2", "--db", db]
    with Store(db) as store:
        job_id = store.create_job(parse_spec({"planners": ["heuristic"], "lams": [1.0], "rhos": [0.0], "episodes": 2}))
    err = one_line_error(capsys, [*grid, "--backend", "ray", "--ray-address", "127.0.0.1:1", "--ray-timeout", "5"])
    assert err.startswith("lanechange sweep: error: cannot reach the Ray cluster at 127.0.0.1:1 within 5 s"), err
    assert "--ray-timeout must be > 0" in one_line_error(capsys, [*grid, "--backend", "ray", "--ray-timeout", "0"])
    with Store(db) as store:
        assert store.status(job_id) == "queued" and store.count_episodes(job_id) == 0
    assert main([*grid, "--workers", "1", "--json", "--quiet"]) == 0  # and it resumes on a working backend
    with Store(db) as store:
        assert store.status(job_id) == "done" and store.count_episodes(job_id) == 2
