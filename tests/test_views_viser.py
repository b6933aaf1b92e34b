"""viser live view: offline client page, scene contents after a step, port checks, the command queue."""

from __future__ import annotations

import re
import socket
import threading
import urllib.request

import numpy as np
import pytest
from server_helpers import free_port

from lanechange.core.episode import EpisodeConfig
from lanechange.server.views.viser_view import PortInUseError, ViserView, check_port_free

pytest.importorskip("viser")


@pytest.fixture(scope="module")
def view():
    v = ViserView("127.0.0.1", free_port(), EpisodeConfig(planner="pomcpow", seed=2, iterations=40)).start()
    v.wait_idle()
    yield v
    v.stop()


def test_client_page_is_served_offline(view):
    html = urllib.request.urlopen(view.url, timeout=10).read().decode("utf-8", "replace")
    assert len(html) > 100_000  # the bundled client, not a loader
    assert "<html" in html.lower()
    # No script or stylesheet from the internet.
    external = re.findall(r"""<(?:script|link)[^>]+(?:src|href)=["'](https?://[^"']+)""", html)
    assert external == []


def test_scene_after_a_step_holds_cars_tree_and_particles(view):
    view.submit("step", wait=True)
    assert view.error == ""
    assert view.scene is not None and view.scene.action >= 0
    nodes = view.server.scene._handle_from_node_name
    assert "/tree" in nodes and "/particles" in nodes and "/values" in nodes and "/road/dashes" in nodes
    n_cars = view.scene.n_cars
    shown = [h for k, h in nodes.items() if re.fullmatch(r"/cars/\d+", k) and h.visible]
    assert len(shown) == n_cars >= 2
    tree = nodes["/tree"]
    assert tree.visible and tree.points.shape[1:] == (2, 3) and len(tree.points) == len(view.scene.seg_points) > 0
    parts = nodes["/particles"]
    assert parts.visible and len(parts.points) == len(view.scene.part_points3) > 0
    assert parts.points.dtype == np.float32  # float16 would round positions near x = 100
    assert nodes["/values"].visible and len(nodes["/values"].points) == len(view.scene.value_points)


def test_layer_toggles_and_new_episode(view):
    view.submit("layers", {"rollouts": False}, wait=True)
    tree = view.server.scene._handle_from_node_name["/tree"]
    assert len(tree.points) < len(view.scene.seg_points)
    view.submit("layers", {"particles": False}, wait=True)
    assert not view.server.scene._handle_from_node_name["/particles"].visible
    view.submit("layers", {"rollouts": True, "particles": True}, wait=True)
    view.submit("new", EpisodeConfig(planner="omniscient", seed=5, iterations=30), wait=True)
    assert view.episode.config.planner == "omniscient" and view.episode.steps == 0
    assert view.episode.config.collect_tree and view.episode.config.collect_rollouts


def test_gui_callbacks_only_queue(view):
    """Commands run on the worker thread, never on the caller's (viser's thread pool)."""
    seen = []
    orig = view._step

    def spy() -> None:
        seen.append(threading.current_thread().name)
        orig()

    view._step = spy
    try:
        view.submit("step")  # returns at once
        view.wait_idle()
    finally:
        view._step = orig
    assert seen == ["viser-view-worker"]


def test_port_in_use_is_an_error(view):
    with pytest.raises(PortInUseError, match=str(view.port)):
        check_port_free("127.0.0.1", view.port)
    with pytest.raises(PortInUseError):
        ViserView("127.0.0.1", view.port, start_episode=False).start()
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        with pytest.raises(PortInUseError):
            check_port_free("127.0.0.1", s.getsockname()[1])
    finally:
        s.close()


def test_starts_top_down_over_the_section_and_moves_between_camera_presets(view):
    cam = view.server.initial_camera
    x, y, z = cam.position
    assert (x, y) == tuple(cam.look_at[:2]) and z > 0  # straight down
    half_width = z * np.tan(np.radians(55.0) / 2)
    assert half_width >= 50.0  # the whole 100 m section (every car in it) is in view
    view.submit("camera", "chase", wait=True)
    assert (
        view.camera == "chase" and view.server.initial_camera.position[0] < 50.0 < view.server.initial_camera.look_at[0]
    )
    view.submit("step", wait=True)
    view.submit("camera", "fit", wait=True)
    fx, fy, fz = view.server.initial_camera.position
    pts = np.concatenate([view.scene.car_center, view.scene.seg_points.reshape(-1, 2)])
    reach = fz * np.tan(np.radians(55.0) / 2)
    assert np.all(np.abs(pts - [fx, fy]) <= reach + 1e-6)  # every car and the tree in view
    view.submit("camera", "top", wait=True)
    assert view.server.initial_camera.position[2] == z


def test_follows_an_episode_created_in_the_inspector(tmp_path):
    from fastapi.testclient import TestClient
    from server_helpers import make_settings

    from lanechange.server.app import create_app

    settings = make_settings(tmp_path, start_views=True, viser_port=free_port())
    with TestClient(create_app(settings)) as c:
        v = c.app.state.viser
        body = {"planner": "omniscient", "seed": 6, "settings": {"iterations": 20, "depth": 8}}
        eid = c.post("/api/episodes", json=body).json()["id"]
        v.submit("follow", eid, wait=True)
        assert v.error == "" and v.following == eid and v.scene.step == 0
        assert v._gui["seed"].value == 6 and v._gui["planner"].value == "omniscient"  # the fields say what is shown
        c.post(f"/api/episodes/{eid}/step", json={"n": 2})
        v.submit("refresh", wait=True)
        shown = v.server.scene._handle_from_node_name
        assert v.scene.step == 2 and shown["/tree"].visible
        inspector = c.get(f"/api/episodes/{eid}/history/2/scene", params={"compact": "false"}).json()
        assert np.allclose(v.scene.car_center, inspector["car_center"], atol=0.01)
        v.submit("step", wait=True)  # the view does not step an inspector episode behind its back
        assert "inspector" in v.error and c.get(f"/api/episodes/{eid}").json()["steps"] == 2
        v.submit("follow", "nope", wait=True)
        assert "nope" in v.error
