"""Contract tests (TestClient, inline job runner) for a job's episode table: filters, sorting, paging, and opening one
stored episode again with the job's exact configuration (same trajectory: SPEC §8 common random numbers)."""

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient
from server_helpers import make_settings

from lanechange.server.app import create_app

# At λ = 0 (no termination on unsafe: terminate_unsafe follows the study, custom here) the omniscient planner's
# episodes are mostly unsafe and successful, the heuristic's mostly safe and failed: two cells of 8 with both sides.
JOB = {"planners": ["omniscient", "heuristic"], "lams": [0.0], "episodes": 8, "seed": 11, "iterations": 20, "depth": 10}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    settings = make_settings(tmp_path_factory.mktemp("je"), start_jobs=True, job_backend="inline")
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture(scope="module")
def job(client):
    job = client.post("/api/jobs", json=JOB).json()
    deadline = time.time() + 120
    while client.get(f"/api/jobs/{job['id']}").json()["status"] != "done":
        assert time.time() < deadline, "the job did not finish"
        time.sleep(0.05)
    return job


def rows(client, job, **params) -> dict:
    r = client.get(f"/api/jobs/{job['id']}/episodes", params=params)
    assert r.status_code == 200, r.text
    return r.json()


def test_filters_keep_exactly_the_matching_rows(client, job):
    every = rows(client, job)["rows"]
    assert len(every) == 16
    for key, value in (("unsafe", True), ("unsafe", False), ("success", False), ("success", True)):
        out = rows(client, job, **{key: str(value).lower()})
        want = [(r["cell"], r["episode"]) for r in every if r[key] is value]
        assert [(r["cell"], r["episode"]) for r in out["rows"]] == want
        assert out["total"] == len(want)
    assert 0 < sum(r["unsafe"] for r in every) < 16  # the filters had something to drop on both sides
    assert 0 < sum(r["success"] for r in every) < 16
    terminal = every[0]["terminal"]
    out = rows(client, job, terminal=terminal, cell=1)
    assert out["rows"] and all(r["terminal"] == terminal and r["cell"] == 1 for r in out["rows"])
    assert out["total"] == sum(r["terminal"] == terminal and r["cell"] == 1 for r in every)


def test_sort_and_page(client, job):
    out = rows(client, job, sort="steps", order="desc")["rows"]
    assert [r["steps"] for r in out] == sorted((r["steps"] for r in out), reverse=True)
    page = rows(client, job, sort="steps", order="desc", offset=3, limit=4)
    assert [(r["cell"], r["episode"]) for r in page["rows"]] == [(r["cell"], r["episode"]) for r in out[3:7]]
    assert page["total"] == 16 and page["offset"] == 3
    csv = client.get(f"/api/jobs/{job['id']}/episodes", params={"format": "csv", "unsafe": "true"}).text
    assert csv.count("\n") == 1 + rows(client, job, unsafe="true")["total"]


@pytest.mark.parametrize(("param", "value"), [("terminal", "crash"), ("sort", "nope"), ("unsafe", "maybe")])
def test_bad_filters_name_the_parameter(client, job, param, value):
    r = client.get(f"/api/jobs/{job['id']}/episodes", params={param: value})
    assert r.status_code == 422 and param in r.json()["detail"], r.text


def test_openapi_lists_the_filters(client):
    op = client.get("/openapi.json").json()["paths"]["/api/jobs/{job_id}/episodes"]["get"]
    names = {p["name"] for p in op["parameters"]}
    assert {"unsafe", "success", "terminal", "sort", "order", "cell", "offset", "limit"} <= names


def test_a_stored_episode_replays_exactly_in_the_inspector(client, job):
    row = rows(client, job, unsafe="true", limit=1)["rows"][0]
    r = client.get(f"/api/jobs/{job['id']}/episodes/{row['cell']}/{row['episode']}")
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["row"]["seed"] == row["seed"] == JOB["seed"] + row["episode"]
    body = out["create"]
    assert body["planner"] == row["planner"] and body["lam"] == row["lam"] and body["seed"] == row["seed"]
    assert body["settings"]["iterations"] == row["iterations"] == 20 and body["settings"]["depth"] == row["depth"]
    ep = client.post("/api/episodes", json=body).json()
    done = False
    while not done:
        done = client.post(f"/api/episodes/{ep['id']}/step", json={"n": 50}).json()["done"]
    rec = client.get(f"/api/episodes/{ep['id']}").json()["record"]
    for key in ("steps", "terminal", "hard_brakes", "unsafe", "distance", "min_speed"):
        assert rec[key] == pytest.approx(row[key]), key


def test_episode_outside_the_grid_is_404(client, job):
    assert client.get(f"/api/jobs/{job['id']}/episodes/2/0").status_code == 404
    assert client.get(f"/api/jobs/{job['id']}/episodes/0/8").status_code == 404
    assert client.get(f"/api/jobs/{job['id']}/episodes/0/8/recording.rrd").status_code == 404


def test_resubmitting_a_finished_spec_returns_that_job(client, job):
    again = client.post("/api/jobs", json=JOB)
    assert again.status_code == 200, again.text
    out = again.json()
    assert out["id"] == job["id"] and out["existing"] is True and out["resumed"] is False
    assert out["status"] == "done"
    forced = client.post("/api/jobs", json={**JOB, "force": True})
    assert forced.status_code == 201 and forced.json()["id"] != job["id"] and forced.json()["existing"] is False


def test_label_and_delete_a_job(client):
    small = {"planners": ["heuristic"], "lams": [3.0], "episodes": 1}
    jid = client.post("/api/jobs", json=small).json()["id"]
    deadline = time.time() + 60
    while client.get(f"/api/jobs/{jid}").json()["status"] != "done":
        assert time.time() < deadline
        time.sleep(0.05)
    r = client.patch(f"/api/jobs/{jid}", json={"label": "  first try  "})
    assert r.status_code == 200 and r.json()["label"] == "first try"
    assert client.get(f"/api/jobs/{jid}").json()["label"] == "first try"
    listed = {j["id"]: j for j in client.get("/api/jobs").json()["jobs"]}
    assert listed[jid]["label"] == "first try" and listed[jid]["spec"]["lams"] == [3.0]
    too_long = client.patch(f"/api/jobs/{jid}", json={"label": "x" * 201})
    assert too_long.status_code == 422 and "label" in too_long.json()["detail"]
    assert client.patch(f"/api/jobs/{jid}", json={"label": ""}).json()["label"] is None
    gone = client.delete(f"/api/jobs/{jid}", params={"purge": "true"})
    assert gone.status_code == 200 and gone.json()["deleted"] is True
    assert client.get(f"/api/jobs/{jid}").status_code == 404
    assert client.get(f"/api/jobs/{jid}/episodes").status_code == 404
    assert client.delete(f"/api/jobs/{jid}", params={"purge": "true"}).status_code == 404


def test_planner_filter_and_sorting_by_every_table_column(client, job):
    """The browser's episode table filters by planner and sorts by each of its columns (issue 21 item 3)."""
    every = rows(client, job)["rows"]
    out = rows(client, job, planner="heuristic")
    assert out["rows"] and all(r["planner"] == "heuristic" for r in out["rows"])
    assert out["total"] == sum(r["planner"] == "heuristic" for r in every)
    assert rows(client, job, planner="no-such-planner")["total"] == 0
    for key in ("planner", "lam", "rho", "success"):
        got = [r[key] for r in rows(client, job, sort=key, order="desc")["rows"]]
        assert got == sorted(got, reverse=True), key
    r = client.get(f"/api/jobs/{job['id']}/episodes", params={"planner": "x" * 65})
    assert r.status_code == 422 and r.json()["errors"][0]["field"].endswith("planner")
