"""Issue 10 defects 4, 5, 6 and 8 against a real `lanechange serve` on loopback (API key set, recordings on)."""

from __future__ import annotations

import json
import socket
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
from server_helpers import FAST, LiveServer
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

KEY = "hardening-key"
AUTH = {"X-API-Key": KEY}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    db = tmp_path_factory.mktemp("hardening") / "jobs.sqlite"
    env = {
        "LANECHANGE_API_KEY": KEY,
        "LANECHANGE_START_JOBS": "0",
        "LANECHANGE_START_VIEWS": "1",
        "LANECHANGE_MAX_RECORDING_BUILDS": "1",
    }
    with LiveServer(db, env=env) as s:
        yield s


def raw_request(port: int, head: bytes, body: bytes = b"") -> tuple[int, bytes]:
    """Send one raw HTTP/1.1 request; the status code and the body (the connection is closed after it)."""
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        s.sendall(head + body)
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    status = int(data.split(b" ", 2)[1])
    return status, data.split(b"\r\n\r\n", 1)[1]


def error_names_body(r: httpx.Response, status: int) -> None:
    assert r.status_code == status and r.headers["content-type"].startswith("application/json"), r.text
    assert [e["field"] for e in r.json()["errors"]] == ["body"] and r.json()["detail"].startswith("body"), r.text


# ---------------------------------------------------------------------------------------------------- defect 8
def test_unparsable_bodies_name_the_body(server):
    with httpx.Client(base_url=server.url, headers={**AUTH, "content-type": "application/json"}) as c:
        for body in (b'{"planner": "\xff\xfe"}', b"[" * 20_000 + b"]" * 20_000, b'{"seed": ' + b"9" * 5000 + b"}"):
            error_names_body(c.post("/api/episodes", content=body), 400)


def test_413_is_json_with_and_without_content_length(server):
    with httpx.Client(base_url=server.url, headers={**AUTH, "content-type": "application/json"}) as c:
        error_names_body(c.post("/api/episodes", content=b" " * 100_000), 413)

        def chunks():
            for _ in range(100):
                yield b" " * 1000

        error_names_body(c.post("/api/episodes", content=chunks()), 413)


def test_long_url_414_and_long_id_not_echoed(server):
    status, body = raw_request(server.port, b"GET /health?" + b"a" * 200_000 + b" HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    assert status == 414 and json.loads(body)["errors"][0]["field"] == "url"
    long_id = "b" * 6000
    status, body = raw_request(
        server.port, f"GET /api/episodes/{long_id} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode()
    )
    assert status == 404 and len(body) < 500 and b"6000 characters" in body


def test_head_health(server):
    r = httpx.head(server.url + "/health")
    assert r.status_code == 200 and r.content == b""


def make_episode(c: httpx.Client, **body) -> str:
    r = c.post("/api/episodes", json={"settings": dict(FAST), **body}, headers=AUTH)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def close_wait_sockets(port: int) -> int:
    """Server-side sockets on `port` in CLOSE-WAIT (the peer closed; the server has not): /proc/net/tcp state 08."""
    n = 0
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        if int(local.split(":")[1], 16) == port and state == "08":
            n += 1
    return n


def wait_for(predicate, timeout: float = 30.0) -> bool:
    """Poll `predicate` until true or `timeout` (a bounded wait, not a timing assertion)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return predicate()


# ---------------------------------------------------------------------------------------------------- defect 6
def test_stream_survives_bad_frames_and_closes_cleanly(server):
    with httpx.Client(base_url=server.url, timeout=120) as c:
        eid = make_episode(c, seed=4)
    url = f"ws://127.0.0.1:{server.port}/api/episodes/{eid}/stream?paused=1&interval=0"
    key = {"X-API-Key": KEY}
    with connect(url, open_timeout=30, close_timeout=5, additional_headers=key) as ws:
        assert json.loads(ws.recv(timeout=60))["type"] == "hello"
        ws.send(b"\x00\x01binary")
        err = json.loads(ws.recv(timeout=30))
        assert err["type"] == "error" and err["status"] == 400 and "binary" in err["detail"]
        ws.send('{"cmd": "interval", "value": NaN}')
        err = json.loads(ws.recv(timeout=30))
        assert err["status"] == 422 and "finite" in err["detail"]
        ws.send(json.dumps({"cmd": "x" * 60_000}))
        err = json.loads(ws.recv(timeout=30))
        assert err["status"] == 422 and len(err["detail"]) < 500
        ws.send(json.dumps({"cmd": "step"}))  # the reader is still alive after all of that
        assert json.loads(ws.recv(timeout=120))["step"]["step"] == 1
    with connect(url, open_timeout=30, close_timeout=5, additional_headers=key) as ws:
        assert json.loads(ws.recv(timeout=60))["type"] == "hello"
        ws.send(json.dumps({"cmd": "y" * 200_000}))  # over the frame limit: the server closes the stream
        with pytest.raises(ConnectionClosed) as closed:
            while True:
                ws.recv(timeout=30)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009
    for _ in range(5):  # paused streams whose client leaves after a binary frame
        ws = connect(url, open_timeout=30, additional_headers=key)
        ws.recv(timeout=60)
        ws.send(b"\xff")
        ws.close()
    assert wait_for(lambda: close_wait_sockets(server.port) == 0), close_wait_sockets(server.port)


# ---------------------------------------------------------------------------------------------------- defect 5
def test_step_stops_when_its_client_goes_away(server):
    with httpx.Client(base_url=server.url, timeout=120) as c:
        eid = make_episode(c, planner="pomcpow", seed=5, settings={"iterations": 2000, "depth": 40})
        with pytest.raises(httpx.TimeoutException):
            c.post(f"/api/episodes/{eid}/step", json={"n": 40}, headers=AUTH, timeout=1.0)
        ep = c.get(f"/api/episodes/{eid}").json()  # waits for the episode's lock: the step request has ended
        assert 0 < ep["steps"] < 20 and not ep["done"], ep["steps"]


# ---------------------------------------------------------------------------------------------------- defect 4
def recordings(server) -> list[Path]:
    return sorted((server.db.parent / "recordings").glob("*.rrd"))


def test_recordings_need_the_key_are_cached_shared_and_capped(server):
    with httpx.Client(base_url=server.url, timeout=300) as c:
        eid = make_episode(c, planner="qmdp", seed=6)
        assert c.post(f"/api/episodes/{eid}/step", json={"n": 2}, headers=AUTH).status_code == 200
        url = f"/api/episodes/{eid}/recording.rrd"
        r = c.get(url)
        assert r.status_code == 401 and recordings(server) == []  # building needs the key: nothing was built
        before = len(recordings(server))
        signed = c.post("/api/links", json={"paths": [url]}, headers=AUTH).json()["links"][0]["url"]
        with ThreadPoolExecutor(6) as pool:  # concurrent requests for one recording share one build (a link token)
            answers = list(pool.map(lambda _: c.get(signed), range(6)))
        assert [a.status_code for a in answers] == [200] * 6 and len({a.content for a in answers}) == 1
        assert len(recordings(server)) == before + 1
        assert c.get(url).content == answers[0].content  # built once: served without the key, from disk

        ids = [make_episode(c, planner="pomcpow", seed=10 + k, settings={"iterations": 300, "depth": 20})
               for k in range(4)]  # fmt: skip
        for e in ids:
            assert c.post(f"/api/episodes/{e}/step", json={"n": 3}, headers=AUTH).status_code == 200
        with ThreadPoolExecutor(4) as pool:  # four different recordings at once on a server that builds one
            answers = list(pool.map(lambda e: c.get(f"/api/episodes/{e}/recording.rrd", headers=AUTH), ids))
        codes = [a.status_code for a in answers]
        assert set(codes) <= {200, 503} and 503 in codes, codes
        assert all(
            a.headers["retry-after"] == "5" and "retry" in a.json()["detail"] for a in answers if a.status_code == 503
        )
        assert len(recordings(server)) == before + 1 + codes.count(200)
        assert c.get("/health", timeout=30).status_code == 200
