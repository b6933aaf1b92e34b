"""Provenance (issue 22 item 5): every job records the code that ran it; resuming or reusing a job of other code is
refused in one line naming both codes unless asked (`--allow-other-code`, the API's `allow_other_code`); stores
written before provenance read as "unknown" and are other code."""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from server_helpers import make_settings

import lanechange
from lanechange.cli.main import main
from lanechange.jobs import provenance
from lanechange.jobs.aggregate import aggregate_job, cells_to_csv
from lanechange.jobs.spec import parse_spec
from lanechange.jobs.store import Store
from lanechange.server.app import create_app

OTHER_KERNELS = "0123456789abcdef"
SWEEP = ("sweep", "--planners", "heuristic", "--lams", "1", "--episodes", "2", "--workers", "1", "--quiet")


@pytest.fixture(autouse=True)
def fresh_code():
    """Every test starts and ends with this process's real code (provenance.current is cached)."""
    provenance.current.cache_clear()
    yield
    provenance.current.cache_clear()


def other_kernels(monkeypatch: pytest.MonkeyPatch) -> None:
    """Pretend a kernel source changed: this process's kernel hash becomes OTHER_KERNELS."""
    monkeypatch.setattr(provenance, "kernel_source_hash", lambda: OTHER_KERNELS)
    provenance.current.cache_clear()


def spec():
    return parse_spec({"planners": ["heuristic"], "lams": [1.0], "episodes": 2})


def test_every_job_records_the_code_that_made_it(tmp_path: Path) -> None:
    store = Store(tmp_path / "j.sqlite")
    job = store.get_job(store.create_job(spec()))
    now = provenance.current()
    assert now.version == lanechange.__version__ and len(now.kernels) == 16
    assert provenance.codes_of(job) == [now] and provenance.runs_here(job)
    (cell,) = aggregate_job(store, job["id"])
    assert (cell.code_version, cell.kernel_hash) == (now.version, now.kernels)
    header, row = cells_to_csv([cell]).splitlines()
    assert "code_version" in header.split(",") and now.kernels in row.split(",")


def test_resuming_a_job_of_other_code_is_refused_unless_asked(tmp_path: Path, monkeypatch, capsys) -> None:
    db = str(tmp_path / "j.sqlite")
    store = Store(db)
    job_id = store.create_job(spec())  # queued, made by this code
    made = provenance.current()
    other_kernels(monkeypatch)
    assert main([*SWEEP, "--db", db]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"job {job_id}" in line and made.kernels in line and OTHER_KERNELS in line and "--allow-other-code" in line
    assert store.count_episodes(job_id) == 0 and store.get_job(job_id)["status"] == "queued"
    assert main(["jobs", "resume", str(job_id), "--workers", "1", "--quiet", "--db", db]) == 2
    assert OTHER_KERNELS in capsys.readouterr().err
    assert main([*SWEEP, "--db", db, "--allow-other-code", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["job_id"] == job_id and out["episodes"] == 2  # the same job, resumed
    assert out["kernel_hash"] == f"{made.kernels},{OTHER_KERNELS}"  # it now holds both codes' episodes
    assert provenance.code_label(store.get_job(job_id)).count("lanechange") == 2


def test_reusing_a_finished_job_of_other_code_is_refused_unless_asked(tmp_path: Path, monkeypatch, capsys) -> None:
    db = str(tmp_path / "j.sqlite")
    ref = tmp_path / "ref.csv"
    ref.write_text("planner,lam,rho,metric,value,se\nheuristic,1,0,success,0.5,0.5\n")
    args = ["fidelity", "--reference", str(ref), "--episodes", "2", "--workers", "1", "--quiet", "--db", db]
    assert main([*args, "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    (job_id,) = first["jobs"]
    assert first["code"][str(job_id)]["kernel_hash"] == provenance.current().kernels
    other_kernels(monkeypatch)
    assert main(args) == 2
    assert OTHER_KERNELS in capsys.readouterr().err
    assert main([*args, "--allow-other-code", "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["jobs"] == [job_id] and again["rows"] == first["rows"]  # read back, not rerun
    assert Store(db).get_job(job_id)["kernel_hash"] != OTHER_KERNELS  # reading never rewrites the provenance


def test_a_store_from_before_provenance_reads_unknown_and_is_other_code(tmp_path: Path, capsys) -> None:
    """The columns are added to an existing file; its jobs read as "unknown" and are refused without the flag."""
    db = tmp_path / "old.sqlite"
    store = Store(db)
    job_id = store.create_job(spec())
    store.close()
    with sqlite3.connect(db) as conn:  # the file as the code before provenance wrote it
        conn.execute("ALTER TABLE jobs DROP COLUMN code_version")
        conn.execute("ALTER TABLE jobs DROP COLUMN kernel_hash")
    job = Store(db).get_job(job_id)
    assert provenance.code_fields(job) == {"code_version": "unknown", "kernel_hash": "unknown"}
    assert not provenance.runs_here(job)
    assert main([*SWEEP, "--db", str(db)]) == 2
    assert "lanechange unknown, kernels unknown" in capsys.readouterr().err


def test_the_api_answers_409_and_shows_the_provenance(tmp_path: Path, monkeypatch) -> None:
    settings = make_settings(tmp_path, start_jobs=True, job_backend="inline")
    body = {"planners": ["heuristic"], "lams": [1.0], "episodes": 2}
    with TestClient(create_app(settings)) as client:
        r = client.post("/api/jobs", json=body)
        assert r.status_code == 201, r.text
        job = r.json()
        made = provenance.current()
        assert (job["code_version"], job["kernel_hash"]) == (made.version, made.kernels)
        assert Store(settings.db_path).get_job(job["id"]) is not None
        deadline = time.monotonic() + 120
        while client.get(f"/api/jobs/{job['id']}").json()["status"] != "done":
            assert time.monotonic() < deadline, "the job did not finish"
            time.sleep(0.05)
        assert client.get(f"/api/jobs/{job['id']}").json()["kernel_hash"] == made.kernels
        r = client.post("/api/jobs", json={**body, "unvisited": "original"})  # the search setting: another job
        assert r.status_code == 201 and r.json()["spec"]["unvisited"] == "original" and r.json()["id"] != job["id"]
        assert client.post("/api/jobs", json={**body, "unvisited": "zero"}).status_code == 422
        other_kernels(monkeypatch)
        r = client.post("/api/jobs", json=body)  # the identical finished job would be returned: other code
        assert r.status_code == 409 and OTHER_KERNELS in r.json()["detail"] and made.kernels in r.json()["detail"]
        r = client.post("/api/jobs", json={**body, "allow_other_code": True})
        assert r.status_code == 200 and r.json()["existing"] and r.json()["id"] == job["id"]
        assert r.json()["kernel_hash"] == made.kernels
