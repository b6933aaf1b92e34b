"""Contract tests (TestClient) for the job endpoints: submit, list, status, events, cells, episodes, errors, cancel."""

from __future__ import annotations

import csv
import io
import json
import time

import pytest
from fastapi.testclient import TestClient
from server_helpers import make_settings

from lanechange.server.app import create_app

TINY = {"planners": ["heuristic"], "lams": [1.0, 2.0], "episodes": 3}
SLOW = {"planners": ["qmdp"], "lams": [1.0], "episodes": 20, "iterations": 100, "depth": 10}  # seconds per episode


@pytest.fixture
def client(tmp_path):
    """An app whose job runner executes episodes inline (no worker processes)."""
    settings = make_settings(tmp_path, start_jobs=True, job_backend="inline", events_interval=0.05)
    with TestClient(create_app(settings)) as c:
        yield c


def wait_done(client: TestClient, job_id: int, timeout: float = 60.0) -> dict:
    """Poll until the job is finished."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        job = client.get(f"/api/jobs/{job_id}").json()
        if job["status"] in ("done", "failed", "cancelled"):
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} did not finish: {job}")


def events(client: TestClient, job_id: int) -> list[tuple[str, dict]]:
    """All server-sent events of a job until the stream ends."""
    out, event = [], None
    with client.stream("GET", f"/api/jobs/{job_id}/events") as resp:
        assert resp.status_code == 200 and resp.headers["content-type"].startswith("text/event-stream")
        for line in resp.iter_lines():
            if line.startswith("event:"):
                event = line[6:].strip()
            elif line.startswith("data:"):
                out.append((event, json.loads(line[5:])))
    return out


def assert_field_error(r, field: str) -> None:
    """A 422 whose message and error list name `field`."""
    assert r.status_code == 422, r.text
    body = r.json()
    assert field in body["detail"] and any(e["field"] == field for e in body["errors"]), body


def test_submit_follow_and_fetch(client):
    r = client.post("/api/jobs", json=TINY)
    assert r.status_code == 201, r.text
    job = r.json()
    assert job["status"] in ("queued", "running") and job["total"] == 6 and job["cells"] == 2
    assert job["spec"]["planners"] == ["heuristic"] and job["resumed"] is False
    evs = events(client, job["id"])
    assert evs[-1][0] == "done" and evs[-1][1]["status"] == "done" and evs[-1][1]["done"] == 6
    assert all(e == "progress" for e, _ in evs[:-1])
    done = [d["done"] for _, d in evs]
    assert done == sorted(done)
    job = client.get(f"/api/jobs/{job['id']}").json()
    assert job["status"] == "done" and job["progress"] == 1.0 and job["finished_at"] is not None

    cells = client.get(f"/api/jobs/{job['id']}/cells").json()["cells"]
    assert [c["lam"] for c in cells] == [1.0, 2.0] and all(c["n"] == 3 for c in cells)
    assert {"success_fraction", "success_fraction_se", "hard_brakes_per_km", "hoeffding_68"} <= set(cells[0])
    assert {"hard_brakes_per_km_se", "hard_brakes_per_km_total", "hard_brakes_per_km_total_se"} <= set(cells[0])
    assert all(
        c["hard_brakes_per_km_boot_lo"] <= c["hard_brakes_per_km"] <= c["hard_brakes_per_km_boot_hi"] for c in cells
    )
    # The per-episode rates behind each cell's mean (issue 32 item 4): the zero bar and the braking episodes' bins.
    hists = client.get(f"/api/jobs/{job['id']}/brake-histograms").json()
    assert hists["id"] == job["id"] and [h["cell"] for h in hists["cells"]] == [0, 1]
    for h, c in zip(hists["cells"], cells, strict=True):
        assert (
            h["n"] == 3 and h["zero"] + sum(h["counts"]) == 3 and (h["planner"], h["lam"]) == (c["planner"], c["lam"])
        )
        assert len(h["edges"]) == (len(h["counts"]) + 1 if h["counts"] else 0)
    assert client.get("/api/jobs/999999/brake-histograms").status_code == 404
    r = client.get(f"/api/jobs/{job['id']}/cells", params={"format": "csv"})
    assert r.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert len(rows) == 2 and rows[0]["planner"] == "heuristic"

    eps = client.get(f"/api/jobs/{job['id']}/episodes").json()
    assert eps["total"] == 6 and len(eps["rows"]) == 6
    assert [(e["cell"], e["episode"]) for e in eps["rows"]] == [(c, k) for c in range(2) for k in range(3)]
    assert [e["seed"] for e in eps["rows"][:3]] == [0, 1, 2]  # seed base + k in every cell
    page = client.get(f"/api/jobs/{job['id']}/episodes", params={"offset": 2, "limit": 2, "cell": 0}).json()
    assert [(e["cell"], e["episode"]) for e in page["rows"]] == [(0, 2)]
    r = client.get(f"/api/jobs/{job['id']}/episodes", params={"format": "csv"})
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert len(rows) == 6 and {"terminal", "hard_brakes", "min_speed", "mean_plan_ms"} <= set(rows[0])
    assert client.get(f"/api/jobs/{job['id']}/errors").json()["errors"] == []

    plots = client.get(f"/api/jobs/{job['id']}/plots").json()["plots"]
    names = [p["name"] for p in plots]
    assert "pareto_unsafe_rho0" in names and "pareto_brakes_rho0" in names
    r = client.get(plots[0]["svg"])
    assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg+xml")
    assert b"<svg" in r.content and b"curve-heuristic" in r.content
    r = client.get(f"/api/jobs/{job['id']}/plots/pareto_unsafe_rho0.png")
    assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n"
    r = client.get(f"/api/jobs/{job['id']}/plots/nope.svg")
    assert r.status_code == 404 and "pareto_unsafe_rho0" in r.json()["detail"]

    listed = client.get("/api/jobs").json()["jobs"]
    assert [j["id"] for j in listed] == [job["id"]]
    assert client.get("/api/jobs", params={"status": "done"}).json()["jobs"][0]["id"] == job["id"]
    assert client.get("/api/jobs", params={"status": "queued"}).json()["jobs"] == []


def test_identical_unfinished_spec_resumes(client):
    first = client.post("/api/jobs", json=SLOW).json()
    assert client.delete(f"/api/jobs/{first['id']}").json()["status"] == "cancelled"
    again = client.post("/api/jobs", json=SLOW)
    assert again.status_code == 200 and again.json()["resumed"] is True and again.json()["id"] == first["id"]
    assert again.json()["status"] in ("queued", "running")
    client.delete(f"/api/jobs/{first['id']}")
    assert wait_done(client, first["id"])["status"] == "cancelled"


def test_cancel(client):
    job = client.post("/api/jobs", json=SLOW).json()
    r = client.delete(f"/api/jobs/{job['id']}")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    final = wait_done(client, job["id"])
    assert final["status"] == "cancelled" and final["done"] < 20
    assert client.delete(f"/api/jobs/{job['id']}").status_code == 200  # idempotent
    done = client.post("/api/jobs", json=TINY).json()
    wait_done(client, done["id"])
    r = client.delete(f"/api/jobs/{done['id']}")
    assert r.status_code == 409 and "done" in r.json()["detail"]


def test_failing_episode_is_recorded(client, monkeypatch):
    monkeypatch.setenv("LANECHANGE_FAULT_SEEDS", "1")
    job = client.post("/api/jobs", json=TINY).json()
    final = wait_done(client, job["id"])
    assert final["status"] == "done" and final["done"] == 4 and final["failed"] == 2
    errors = client.get(f"/api/jobs/{job['id']}/errors").json()["errors"]
    assert len(errors) == 2 and all(e["seed"] == 1 and "Traceback" in e["traceback"] for e in errors)


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"planners": ["nope"]}, "planners"),
        ({"planners": []}, "planners"),
        ({"lams": [-1]}, "lams"),
        ({"lams": []}, "lams"),
        ({"rhos": [1.5]}, "rhos"),
        ({"plan_rhos": [-0.5]}, "plan_rhos"),
        ({"expansions": [0]}, "expansions"),
        ({"episodes": 0}, "episodes"),
        ({"episodes": 10**6}, "episodes"),  # over the server's max_job_episodes
        ({"seed": -1}, "seed"),
        ({"iterations": 0}, "iterations"),
        ({"iterations": 6000}, "iterations"),  # over the server's max_iterations
        ({"depth": 101}, "depth"),
        ({"study": "nope"}, "study"),
        ({"bogus": 1}, "bogus"),
    ],
)
def test_submit_bad_spec_names_field(client, body, field):
    assert_field_error(client.post("/api/jobs", json={**TINY, **body}), field)


def test_unknown_job_404(client):
    for path in ["", "/cells", "/episodes", "/errors", "/events", "/plots", "/plots/pareto.svg", "/plots/x.png"]:
        for jid in ["999", "abc", "-1", "1" * 30]:
            r = client.get(f"/api/jobs/{jid}{path}")
            assert r.status_code == 404, (path, jid, r.text)
            assert "not found" in r.json()["detail"]
    assert client.delete("/api/jobs/999").status_code == 404


def test_bad_query_params(client):
    job = client.post("/api/jobs", json=TINY).json()
    assert_field_error(client.get(f"/api/jobs/{job['id']}/cells", params={"format": "xml"}), "format")
    assert_field_error(client.get(f"/api/jobs/{job['id']}/episodes", params={"limit": 0}), "limit")
    assert_field_error(client.get(f"/api/jobs/{job['id']}/episodes", params={"cell": -1}), "cell")
    assert_field_error(client.get("/api/jobs", params={"status": "sleeping"}), "status")


def test_auth_on_for_job_mutations(tmp_path):
    settings = make_settings(tmp_path, start_jobs=True, job_backend="inline", api_key="k")
    with TestClient(create_app(settings)) as c:
        assert c.post("/api/jobs", json=TINY).status_code == 401
        r = c.post("/api/jobs", json=TINY, headers={"X-API-Key": "k"})
        assert r.status_code == 201
        jid = r.json()["id"]
        assert c.get(f"/api/jobs/{jid}").status_code == 200
        assert c.delete(f"/api/jobs/{jid}", headers={"X-API-Key": "nope"}).status_code == 401


def test_jobs_unavailable_without_runner(tmp_path):
    with TestClient(create_app(make_settings(tmp_path))) as c:
        r = c.post("/api/jobs", json=TINY)
        assert r.status_code == 503 and "runner" in r.json()["detail"] or "store" in r.json()["detail"]
        assert c.get("/api/jobs").status_code == 503
