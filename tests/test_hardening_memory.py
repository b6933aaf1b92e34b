"""Issue 10 defect 5 (memory): live episodes bounded by a memory budget as well as by count (least recently used
evicted first), and a decision's tree bounded in bytes as well as in nodes."""

from __future__ import annotations

import json

from fastapi.testclient import TestClient
from server_helpers import make_settings

from lanechange.core.episode import Episode, EpisodeConfig
from lanechange.server.app import create_app
from lanechange.server.registry import episode_nbytes

HEAVY = {"planner": "pomcpow", "settings": {"iterations": 1000, "depth": 40, "collect_rollouts": True}}


def test_episode_nbytes_counts_tree_and_belief():
    ep = Episode(EpisodeConfig(planner="pomcpow", seed=1, iterations=300, collect_tree=True, collect_rollouts=True))
    before = episode_nbytes(ep)
    assert before >= ep.state.theta.nbytes + sum(t.nbytes for t in ep.belief.theta if t is not None)
    ep.step()
    tree = ep.last_decision.tree
    assert episode_nbytes(ep) >= sum(a.nbytes for a in tree.values()) + ep.state.theta.nbytes


def test_live_episodes_bounded_by_memory(tmp_path):
    budget_mb = 40
    with TestClient(create_app(make_settings(tmp_path, max_episode_mb=budget_mb))) as c:
        ids = []
        for seed in range(4):
            r = c.post("/api/episodes", json={**HEAVY, "seed": seed})
            assert r.status_code == 201, r.text
            ids.append(r.json()["id"])
            assert c.post(f"/api/episodes/{ids[-1]}/step", json={"n": 1}).status_code == 200
        reg = c.app.state.episodes
        live = [e.id for e in reg.list()]
        assert reg.nbytes <= budget_mb * 1024 * 1024 or len(live) == 1, reg.nbytes
        assert ids[-1] in live and ids[0] not in live  # the least recently used went first
        assert c.get(f"/api/episodes/{ids[0]}").status_code == 404
        assert len(live) < len(ids)


def test_decision_tree_bounded_in_bytes(tmp_path):
    cap = 60_000
    with TestClient(create_app(make_settings(tmp_path, max_tree_bytes=cap))) as c:
        eid = c.post("/api/episodes", json={**HEAVY, "seed": 3}).json()["id"]
        assert c.post(f"/api/episodes/{eid}/step").status_code == 200
        r = c.get(f"/api/episodes/{eid}/decision", params={"max_nodes": 20_000})
        assert r.status_code == 200
        tree = r.json()["tree"]
        assert tree["cut_to_bytes"] == cap and 0 < tree["n_nodes"] < tree["n_total"]
        assert len(json.dumps(tree)) <= cap * 1.05  # the response model adds no more than formatting
