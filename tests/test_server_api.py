"""Contract tests (TestClient) for meta and episode endpoints: shapes, every error path, limits, auth, CORS, streams."""

from __future__ import annotations

import asyncio
import time

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_helpers import FAST, make_settings
from starlette.websockets import WebSocketDisconnect

from lanechange.core import params as P
from lanechange.core.episode import Episode
from lanechange.core.planners import PLANNER_NAMES
from lanechange.server.app import create_app


@pytest.fixture
def client(tmp_path):
    """A client of an app without job runner or views."""
    with TestClient(create_app(make_settings(tmp_path))) as c:
        yield c


def make(client: TestClient, **body) -> dict:
    """Create an episode (tiny budget) and return its body."""
    body.setdefault("settings", dict(FAST))
    r = client.post("/api/episodes", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def assert_field_error(r: httpx.Response, field: str, status: int = 422) -> None:
    """The response is a 4xx whose message names `field`."""
    assert r.status_code == status, r.text
    body = r.json()
    assert field in body["detail"], body
    assert any(e["field"] == field for e in body["errors"]), body


# --- meta
def test_health(client):
    r = client.get("/health")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok" and body["live_episodes"] == 0 and body["auth"] is False


def test_planners_lists_registry_and_defaults(client):
    body = client.get("/api/planners").json()
    assert [p["name"] for p in body["planners"]] == list(PLANNER_NAMES)
    assert all(p["description"] for p in body["planners"])
    by = {p["name"]: p for p in body["planners"]}
    assert by["omniscient"]["needs_true_state"] and not by["qmdp"]["needs_true_state"]
    assert by["pomcpow"]["search"] == "pomcpow" and by["qmdp"]["belief"] == "by-rho"
    assert body["defaults"]["iterations"] == 1000 and body["defaults"]["depth"] == 40
    assert body["limits"]["max_iterations"] == 5000


def test_scenarios_table(client):
    body = client.get("/api/scenarios").json()
    assert [s["rho"] for s in body["scenarios"]] == [0.0, 1.0, 0.75]
    names = [p["name"] for p in body["parameters"]]
    assert names == list(P.THETA_NAMES)
    assert [p["timid"] for p in body["parameters"]] == P.TIMID.tolist()
    assert [p["aggressive"] for p in body["parameters"]] == P.AGGRESSIVE.tolist()
    assert body["parameters"][0]["normal"] == pytest.approx(120 / 3.6)


def test_presets_are_the_job_specs(client):
    """GET /api/presets serves jobs.spec.PRESETS; a job created from a preset gets exactly that grid."""
    from lanechange.jobs.spec import PRESETS, JobSpec

    body = client.get("/api/presets").json()
    assert [p["study"] for p in body["presets"]] == list(PRESETS)
    for p in body["presets"]:
        assert {k: v for k, v in p.items() if k != "study"} == PRESETS[p["study"]]
        spec = JobSpec.model_validate({"study": p["study"]})
        assert spec.planners == p["planners"] and spec.lams == p["lams"] and spec.plan_rhos == p["plan_rhos"]
    assert body["defaults"] == {"episodes": 100, "seed": 0, "iterations": 1000, "depth": 40}


def test_openapi_and_docs(client):
    paths = client.get("/openapi.json").json()["paths"]
    for p in [
        "/health",
        "/api/planners",
        "/api/scenarios",
        "/api/presets",
        "/api/episodes",
        "/api/episodes/{episode_id}",
        "/api/episodes/{episode_id}/step",
        "/api/episodes/{episode_id}/decision",
        "/api/episodes/{episode_id}/belief",
    ]:
        assert p in paths, p
    assert client.get("/docs").status_code == 200


def test_static_placeholder_and_files(tmp_path):
    with TestClient(create_app(make_settings(tmp_path))) as c:
        r = c.get("/")
        assert r.status_code == 200 and "lanechange" in r.text
    static = tmp_path / "ui"
    static.mkdir()
    (static / "index.html").write_text("<html>inspector</html>")
    (static / "app.js").write_text("console.log(1)")
    with TestClient(create_app(make_settings(tmp_path, static_dir=str(static)))) as c:
        assert c.get("/").text == "<html>inspector</html>"
        assert c.get("/app.js").status_code == 200
        assert c.get("/health").json()["status"] == "ok"  # the mount does not shadow the API
        r = c.get("/nope.js")
        assert r.status_code == 404 and "detail" in r.json()


# --- create
def test_create_episode(client):
    body = make(client, planner="heuristic", lam=2.0, rho=0.75, seed=7)
    assert len(body["id"]) == 16 and body["steps"] == 0 and body["done"] is False and body["terminal"] == ""
    assert body["config"]["lam"] == 2.0 and body["config"]["seed"] == 7 and body["config"]["iterations"] == 20
    ego = body["state"]["cars"][0]
    assert ego["ego"] and ego["x"] == 50.0 and ego["y"] == 1.0
    assert all(0 <= c["aggressiveness"] <= 1 for c in body["state"]["cars"])
    assert body["record"]["steps"] == 0 and body["config"]["unvisited"] == "inf"
    original = make(client, planner="omniscient", settings={**FAST, "unvisited": "original"})
    assert original["config"]["unvisited"] == "original"
    assert client.post(f"/api/episodes/{original['id']}/step", json={"n": 1}).status_code == 200
    # Same seed, same initial scene (common random numbers).
    again = make(client, planner="heuristic", lam=2.0, rho=0.75, seed=7)
    assert again["state"] == body["state"] and again["id"] != body["id"]


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"planner": "nope"}, "planner"),
        ({"planner": ""}, "planner"),
        ({"lam": -1}, "lam"),
        ({"lam": "x"}, "lam"),
        ({"rho": 1.5}, "rho"),
        ({"plan_rho": -0.1}, "plan_rho"),
        ({"expansion": 0}, "expansion"),
        ({"plan_expansion": -2}, "plan_expansion"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"terminate_unsafe": "maybe"}, "terminate_unsafe"),
        ({"settings": {"iterations": 0}}, "settings.iterations"),
        ({"settings": {"iterations": 5001}}, "settings.iterations"),
        ({"settings": {"depth": 101}}, "settings.depth"),
        ({"settings": {"bogus": 1}}, "settings.bogus"),
        ({"settings": {"unvisited": "zero"}}, "settings.unvisited"),
        ({"bogus": 1}, "bogus"),
    ],
)
def test_create_episode_bad_input_names_field(client, body, field):
    assert_field_error(client.post("/api/episodes", json=body), field)


def test_create_episode_malformed_bodies(client):
    r = client.post("/api/episodes", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body"
    r = client.post("/api/episodes", json=[1, 2])
    assert r.status_code == 422
    r = client.post("/api/episodes", content=b'{"lam": NaN}', headers={"content-type": "application/json"})
    assert_field_error(r, "lam")
    r = client.post("/api/episodes", content=b'{"lam": Infinity}', headers={"content-type": "application/json"})
    assert_field_error(r, "lam")


def test_request_size_cap(tmp_path):
    with TestClient(create_app(make_settings(tmp_path, max_request_bytes=1000))) as c:
        r = c.post("/api/episodes", json={"planner": "heuristic", "pad": "x" * 5000})
        assert r.status_code == 413
        assert c.post("/api/episodes", json={"planner": "heuristic", "settings": FAST}).status_code == 201


# --- read
def test_get_and_list_episodes(client):
    a = make(client, seed=1)
    b = make(client, seed=2)
    r = client.get(f"/api/episodes/{a['id']}")
    assert r.status_code == 200 and r.json()["id"] == a["id"] and r.json()["state"] == a["state"]
    listed = client.get("/api/episodes").json()
    assert [e["id"] for e in listed["episodes"]] == [b["id"], a["id"]]  # least recently used first
    assert client.get("/health").json()["live_episodes"] == 2


@pytest.mark.parametrize("suffix", ["", "/decision", "/belief"])
def test_unknown_episode_404(client, suffix):
    r = client.get(f"/api/episodes/doesnotexist{suffix}")
    assert r.status_code == 404 and "doesnotexist" in r.json()["detail"]


def test_unknown_episode_404_on_mutations(client):
    assert client.post("/api/episodes/zzz/step", json={"n": 1}).status_code == 404
    assert client.delete("/api/episodes/zzz").status_code == 404


# --- step
def test_step_returns_steps_in_order(client):
    ep = make(client, seed=3)
    r = client.post(f"/api/episodes/{ep['id']}/step", json={"n": 3})
    assert r.status_code == 200, r.text
    body = r.json()
    assert [s["step"] for s in body["steps"]] == [1, 2, 3]
    s = body["steps"][0]
    assert s["action_name"] == P.ACTION_NAMES[s["action"]]
    assert {"reward", "terminal", "hard_brakes", "unsafe", "plan_ms", "done", "state"} <= set(s)
    assert s["state"]["steps"] == 1
    # No body: one step.
    r = client.post(f"/api/episodes/{ep['id']}/step")
    assert r.status_code == 200 and [s["step"] for s in r.json()["steps"]] == [4]
    assert client.get(f"/api/episodes/{ep['id']}").json()["steps"] == 4


def test_step_bad_n(client):
    ep = make(client)
    url = f"/api/episodes/{ep['id']}/step"
    assert_field_error(client.post(url, json={"n": 0}), "n")
    assert_field_error(client.post(url, json={"n": "two"}), "n")
    assert_field_error(client.post(url, json={"n": 101}), "n")  # the server's cap (max_steps_per_request)
    assert_field_error(client.post(url, json={"m": 1}), "m")


def test_step_until_done_then_409(client):
    ep = make(client, seed=4)
    url = f"/api/episodes/{ep['id']}/step"
    body = client.post(url, json={"n": 100}).json()
    assert body["done"] and body["terminal"] in ("distance", "lane", "steps")
    assert body["steps"][-1]["done"] and not any(s["done"] for s in body["steps"][:-1])
    assert body["record"]["steps"] == len(body["steps"])
    r = client.post(url, json={"n": 1})
    assert r.status_code == 409 and "over" in r.json()["detail"]


# --- decision
def test_decision_before_first_step_is_null(client):
    ep = make(client)
    body = client.get(f"/api/episodes/{ep['id']}/decision").json()
    assert body["decision"] is None and body["tree"] is None and len(body["action_names"]) == 10


def test_decision_tree(client):
    ep = make(client, planner="qmdp", rho=0.75, seed=5)
    client.post(f"/api/episodes/{ep['id']}/step", json={"n": 1})
    body = client.get(f"/api/episodes/{ep['id']}/decision").json()
    d = body["decision"]
    assert d["step"] == 1 and d["iterations"] == 20 and len(d["q"]) == 10 and len(d["n"]) == 10
    assert sum(d["n"]) > 0 and d["n_nodes"] > 1
    tree = body["tree"]
    assert tree["n_nodes"] == len(tree["node_id"]) == len(tree["visits"]) == len(tree["parent"])
    assert tree["parent"][0] == -1 and tree["kind"][0] == 0
    assert len(tree["edges"]) == tree["n_nodes"] - 1
    kept = set(tree["node_id"])
    assert all(p in kept and c in kept for p, c in tree["edges"])
    small = client.get(f"/api/episodes/{ep['id']}/decision", params={"max_nodes": 5}).json()["tree"]
    assert small["n_nodes"] == 5 and small["n_total"] == tree["n_total"]
    shallow = client.get(f"/api/episodes/{ep['id']}/decision", params={"max_depth": 0}).json()["tree"]
    assert max(shallow["depth"]) == 0


def test_decision_with_rollouts(client):
    settings = {**FAST, "collect_rollouts": True}
    ep = make(client, planner="omniscient", seed=5, settings=settings)
    client.post(f"/api/episodes/{ep['id']}/step")
    lean = client.get(f"/api/episodes/{ep['id']}/decision").json()["tree"]
    assert not any(k.startswith("rollout") for k in lean)  # rollouts only on request: they are most of the bytes
    tree = client.get(f"/api/episodes/{ep['id']}/decision", params={"rollouts": "true"}).json()["tree"]
    assert "rollout_node" in tree and len(tree["rollout_node"]) > 0
    assert len(tree["rollout_x"]) == len(tree["rollout_node"])


def test_decision_bad_params(client):
    ep = make(client)
    url = f"/api/episodes/{ep['id']}/decision"
    assert_field_error(client.get(url, params={"max_nodes": 0}), "max_nodes")
    assert_field_error(client.get(url, params={"max_nodes": 20_001}), "max_nodes")
    assert_field_error(client.get(url, params={"max_nodes": "many"}), "max_nodes")
    assert_field_error(client.get(url, params={"max_depth": -1}), "max_depth")


# --- belief
def test_belief_none_for_heuristic(client):
    ep = make(client, planner="heuristic", seed=6)
    body = client.get(f"/api/episodes/{ep['id']}/belief").json()
    assert body["kind"] == "none" and body["parameters"] == list(P.THETA_NAMES)
    assert len(body["cars"]) == len(ep["state"]["cars"]) - 1
    car = body["cars"][0]
    assert set(car["true_theta"]) == set(P.THETA_NAMES) and 0 <= car["true_aggressiveness"] <= 1
    assert car["histogram"] is None and car["mean_aggressiveness"] is None


@pytest.mark.parametrize(
    ("planner", "rho", "kind"), [("qmdp", 0.75, "joint"), ("mean-state-mdp", 0.0, "aggressiveness")]
)
def test_belief_histograms(client, planner, rho, kind):
    ep = make(client, planner=planner, rho=rho, seed=6)
    client.post(f"/api/episodes/{ep['id']}/step", json={"n": 2})
    body = client.get(f"/api/episodes/{ep['id']}/belief", params={"bins": 10, "particles": 7}).json()
    assert body["kind"] == kind and body["steps"] == 2
    tracked = [c for c in body["cars"] if c["histogram"] is not None]
    assert tracked
    for car in tracked:
        assert len(car["histogram"]["edges"]) == 11 and len(car["histogram"]["weights"]) == 10
        assert sum(car["histogram"]["weights"]) == pytest.approx(1.0)
        assert 0 <= car["mean_aggressiveness"] <= 1 and car["std_aggressiveness"] >= 0
        assert len(car["particles"]) == 7 and car["n_particles"] > 0
        assert set(car["mean_theta"]) == set(P.THETA_NAMES)


def test_belief_bad_params(client):
    ep = make(client)
    url = f"/api/episodes/{ep['id']}/belief"
    assert_field_error(client.get(url, params={"bins": 1}), "bins")
    assert_field_error(client.get(url, params={"particles": -1}), "particles")
    assert_field_error(client.get(url, params={"particles": 5000}), "particles")


# --- delete / LRU
def test_delete_episode(client):
    ep = make(client)
    r = client.delete(f"/api/episodes/{ep['id']}")
    assert r.status_code == 204 and r.content == b""
    assert client.get(f"/api/episodes/{ep['id']}").status_code == 404
    assert client.delete(f"/api/episodes/{ep['id']}").status_code == 404


def test_lru_eviction(tmp_path):
    with TestClient(create_app(make_settings(tmp_path, max_live_episodes=2))) as c:
        a, b = make(c, seed=1), make(c, seed=2)
        c.get(f"/api/episodes/{a['id']}")  # a is now more recently used than b
        third = make(c, seed=3)
        assert third["evicted"] == [b["id"]]
        assert c.get(f"/api/episodes/{b['id']}").status_code == 404
        assert c.post(f"/api/episodes/{b['id']}/step").status_code == 404
        assert c.get(f"/api/episodes/{a['id']}").status_code == 200
        assert len(c.get("/api/episodes").json()["episodes"]) == 2


# --- auth / CORS
def test_auth_on(tmp_path):
    with TestClient(create_app(make_settings(tmp_path, api_key="s3cret"))) as c:
        assert c.get("/health").json()["auth"] is True
        r = c.post("/api/episodes", json={"settings": FAST})
        assert r.status_code == 401 and "X-API-Key" in r.json()["detail"]
        assert c.post("/api/episodes", json={"settings": FAST}, headers={"X-API-Key": "wrong"}).status_code == 401
        r = c.post("/api/episodes", json={"settings": FAST}, headers={"X-API-Key": "s3cret"})
        assert r.status_code == 201
        eid = r.json()["id"]
        assert c.get(f"/api/episodes/{eid}").status_code == 200  # reads need no key
        assert c.post(f"/api/episodes/{eid}/step").status_code == 401
        assert c.post(f"/api/episodes/{eid}/step", headers={"X-API-Key": "s3cret"}).status_code == 200
        assert c.delete(f"/api/episodes/{eid}").status_code == 401
        with c.websocket_connect(f"/api/episodes/{eid}/stream") as ws:
            ws.send_json({"cmd": "auth", "key": "wrong"})
            msg = ws.receive_json()
            assert msg["type"] == "error" and msg["status"] == 401
        # A key in the URL is not read (issue 28 item 2): a first message that is not the key is refused.
        with c.websocket_connect(f"/api/episodes/{eid}/stream?api_key=s3cret&steps=1&interval=0") as ws:
            ws.send_json({"cmd": "play"})
            assert ws.receive_json()["status"] == 401
        with c.websocket_connect(f"/api/episodes/{eid}/stream?steps=1&interval=0") as ws:
            ws.send_json({"cmd": "auth", "key": "s3cret"})
            assert ws.receive_json()["type"] == "hello"
        with c.websocket_connect(f"/api/episodes/{eid}/stream?steps=1", headers={"X-API-Key": "s3cret"}) as ws:
            assert ws.receive_json()["type"] == "hello"
        assert c.delete(f"/api/episodes/{eid}", headers={"X-API-Key": "s3cret"}).status_code == 204


def test_auth_off_by_default(client):
    assert client.post("/api/episodes", json={"settings": FAST}, headers={"X-API-Key": "anything"}).status_code == 201


def test_cors_off_unless_configured(tmp_path):
    with TestClient(create_app(make_settings(tmp_path))) as c:
        r = c.get("/health", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in r.headers
        r = c.options(
            "/api/episodes", headers={"Origin": "http://evil.example", "Access-Control-Request-Method": "POST"}
        )
        assert "access-control-allow-origin" not in r.headers
    with TestClient(create_app(make_settings(tmp_path, cors_origins=("http://ui.example",)))) as c:
        r = c.get("/health", headers={"Origin": "http://ui.example"})
        assert r.headers["access-control-allow-origin"] == "http://ui.example"
        r = c.get("/health", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in r.headers


# --- stream
def test_stream_autoplays_steps_in_order(client):
    ep = make(client, seed=8)
    with client.websocket_connect(f"/api/episodes/{ep['id']}/stream?interval=0&steps=4") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["episode"]["id"] == ep["id"]
        steps = [ws.receive_json() for _ in range(4)]
        assert [m["step"]["step"] for m in steps] == [1, 2, 3, 4]
        assert all(m["type"] == "step" and m["decision"]["step"] == m["step"]["step"] for m in steps)
        done = ws.receive_json()
        assert done["type"] == "done" and done["played"] == 4 and done["record"]["steps"] == 4
    assert client.get(f"/api/episodes/{ep['id']}").json()["steps"] == 4


def test_stream_runs_to_the_end(client):
    ep = make(client, seed=9)
    with client.websocket_connect(f"/api/episodes/{ep['id']}/stream?interval=0") as ws:
        assert ws.receive_json()["type"] == "hello"
        seen = []
        while (msg := ws.receive_json())["type"] == "step":
            seen.append(msg["step"]["step"])
        assert msg["type"] == "done" and msg["done"] is True
        assert seen == list(range(1, len(seen) + 1)) and msg["record"]["steps"] == len(seen)


def test_stream_pause_step_play(client):
    ep = make(client, seed=10)
    with client.websocket_connect(f"/api/episodes/{ep['id']}/stream?paused=1&interval=0&steps=3") as ws:
        assert ws.receive_json()["type"] == "hello"
        ws.send_json({"cmd": "step"})
        assert ws.receive_json()["step"]["step"] == 1
        ws.send_json({"cmd": "bogus"})
        err = ws.receive_json()
        assert err["type"] == "error" and "cmd" in err["detail"]
        ws.send_json({"cmd": "play"})
        assert [ws.receive_json()["step"]["step"] for _ in range(2)] == [2, 3]
        assert ws.receive_json()["type"] == "done"


def test_stream_errors(client):
    with client.websocket_connect("/api/episodes/nope/stream") as ws:
        msg = ws.receive_json()
        assert msg["status"] == 404
        with pytest.raises(WebSocketDisconnect) as exc:
            ws.receive_json()
        assert exc.value.code == 4404
    ep = make(client)
    with client.websocket_connect(f"/api/episodes/{ep['id']}/stream?interval=fast") as ws:
        msg = ws.receive_json()
        assert msg["status"] == 422 and "interval" in msg["detail"]


# --- off loop
def test_planning_runs_off_the_event_loop(tmp_path, monkeypatch):
    """A slow step (here a 1.5 s sleep in the planner) does not delay /health or reads of other episodes."""
    app = create_app(make_settings(tmp_path))
    real_step = Episode.step

    def slow_step(self):
        time.sleep(1.5)
        return real_step(self)

    async def scenario() -> None:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://testserver") as ac:
            slow = (await ac.post("/api/episodes", json={"settings": FAST})).json()["id"]
            other = (await ac.post("/api/episodes", json={"settings": FAST, "seed": 1})).json()["id"]
            monkeypatch.setattr(Episode, "step", slow_step)
            t0 = time.perf_counter()
            task = asyncio.create_task(ac.post(f"/api/episodes/{slow}/step"))
            await asyncio.sleep(0.2)
            assert (await ac.get("/health")).status_code == 200
            assert (await ac.get(f"/api/episodes/{other}")).status_code == 200
            assert time.perf_counter() - t0 < 1.0
            r = await task
            assert r.status_code == 200 and time.perf_counter() - t0 >= 1.5

    asyncio.run(scenario())


def test_one_lock_per_episode_serialises_steps(tmp_path):
    """Concurrent step requests on one episode never interleave: the step numbers are exactly 1..k."""
    app = create_app(make_settings(tmp_path))

    async def scenario() -> list[int]:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://testserver") as ac:
            eid = (await ac.post("/api/episodes", json={"settings": FAST, "seed": 11})).json()["id"]
            rs = await asyncio.gather(*(ac.post(f"/api/episodes/{eid}/step", json={"n": 2}) for _ in range(5)))
            return sorted(s["step"] for r in rs for s in r.json()["steps"])

    steps = asyncio.run(scenario())
    assert steps == list(range(1, len(steps) + 1)) and len(steps) == 10


def test_rng_is_isolated_per_episode(client):
    """Two episodes with the same seed stepped alternately stay identical."""
    a, b = make(client, seed=12), make(client, seed=12)
    for _ in range(3):
        sa = client.post(f"/api/episodes/{a['id']}/step").json()["steps"][0]["state"]
        sb = client.post(f"/api/episodes/{b['id']}/step").json()["steps"][0]["state"]
        assert np.allclose([c["x"] for c in sa["cars"]], [c["x"] for c in sb["cars"]])


def test_core_failure_is_a_409_not_a_500(client, monkeypatch):
    """A step on which the simulator raises marks the episode broken: 409 now and on every later step or stream."""
    ep = make(client, seed=13)

    def broken(self):
        raise ValueError("action 5 is not legal in this state")

    monkeypatch.setattr(Episode, "step", broken)
    r = client.post(f"/api/episodes/{ep['id']}/step", json={"n": 2})
    assert r.status_code == 409 and "simulator failed at step 1" in r.json()["detail"]
    assert "not legal" in client.get(f"/api/episodes/{ep['id']}").json()["error"]
    monkeypatch.undo()
    assert client.post(f"/api/episodes/{ep['id']}/step").status_code == 409
    with client.websocket_connect(f"/api/episodes/{ep['id']}/stream?interval=0") as ws:
        assert ws.receive_json()["type"] == "hello"
        msg = ws.receive_json()
        assert msg["type"] == "error" and msg["status"] == 409


@pytest.mark.parametrize("iterations", [6000, 10**6, 10**7])
def test_one_iteration_limit(client, iterations):
    """Over the service's cap, whether or not over core.bounds: the same one message (issue 9 item 10)."""
    r = client.post("/api/episodes", json={"planner": "qmdp", "settings": {"iterations": iterations}})
    assert_field_error(r, "settings.iterations")
    assert "at most 5000 iterations per decision on this server" in r.json()["detail"]
    r = client.post("/api/jobs", json={"planners": ["qmdp"], "lams": [1], "episodes": 1, "iterations": iterations})
    assert r.status_code == 422 and "at most 5000 iterations per decision on this server" in r.json()["detail"]
