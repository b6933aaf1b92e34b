"""Payload sizes at the default settings (issue 9 item 8): what the inspector fetches per step for a 1000-iteration
tree stays near 100 KB on the wire, and GET .../decision defaults to a size a browser handles."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient
from server_helpers import make_settings

from lanechange.server.app import create_app

KB = 1024
# The inspector's episode (static/js/inspector.js): the default 1000 iterations, rollouts kept, 12,000 segments.
BODY = {"planner": "pomcpow", "seed": 2, "settings": {"iterations": 1000, "collect_rollouts": True}}


@pytest.fixture(scope="module")
def stepped(tmp_path_factory):
    settings = make_settings(tmp_path_factory.mktemp("pay"), start_views=True)
    with TestClient(create_app(settings)) as c:
        ep = c.post("/api/episodes", json=BODY).json()
        assert c.post(f"/api/episodes/{ep['id']}/step", json={"n": 1}).status_code == 200
        yield c, ep["id"]


def wire(c: TestClient, path: str) -> tuple[int, int]:
    """(bytes of the JSON, bytes on the wire with gzip accepted)."""
    plain = c.get(path, headers={"Accept-Encoding": "identity"})
    assert plain.status_code == 200, plain.text
    zipped = c.get(path, headers={"Accept-Encoding": "gzip"})
    assert zipped.headers.get("content-encoding") == "gzip"
    raw = int(zipped.headers["content-length"])
    assert json.loads(zipped.content) == plain.json()  # httpx has undone the gzip: the same document
    return len(plain.content), raw


def test_a_step_of_the_inspector_is_about_100_kb(stepped):
    c, eid = stepped
    scene_raw, scene_wire = wire(c, f"/api/episodes/{eid}/history/1/scene?max_segments=12000")
    assert c.get(f"/api/episodes/{eid}/history/1/scene").json()["n_nodes"] > 1000  # a full-size tree
    _, belief_wire = wire(c, f"/api/episodes/{eid}/history/1/parameters")
    small = [len(c.get(f"/api/episodes/{eid}/{p}").content) for p in ("history", "history/1/belief", "history/1/tree")]
    total = scene_wire + belief_wire + sum(small)
    assert scene_wire < 100 * KB and total < 120 * KB, (scene_raw, scene_wire, belief_wire, small)


def test_decision_defaults_to_a_browser_sized_tree(stepped):
    c, eid = stepped
    out = c.get(f"/api/episodes/{eid}/decision")
    assert out.status_code == 200
    tree = out.json()["tree"]
    assert tree["n_total"] > tree["n_nodes"] == 200 and len(out.content) < 300 * KB
