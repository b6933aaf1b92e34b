"""Issue 10 defects 4, 5, 6 and 8 against a real `lanechange serve` on loopback (API key set, recordings on)."""

from __future__ import annotations

import json
import socket

import httpx
import pytest
from server_helpers import FAST, LiveServer

KEY = "hardening-key"
AUTH = {"X-API-Key": KEY}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    db = tmp_path_factory.mktemp("hardening") / "jobs.sqlite"
    env = {"LANECHANGE_API_KEY": KEY, "LANECHANGE_START_JOBS": "0", "LANECHANGE_START_VIEWS": "1"}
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
    status, body = raw_request(server.port, b"GET /health?" + b"a" * 200_000 + b" HTTP/1.1\r\nHost: x\r\n\r\n")
    assert status == 414 and json.loads(body)["errors"][0]["field"] == "url"
    long_id = "b" * 6000
    status, body = raw_request(
        server.port, f"GET /api/episodes/{long_id} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".encode()
    )
    assert status == 404 and len(body) < 500 and b"6000 characters" in body


def test_head_health(server):
    r = httpx.head(server.url + "/health")
    assert r.status_code == 200 and r.content == b""


def make_episode(c: httpx.Client, **body) -> str:
    r = c.post("/api/episodes", json={"settings": dict(FAST), **body}, headers=AUTH)
    assert r.status_code == 201, r.text
    return r.json()["id"]
