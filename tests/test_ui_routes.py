"""Contract tests (TestClient) of what the browser UI reads beyond the resources (issue 21): the API-key check, the
paper's reference curves with the planners' plot styles, the cars that made a step unsafe, and the segments a
scene's cap left out."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_helpers import FAST, make_settings

from lanechange.core.planners.registry import PLANNER_LABELS
from lanechange.core.scene import initial_state
from lanechange.core.settings import ModelSettings
from lanechange.jobs.reference import packaged_reference
from lanechange.server.app import create_app
from lanechange.server.history import unsafe_cars

KEY = "k-123"


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    with TestClient(create_app(make_settings(tmp_path_factory.mktemp("ui"), api_key=KEY))) as c:
        yield c


@pytest.fixture(scope="module")
def open_client(tmp_path_factory):
    with TestClient(create_app(make_settings(tmp_path_factory.mktemp("ui-open")))) as c:
        yield c


def test_key_check_says_whether_a_key_is_needed_and_works(keyed, open_client):
    assert keyed.get("/api/auth").json() == {"required": True, "ok": False}
    assert keyed.get("/api/auth", headers={"X-API-Key": "wrong"}).json() == {"required": True, "ok": False}
    assert keyed.get("/api/auth", headers={"X-API-Key": KEY}).json() == {"required": True, "ok": True}
    assert open_client.get("/api/auth").json() == {"required": False, "ok": True}


def test_reference_curves_are_named_per_planner_with_every_style(open_client):
    out = open_client.get("/api/plots/reference").json()
    ref = packaged_reference()
    assert out["rho"] == 1.0 and out["episodes_per_point"] == max(p.n for p in ref.points)
    assert {s["planner"] for s in out["series"]} == {p.planner for p in ref.points}
    for s in out["series"]:
        assert s["planner"] in PLANNER_LABELS and s["label"] == PLANNER_LABELS[s["planner"]]
        mine = {(p.lam, p.metric): p.value for p in ref.points if p.planner == s["planner"]}
        assert [p["lam"] for p in s["points"]] == sorted({lam for lam, _ in mine})
        for p in s["points"]:
            assert (p["hard_brakes_per_km"], p["success_fraction"]) == (
                mine[(p["lam"], "hard_brakes_per_km")],
                mine[(p["lam"], "success")],
            )
    assert set(out["styles"]) == set(PLANNER_LABELS)
    assert all(st["color"].startswith("#") and len(st["color"]) == 7 for st in out["styles"].values())
    assert len({out["styles"][s["planner"]]["color"] for s in out["series"]}) > 1


def test_unsafe_cars_names_the_car_that_braked_and_the_slow_one():
    settings = ModelSettings()
    before = initial_state(settings, np.random.default_rng(3))
    after = before.copy()
    others = np.flatnonzero(before.present)[1:]
    assert len(others) >= 2
    braker, slow = int(others[0]), int(others[1])
    after.v[braker] = before.v[braker] - (settings.b_hard + 1) * settings.dt
    after.v[slow] = settings.v_slow - 1
    before.v[slow] = settings.v_slow - 1 + 0.5 * settings.dt  # slowed gently: too slow, no hard brake
    out = unsafe_cars(before, after, settings)
    assert out["hard_brake_cars"] == [f"#{before.ids[braker]}"]
    assert f"#{before.ids[slow]}" in out["slow_cars"]
    after.v[braker] = before.v[braker]
    assert unsafe_cars(before, after, settings)["hard_brake_cars"] == []


def test_history_steps_name_their_unsafe_cars_and_scenes_count_dropped_segments(open_client):
    ep = open_client.post(
        "/api/episodes",
        json={
            "planner": "pomcpow",
            "lam": 0,
            "seed": 2,
            "settings": {**FAST, "collect_tree": True, "collect_rollouts": True},
        },
    ).json()
    open_client.post(f"/api/episodes/{ep['id']}/step", json={"n": 2})
    steps = open_client.get(f"/api/episodes/{ep['id']}/history").json()["steps"]
    assert all(s["hard_brakes"] == len(s["hard_brake_cars"]) for s in steps)
    assert all(isinstance(s["slow_cars"], list) for s in steps)
    full = open_client.get(f"/api/episodes/{ep['id']}/history/2/scene").json()
    assert full["segments_dropped"] == 0
    n = full["segments"]["n"]
    cut = open_client.get(f"/api/episodes/{ep['id']}/history/2/scene?max_segments={n - 5}").json()
    assert cut["segments"]["n"] == n - 5 and cut["segments_dropped"] == 5
