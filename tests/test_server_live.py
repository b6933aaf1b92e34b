"""A real `lanechange serve` process on a free loopback port: episodes, the WebSocket stream, a job from submit to
plot over SSE, auth, and a restart in the middle of a job (crash and graceful) with no lost or repeated rows."""

from __future__ import annotations

import csv
import io
import json
import signal
import sqlite3
import time

import httpx
import pytest
from server_helpers import FAST, LiveServer, sse_events
from websockets.sync.client import connect


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """One server (auth off) for the read-mostly tests of this module."""
    db = tmp_path_factory.mktemp("live") / "jobs.sqlite"
    with LiveServer(db) as s:
        yield s


def test_binds_loopback_and_serves_ui_and_docs(server):
    with httpx.Client(base_url=server.url) as c:
        assert c.get("/health").json()["jobs_runner"] is True
        assert c.get("/docs").status_code == 200
        assert c.get("/").status_code == 200
        assert "/api/episodes" in c.get("/openapi.json").json()["paths"]


def test_episode_create_and_step(server):
    with httpx.Client(base_url=server.url, timeout=180) as c:
        r = c.post("/api/episodes", json={"planner": "qmdp", "rho": 0.75, "seed": 3, "settings": FAST})
        assert r.status_code == 201, r.text
        eid = r.json()["id"]
        r = c.post(f"/api/episodes/{eid}/step", json={"n": 2})
        assert r.status_code == 200 and [s["step"] for s in r.json()["steps"]] == [1, 2]
        assert c.get(f"/api/episodes/{eid}/decision").json()["tree"]["n_nodes"] > 1
        assert c.get(f"/api/episodes/{eid}/belief").json()["kind"] == "joint"
        assert c.delete(f"/api/episodes/{eid}").status_code == 204


def test_websocket_stream_delivers_steps_in_order(server):
    with httpx.Client(base_url=server.url, timeout=180) as c:
        eid = c.post("/api/episodes", json={"planner": "heuristic", "seed": 5, "settings": FAST}).json()["id"]
    url = server.url.replace("http://", "ws://") + f"/api/episodes/{eid}/stream?interval=0.01&steps=6"
    with connect(url, open_timeout=10) as ws:
        msgs = []
        while True:
            msg = json.loads(ws.recv(timeout=30))
            msgs.append(msg)
            if msg["type"] in ("done", "error"):
                break
    assert msgs[0]["type"] == "hello"
    steps = [m["step"]["step"] for m in msgs if m["type"] == "step"]
    assert steps == [1, 2, 3, 4, 5, 6][: len(steps)] and len(steps) >= 1
    assert msgs[-1]["type"] == "done" and msgs[-1]["record"]["steps"] == len(steps)


def test_tiny_job_events_cells_csv_plot(server):
    spec = {"planners": ["heuristic", "omniscient"], "lams": [1.0, 4.0], "episodes": 3, "iterations": 10, "depth": 5}
    with httpx.Client(base_url=server.url, timeout=180) as c:
        r = c.post("/api/jobs", json=spec)
        assert r.status_code == 201, r.text
        jid = r.json()["id"]
        events = list(sse_events(c, f"/api/jobs/{jid}/events"))
        assert events[-1][0] == "done" and events[-1][1]["status"] == "done"
        assert events[-1][1]["done"] == 12
        cells = c.get(f"/api/jobs/{jid}/cells").json()["cells"]
        assert len(cells) == 4 and all(cell["n"] == 3 for cell in cells)
        r = c.get(f"/api/jobs/{jid}/episodes", params={"format": "csv"})
        rows = list(csv.DictReader(io.StringIO(r.text)))
        assert len(rows) == 12 and {row["planner"] for row in rows} == {"heuristic", "omniscient"}
        plots = c.get(f"/api/jobs/{jid}/plots").json()["plots"]
        svg = c.get(plots[0]["svg"])
        assert svg.status_code == 200 and svg.headers["content-type"].startswith("image/svg+xml")
        assert b"curve-heuristic" in svg.content and b"curve-omniscient" in svg.content


def test_auth_on_live(tmp_path):
    with (
        LiveServer(tmp_path / "jobs.sqlite", env={"LANECHANGE_API_KEY": "live-key"}) as s,
        httpx.Client(base_url=s.url, timeout=180) as c,
    ):
        assert c.get("/health").json()["auth"] is True
        assert c.post("/api/episodes", json={"settings": FAST}).status_code == 401
        assert c.post("/api/jobs", json={"planners": ["heuristic"], "episodes": 1}).status_code == 401
        r = c.post("/api/episodes", json={"settings": FAST}, headers={"X-API-Key": "live-key"})
        assert r.status_code == 201
        assert c.get(f"/api/episodes/{r.json()['id']}").status_code == 200


def _rows(db) -> list[tuple[int, int]]:
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT cell, episode FROM episodes ORDER BY cell, episode").fetchall()


def _status(db, jid: int) -> str:
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT status FROM jobs WHERE id = ?", (jid,)).fetchone()[0]


def _wait_progress(client: httpx.Client, jid: int, at_least: int, timeout: float = 120.0) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        job = client.get(f"/api/jobs/{jid}").json()
        if job["done"] >= at_least or job["status"] == "done":
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {jid} made no progress: {job}")


def test_restart_mid_job_resumes_without_lost_or_repeated_rows(tmp_path):
    """Crash (SIGKILL) mid-job, restart, stop gracefully (SIGTERM) mid-job, restart: exactly one row per episode."""
    db = tmp_path / "jobs.sqlite"
    spec = {"planners": ["omniscient"], "lams": [1.0, 2.0], "episodes": 400, "iterations": 20, "depth": 5}
    total = 800

    first = LiveServer(db).start()
    with httpx.Client(base_url=first.url, timeout=180) as c:
        jid = c.post("/api/jobs", json=spec).json()["id"]
        at_kill = _wait_progress(c, jid, 50)["done"]
    first.stop(signal.SIGKILL)
    assert at_kill < total, "the job finished before the crash; make it longer"
    assert _status(db, jid) == "running"  # the crash left it claimed by a dead owner
    stored = len(_rows(db))
    assert stored >= at_kill

    second = LiveServer(db).start()
    with httpx.Client(base_url=second.url, timeout=180) as c:
        job = _wait_progress(c, jid, stored + 50)
    assert job["done"] < total, "the job finished before the graceful stop; make it longer"
    assert second.stop(signal.SIGTERM) in (0, -signal.SIGTERM)  # uvicorn re-raises the signal after shutting down
    assert _status(db, jid) == "queued"  # graceful shutdown re-queued the running job

    with LiveServer(db) as third, httpx.Client(base_url=third.url, timeout=180) as c:
        events = list(sse_events(c, f"/api/jobs/{jid}/events"))
        final = events[-1][1]
        assert events[-1][0] == "done" and final["status"] == "done"
        assert final["done"] == total and final["failed"] == 0 and final["runs"] == 3
        assert c.get(f"/api/jobs/{jid}/episodes", params={"limit": 1}).json()["total"] == total
    rows = _rows(db)
    assert len(rows) == total and len(set(rows)) == total
    assert rows == [(cell, k) for cell in range(2) for k in range(400)]
