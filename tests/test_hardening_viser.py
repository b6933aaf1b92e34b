"""Issue 10 defect 1: a raw viser client can neither push GUI values past the server's limits nor, with an API key
set, control the view without presenting the key; issue 19 D11: its malformed frames are dropped in one log line."""

from __future__ import annotations

import logging
import time

import pytest
from server_helpers import free_port

from lanechange.core.episode import EpisodeConfig

viser = pytest.importorskip("viser")
msgpack = pytest.importorskip("msgspec.msgpack")
from websockets.exceptions import ConnectionClosed  # noqa: E402
from websockets.frames import CloseCode  # noqa: E402
from websockets.sync.client import connect  # noqa: E402

from lanechange.server.views.viser_view import ViserView  # noqa: E402

KEY = "viser-key"


def raw_client(view: ViserView):
    """A websocket speaking viser's protocol directly (what a browser's client does, without its checks); viser
    counts a client as connected after its first camera message, so it sends one."""
    ws = connect(f"ws://127.0.0.1:{view.port}", subprotocols=[f"viser-v{viser.__version__}"], open_timeout=30)
    camera = {
        "type": "ViewerCameraMessage",
        "wxyz": [1.0, 0.0, 0.0, 0.0],
        "position": [50.0, -24.0, 26.0],
        "fov": 1.0,
        "near": 0.01,
        "far": 1000.0,
        "image_height": 480,
        "image_width": 640,
        "look_at": [50.0, 5.0, 0.0],
        "up_direction": [0.0, 0.0, 1.0],
    }
    ws.send(msgpack.encode(camera))
    return ws


def send_update(ws, handle, value) -> None:
    """The message a client sends when it changes a GUI input (or clicks a button: value True)."""
    ws.send(msgpack.encode({"type": "GuiUpdateMessage", "uuid": handle._impl.uuid, "updates": {"value": value}}))


def wait_for(predicate, timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.05)
    return predicate()


def client_handles(view: ViserView, client_id: int) -> dict:
    """label -> handle of the GUI inputs viser holds for one client."""
    gui = view.server.get_clients()[client_id].gui
    return {h.label: h for h in gui._gui_input_handle_from_uuid.values()}


@pytest.fixture
def open_view():
    view = ViserView("127.0.0.1", free_port(), EpisodeConfig(planner="heuristic", seed=1), max_iterations=500).start()
    view.wait_idle()
    yield view
    view.stop()


def test_gui_values_clamped_to_the_server_limits(open_view):
    g, first = open_view._gui, open_view.episode
    with raw_client(open_view) as ws:
        send_update(ws, g["iterations"], 100_000)
        send_update(ws, g["lam"], 1e308)
        send_update(ws, g["seed"], -5)
        send_update(ws, g["planner"], "no-such-planner")
        assert wait_for(lambda: g["iterations"].value == 100_000 and g["seed"].value == -5)  # viser took them
        send_update(ws, g["new"], True)
        assert wait_for(lambda: open_view.episode is not first)
    cfg = open_view.episode.config
    assert (cfg.iterations, cfg.lam, cfg.seed, cfg.planner) == (500, 1e6, 0, "heuristic")
    open_view.submit("speed", float("nan"), wait=True)
    assert open_view._interval == 1.0 / ViserView.DEFAULT_SPEED and open_view.error == ""


def test_with_an_api_key_the_view_is_read_only_until_the_key():
    view = ViserView("127.0.0.1", free_port(), EpisodeConfig(planner="heuristic", seed=1), api_key=KEY).start()
    try:
        view.wait_idle()
        assert view._gui is None  # no shared controls at all
        with raw_client(view) as ws:
            assert wait_for(lambda: len(view.server.get_clients()) == 1)
            cid = next(iter(view.server.get_clients()))
            assert wait_for(lambda: "Unlock controls" in client_handles(view, cid))
            handles = client_handles(view, cid)
            assert set(handles) == {"API key", "Unlock controls"}
            note = view._key_note[cid]
            assert note.content.startswith("read-only")
            send_update(ws, handles["API key"], "wrong")
            assert wait_for(lambda: handles["API key"].value == "wrong")
            send_update(ws, handles["Unlock controls"], True)
            view.wait_idle()
            time.sleep(0.5)  # give a wrongly accepted key time to build controls (it must not)
            assert cid not in view._unlocked and "New episode" not in client_handles(view, cid)
            # Issue 29 item 5: a wrong key is called wrong, and the field does not keep showing what was typed.
            assert wait_for(lambda: "wrong" in note.content) and handles["API key"].value == ""
            send_update(ws, handles["API key"], KEY)
            assert wait_for(lambda: handles["API key"].value == KEY)
            send_update(ws, handles["Unlock controls"], True)
            assert wait_for(lambda: cid in view._unlocked)
            assert "accepted" in note.content and "read-only" not in view._status.content
            assert handles["API key"].value == ""
            controls = view._unlocked[cid]
            send_update(ws, controls["step"], True)
            assert wait_for(lambda: view.episode.steps == 1)
    finally:
        view.stop()


MALFORMED = (
    b"\xc1 not msgpack",
    msgpack.encode({"type": "NoSuchMessage"}),
    msgpack.encode({"type": "GuiUpdateMessage"}),  # a known type without its fields
    msgpack.encode([1, 2]),
    "a text frame",
)


def close_code(ws) -> int | None:
    """Read until the server closes the connection; its close code (None: still open after the wait)."""
    try:
        while True:
            ws.recv(timeout=30)
    except ConnectionClosed as closed:
        return closed.rcvd.code if closed.rcvd else None
    except TimeoutError:
        return None


def test_malformed_frames_are_dropped_without_a_traceback(caplog, capfd):
    view = ViserView("127.0.0.1", free_port(), EpisodeConfig(planner="heuristic", seed=1), api_key=KEY).start()
    caplog.set_level(logging.INFO)
    try:
        view.wait_idle()
        for frame in MALFORMED:
            with raw_client(view) as ws:  # unauthenticated: no key presented
                ws.send(frame)
                assert close_code(ws) == CloseCode.INVALID_DATA, frame
        assert wait_for(lambda: not view.server.get_clients())  # viser tore every one down
        with raw_client(view) as ws:  # and still serves
            assert wait_for(lambda: len(view.server.get_clients()) == 1)
            cid = next(iter(view.server.get_clients()))
            assert wait_for(lambda: "Unlock controls" in client_handles(view, cid))
    finally:
        view.stop()
    dropped = [r for r in caplog.records if "dropped a malformed frame" in r.getMessage()]
    assert len(dropped) == len(MALFORMED) and all("\n" not in r.getMessage() for r in dropped)
    assert "Traceback" not in caplog.text and "Traceback" not in capfd.readouterr().err
