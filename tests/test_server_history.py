"""Contract tests (TestClient) for time travel over a live episode: going back returns exactly what the episode showed
when it took the step, without planning again; full trees only for the latest `history_full_steps` steps."""

from __future__ import annotations

import base64

import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_helpers import make_settings

from lanechange.server.app import create_app

KEEP = 3
BODY = {"planner": "pomcpow", "seed": 4, "settings": {"iterations": 30, "depth": 8, "collect_rollouts": True}}
STEPS = 6


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    """An episode stepped STEPS times, with what the live endpoints showed after each step."""
    settings = make_settings(tmp_path_factory.mktemp("hist"), start_views=True, history_full_steps=KEEP)
    with TestClient(create_app(settings)) as c:
        ep = c.post("/api/episodes", json=BODY).json()
        seen = [{"scene": c.get(f"/api/episodes/{ep['id']}/scene").json(), "decision": None}]
        seen[0]["belief"] = c.get(f"/api/episodes/{ep['id']}/belief").json()
        for _ in range(STEPS):
            r = c.post(f"/api/episodes/{ep['id']}/step", json={"n": 1})
            assert r.status_code == 200, r.text
            seen.append(
                {
                    "scene": c.get(f"/api/episodes/{ep['id']}/scene").json(),
                    "decision": c.get(f"/api/episodes/{ep['id']}/decision", params={"max_nodes": 1}).json(),
                    "belief": c.get(f"/api/episodes/{ep['id']}/belief").json(),
                    "step": r.json()["steps"][0],
                }
            )
        yield c, ep["id"], seen


def test_history_lists_every_step_with_its_decision(played):
    c, eid, seen = played
    h = c.get(f"/api/episodes/{eid}/history").json()
    assert [s["step"] for s in h["steps"]] == list(range(STEPS + 1)) and h["full_steps"] == KEEP
    assert h["steps"][0]["decision"] is None and h["steps"][0]["action"] is None
    for k in range(1, STEPS + 1):
        s = h["steps"][k]
        assert s["action"] == seen[k]["step"]["action"] and s["reward"] == seen[k]["step"]["reward"]
        assert s["decision"]["q"] == seen[k]["decision"]["decision"]["q"]
        assert s["decision"]["n"] == seen[k]["decision"]["decision"]["n"]
    assert [s["has_tree"] for s in h["steps"]] == [k > STEPS - KEEP for k in range(STEPS + 1)]


def test_going_back_shows_the_step_as_it_was(played):
    c, eid, seen = played
    for k in range(STEPS + 1):
        back = c.get(f"/api/episodes/{eid}/history/{k}/scene", params={"compact": "false"}).json()
        then = seen[k]["scene"]
        assert back["step"] == k and back["car_center"] == then["car_center"] and back["car_id"] == then["car_id"]
        assert back["part_points2"] == then["part_points2"]
        if back["has_tree"]:
            assert back["n_nodes"] == then["n_nodes"] > 0 and back["value_points"] == then["value_points"]
            assert len(back["seg_points"]) == len(then["seg_points"])
        else:
            assert back["n_nodes"] == 0 and back["seg_points"] == []
        belief = c.get(f"/api/episodes/{eid}/history/{k}/belief").json()
        assert belief["cars"] == seen[k]["belief"]["cars"]


def test_scene_segments_are_capped(played):
    c, eid, _ = played
    full = c.get(f"/api/episodes/{eid}/history/{STEPS}/scene", params={"compact": "false"}).json()
    assert len(full["seg_points"]) > 20
    few = c.get(f"/api/episodes/{eid}/history/{STEPS}/scene", params={"max_segments": 20, "compact": "false"}).json()
    assert len(few["seg_points"]) == 20 and len(few["seg_kind"]) == 20
    # The compact form carries the same segments as base64 typed arrays (decimetre points).
    packed = c.get(f"/api/episodes/{eid}/history/{STEPS}/scene").json()["segments"]
    assert packed["delta"]  # each point is the previous one plus its value (int8, or the next int16 of `wide`)
    deltas = np.frombuffer(base64.b64decode(packed["points"]), dtype=np.int8).astype(np.int64)
    wide = np.frombuffer(base64.b64decode(packed["wide"]), dtype="<i2")
    escaped = deltas == np.iinfo(np.int8).min
    assert escaped.sum() == len(wide)
    deltas[escaped] = wide
    deltas = deltas.reshape(-1, 2)
    wrapped = (np.cumsum(deltas, axis=0) - np.iinfo(np.int16).min) % 2**16 + np.iinfo(np.int16).min  # int16 sums
    pts = wrapped.reshape(-1, 2, 2) * packed["scale"]
    assert packed["n"] == len(full["seg_points"]) and np.allclose(pts, full["seg_points"], atol=0.051)
    kinds = np.frombuffer(base64.b64decode(packed["kind"]), dtype=np.int8)
    assert kinds.tolist() == full["seg_kind"]
    colors = np.frombuffer(base64.b64decode(packed["color"]), dtype=np.uint8).reshape(-1, 3)
    assert colors.tolist() == full["seg_color"]


def test_steps_not_taken_are_404(played):
    c, eid, _ = played
    r = c.get(f"/api/episodes/{eid}/history/{STEPS + 1}/scene")
    assert r.status_code == 404 and "step" in r.json()["detail"]
    assert c.get(f"/api/episodes/{eid}/history/-1/belief").status_code == 422
    assert c.get("/api/episodes/nope/history").status_code == 404


def test_tree_nodes_come_one_level_at_a_time(played):
    c, eid, seen = played
    root = c.get(f"/api/episodes/{eid}/history/{STEPS}/tree").json()
    assert root["node"]["id"] == 0 and root["node"]["kind"] == "state" and root["node"]["depth"] == 0
    assert root["n_nodes"] == seen[STEPS]["scene"]["n_nodes"]
    kids = root["children"]
    assert kids and all(k["kind"] == "action" for k in kids) and len(kids) == root["node"]["n_children"]
    # The root's children are the decision's root actions, with its visits and values.
    q = seen[STEPS]["decision"]["decision"]
    for k in kids:
        assert k["visits"] == q["n"][k["action"]] and k["value"] == pytest.approx(q["q"][k["action"]], abs=1e-5)
    deeper = c.get(f"/api/episodes/{eid}/history/{STEPS}/tree", params={"node": kids[0]["id"]}).json()
    assert deeper["node"]["cars"] and all(ch["depth"] == 1 for ch in deeper["children"])
    assert any(car["x"] == 50.0 for car in deeper["node"]["cars"])  # the ego, in the section frame
    # Old steps no longer keep their tree; a node past the end is named.
    assert c.get(f"/api/episodes/{eid}/history/1/tree").status_code == 404
    r = c.get(f"/api/episodes/{eid}/history/{STEPS}/tree", params={"node": 10**6})
    assert r.status_code == 404 and "node" in r.json()["detail"]


def test_belief_per_parameter(played):
    c, eid, _ = played
    out = c.get(f"/api/episodes/{eid}/history/{STEPS}/parameters").json()
    assert out["kind"] == "joint" and out["cars"]
    tracked = [car for car in out["cars"] if car["tracked"]]
    assert tracked
    names = [p["name"] for p in tracked[0]["parameters"]]
    assert names == ["v0", "T", "s0", "a", "b", "p", "b_safe", "a_thr", "aggressiveness"]
    for p in tracked[0]["parameters"]:
        assert sum(p["weights"]) == pytest.approx(1.0) and p["edges"][0] <= p["mean"] <= p["edges"][-1]
    for car in out["cars"]:
        if not car["tracked"]:
            assert "just entered" in car["reason"] and car["parameters"] == []
