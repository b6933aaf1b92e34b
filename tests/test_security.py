"""Security probes of a real keyed `lanechange serve` (issue 28 items 2-4 and 7): the key never in a URL nor in the
access log, wrong keys throttled per client and in total on every route, idle sockets unable to push /health into
503 or starve another client, the browser headers on every response, and the Host allow-list that stops a
DNS-rebinding page.  Other clients are other loopback source addresses (127.0.0.2, 127.0.0.3: Linux routes all of
127.0.0.0/8 to lo), so "per client" is tested with real peers."""

from __future__ import annotations

import json
import re
import socket

import httpx
import pytest
from server_helpers import FAST, REPO, LiveServer
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from lanechange.server.browser import host_name
from lanechange.server.http_protocol import redact
from lanechange.server.security import LinkSigner

KEY = "security-probe-key-0123456789"
AUTH = {"X-API-Key": KEY}
QUICK = {"LANECHANGE_WARM_UP": "0"}  # the probes plan with the heuristic planner only: no kernels to compile
OTHER_A, OTHER_B, OTHER_C = "127.0.0.2", "127.0.0.3", "127.0.0.4"


def client_from(server: LiveServer, address: str, **kw) -> httpx.Client:
    """An httpx client whose connections leave from loopback `address` (another peer to the server)."""
    return httpx.Client(base_url=server.url, transport=httpx.HTTPTransport(local_address=address), timeout=60, **kw)


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    db = tmp_path_factory.mktemp("security") / "jobs.sqlite"
    env = {**QUICK, "LANECHANGE_API_KEY": KEY, "LANECHANGE_START_VIEWS": "1"}
    with LiveServer(db, env=env, log_level="info") as srv:
        yield srv


def episode(c: httpx.Client, steps: int = 1) -> str:
    r = c.post("/api/episodes", json={"planner": "heuristic", "seed": 3, "settings": FAST}, headers=AUTH)
    assert r.status_code == 201, r.text
    eid = r.json()["id"]
    assert c.post(f"/api/episodes/{eid}/step", json={"n": steps}, headers=AUTH).status_code == 200
    return eid


# ------------------------------------------------------------------------------------------- the key and the URLs
def test_link_tokens_open_one_resource_until_they_expire():
    clock = [1000.0]
    signer = LinkSigner(ttl_s=60, clock=lambda: clock[0])
    token, expiry = signer.sign("recording", "/api/episodes/a/recording.rrd")
    assert expiry == 1060 and signer.verify("recording", "/api/episodes/a/recording.rrd", token)
    assert not signer.verify("recording", "/api/episodes/b/recording.rrd", token)  # another resource
    assert not signer.verify("stream", "/api/episodes/a/recording.rrd", token)  # another purpose
    assert not signer.verify("recording", "/api/episodes/a/recording.rrd", f"{expiry + 999}{token[4:]}")  # forged
    clock[0] = 1061.0
    assert not signer.verify("recording", "/api/episodes/a/recording.rrd", token)  # expired
    other = LinkSigner(ttl_s=60, clock=lambda: 1000.0)  # another server (a restart): its own secret
    assert not other.verify("recording", "/api/episodes/a/recording.rrd", token)


def test_redaction_of_query_secrets():
    line = '127.0.0.1:5 - "GET /api/x/recording.rrd?token=123.abc&steps=2&api_key=k%20y HTTP/1.1" 200'
    assert (
        redact(line)
        == '127.0.0.1:5 - "GET /api/x/recording.rrd?token=[redacted]&steps=2&api_key=[redacted] HTTP/1.1" 200'
    )


def test_no_key_in_urls_or_in_the_access_log(keyed):
    """The whole keyed workflow over HTTP and the stream; the key and every token stay out of the log."""
    tokens = []
    with httpx.Client(base_url=keyed.url, timeout=120) as c:
        eid = episode(c, steps=2)
        rrd = f"/api/episodes/{eid}/recording.rrd"
        assert c.get(rrd, params={"api_key": KEY}).status_code == 401  # a key in the URL opens nothing
        assert c.post(f"/api/episodes/{eid}/step", params={"api_key": KEY}).status_code == 401
        links = c.post("/api/links", json={"paths": [rrd, f"/api/episodes/{eid}/stream"]}, headers=AUTH)
        assert links.status_code == 200, links.text
        rec, stream = links.json()["links"]
        tokens += [rec["url"].split("token=")[1], stream["url"].split("token=")[1]]
        assert c.get(stream["url"].replace("/stream", "/recording.rrd")).status_code == 401  # another resource's
        assert c.get(rec["url"]).status_code == 200  # its own token builds it
        assert c.post("/api/links", json={"paths": ["/api/jobs"]}, headers=AUTH).status_code == 422
        assert c.post("/api/links", json={"paths": [rrd]}).status_code == 401  # minting needs the key
        ws_url = keyed.url.replace("http://", "ws://")
        with connect(f"{ws_url}{stream['url']}&steps=1&interval=0", open_timeout=30) as ws:  # the stream's token
            assert json.loads(ws.recv(timeout=60))["type"] == "hello"
        with connect(f"{ws_url}/api/episodes/{eid}/stream?steps=1&interval=0", open_timeout=30) as ws:
            ws.send(json.dumps({"cmd": "auth", "key": KEY}))  # first-message auth
            assert json.loads(ws.recv(timeout=60))["type"] == "hello"
        with connect(f"{ws_url}/api/episodes/{eid}/stream?api_key={KEY}", open_timeout=30) as ws:
            ws.send(json.dumps({"cmd": "play"}))
            assert json.loads(ws.recv(timeout=60))["status"] == 401  # the URL's key is not read
            with pytest.raises(ConnectionClosed):
                ws.recv(timeout=30)
        job = c.get(f"/api/jobs/{c.post('/api/jobs', json={'planners': ['heuristic']}, headers=AUTH).json()['id']}")
        assert KEY not in job.text
    log = keyed.log.read_text()
    assert "recording.rrd?token=[redacted]" in log and "api_key=[redacted]" in log  # the access log is on
    assert KEY not in log
    for token in tokens:
        assert token.split(".")[1] not in log
    ui = "\n".join(p.read_text() for p in [REPO / "static" / "index.html", *(REPO / "static" / "js").glob("*.js")])
    assert "api_key" not in ui  # the UI builds no URL with the key


# ------------------------------------------------------------------------------------------------------ guessing
def test_wrong_keys_are_throttled_per_client_and_in_total_on_every_route(tmp_path):
    env = {
        **QUICK,
        "LANECHANGE_API_KEY": KEY,
        "LANECHANGE_KEY_ATTEMPTS_PER_CLIENT": "5",
        "LANECHANGE_KEY_ATTEMPTS_TOTAL": "12",
    }
    with LiveServer(tmp_path / "jobs.sqlite", env=env) as srv:
        with client_from(srv, OTHER_A) as a, client_from(srv, OTHER_B) as b, client_from(srv, OTHER_C) as c:
            eid = episode(b)
            codes = [a.get("/api/auth", headers={"X-API-Key": f"guess{i}"}).status_code for i in range(20)]
            assert codes[:5] == [200] * 5 and set(codes[5:]) == {429}, codes  # 1,223 in 10 s before: 5 now
            for method, path in (("POST", "/api/jobs"), ("GET", f"/api/episodes/{eid}"), ("GET", "/health")):
                r = a.request(method, path, headers={"X-API-Key": "guess"})
                assert r.status_code == 429 and 0 < int(r.headers["retry-after"]) <= 60, (path, r.status_code)
            r = a.get(f"/api/episodes/{eid}/recording.rrd", params={"token": "1.forged"})
            assert r.status_code == 429  # a guessed token is a guess too
            assert a.get("/api/auth", headers=AUTH).status_code == 429  # refused unchecked: even the right key
            assert a.get("/health").status_code == 200  # without a key nothing is refused
            assert b.get("/api/auth", headers=AUTH).json() == {"required": True, "ok": True}  # another client
            for i in range(5):
                assert b.get("/api/auth", headers={"X-API-Key": f"b{i}"}).status_code == 200
            assert c.post("/api/jobs", json={}, headers={"X-API-Key": "c0"}).status_code == 401
            for i in range(2):  # 5 + 5 + 2: the total reached, every client is refused
                c.get("/api/auth", headers={"X-API-Key": f"c{i + 1}"})
            assert c.get("/api/auth", headers=AUTH).status_code == 429
            ws = connect(srv.url.replace("http://", "ws://") + f"/api/episodes/{eid}/stream", close_timeout=1)
            # A throttled client is refused before its first message is read: no guessing by the stream either.
            assert json.loads(ws.recv(timeout=30))["status"] == 429
            with pytest.raises(ConnectionClosed):
                ws.recv(timeout=30)


# ------------------------------------------------------------------------------------------------- idle sockets
def idle_sockets(port: int, n: int, address: str) -> list[socket.socket]:
    """n connections from `address` that never send a byte."""
    socks = []
    for _ in range(n):
        s = socket.socket()
        s.bind((address, 0))
        s.connect(("127.0.0.1", port))
        socks.append(s)
    return socks


@pytest.fixture(scope="module")
def capped(tmp_path_factory):
    """A server without a key, with small connection caps and two more allowed host names."""
    env = {
        **QUICK,
        "LANECHANGE_MAX_CONNECTIONS": "100",
        "LANECHANGE_MAX_CONNECTIONS_PER_CLIENT": "60",
        "LANECHANGE_HEADER_TIMEOUT_S": "30",  # the idle sockets stay while the probes run
        "LANECHANGE_ALLOWED_HOSTS": "lab.example, Box:9",
    }
    with LiveServer(tmp_path_factory.mktemp("capped") / "jobs.sqlite", env=env) as srv:
        yield srv


def test_idle_sockets_neither_stop_health_nor_starve_another_client(capped):
    srv = capped
    socks = idle_sockets(srv.port, 500, OTHER_A)  # issue 28: 500 idle sockets kept /health at 503
    try:
        with client_from(srv, OTHER_A) as a, client_from(srv, OTHER_B) as b, client_from(srv, OTHER_C) as c:
            assert a.get("/health").status_code == 200  # beyond its client's cap, /health is still answered
            r = a.get("/api/jobs")
            assert r.status_code == 503 and r.headers["retry-after"] and "at most 60" in r.json()["detail"]
            assert b.get("/api/jobs").status_code == 200  # another client is not starved
            socks += idle_sockets(srv.port, 60, OTHER_B)  # 60 + 60 counted: over the server's cap of 100
            assert c.get("/health").status_code == 200
            r = c.get("/api/jobs")
            assert r.status_code == 503 and "cap of 100" in r.json()["detail"], r.text
    finally:
        for s in socks:
            s.close()


# ------------------------------------------------------------------------------------------ headers and the Host
def security_headers_ok(r: httpx.Response) -> None:
    assert r.headers.get("x-content-type-options") == "nosniff", r.url
    assert r.headers.get("referrer-policy") == "no-referrer", r.url
    assert "frame-ancestors 'none'" in r.headers.get("content-security-policy", ""), r.url


def test_security_headers_on_every_response(keyed):
    with httpx.Client(base_url=keyed.url, timeout=120) as c:
        eid = episode(c)
        answers = [
            c.get("/"),
            c.get("/js/api.js"),
            c.get("/style.css"),
            c.get("/api/jobs"),
            c.get("/api/episodes/nope"),
            c.post("/api/jobs", json={}),  # 401
            c.get("/openapi.json"),
            c.get(f"/api/episodes/{eid}/recording.rrd", headers=AUTH),
            c.get("/health"),
            c.get("/api/episodes/x/decision", params={"max_nodes": 0}),  # 422
        ]
        for r in answers:
            security_headers_ok(r)
        ui_csp = answers[0].headers["content-security-policy"]
        assert "script-src 'self';" in ui_csp and "unsafe-inline" not in ui_csp.split("style-src-attr")[0]
        docs = c.get("/docs")
        security_headers_ok(docs)
        assert "script-src 'self';" in docs.headers["content-security-policy"]
        assert not re.search(r"<script(?![^>]*\bsrc=)[^>]*>", docs.text)  # no inline script
        assert c.get("/docs-assets/init.js").status_code == 200
        guide = c.get("/guide/index.html")  # built by `make guide` (make test builds it first)
        if guide.status_code == 200:
            security_headers_ok(guide)
        viewer = c.get("/rerun/")
        if viewer.status_code == 200:  # the rerun wheel ships its web viewer: its own policy, kept
            assert "wasm-unsafe-eval" in viewer.headers["content-security-policy"]
            security_headers_ok(viewer)
        assert len(c.get("/rerun/" + "x" * 7000).json()["detail"]) < 300  # a long name is not echoed whole


def test_the_ui_has_no_inline_script_style_element_or_handler():
    """What the UI's CSP would block: inline <script>, <style> elements, on*= handler attributes, javascript: URLs."""
    for path in [REPO / "static" / "index.html", *(REPO / "static" / "js").glob("*.js")]:
        text = path.read_text()
        assert not re.search(r"<script(?![^>]*\bsrc=)[^>]*>", text), path
        assert "<style" not in text and "javascript:" not in text, path
        assert not re.search(r"<[a-z][^>]*\son[a-z]+\s*=", text), path


def raw_get(port: int, host: bytes, path: bytes = b"/api/jobs", extra: bytes = b"", head_only: bool = False) -> bytes:
    """The answer to a GET with this Host header, over a raw socket (httpx sets its own Host); with `head_only`,
    the status line and headers alone (a WebSocket upgrade stays open)."""
    connection = b"" if head_only else b"Connection: close\r\n"
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        s.sendall(b"GET " + path + b" HTTP/1.1\r\nHost: " + host + b"\r\n" + connection + extra + b"\r\n")
        data = b""
        while (chunk := s.recv(65536)) and not (head_only and b"\r\n\r\n" in data + chunk):
            data += chunk
        data += chunk
    return data


def test_host_allow_list_stops_a_dns_rebinding_request(keyed):
    port = str(keyed.port).encode()
    for host in (b"localhost:" + port, b"127.0.0.1:" + port, b"[::1]:" + port, b"LOCALHOST"):
        assert raw_get(keyed.port, host).startswith(b"HTTP/1.1 200 "), host
    # A page on rebind.attacker.example whose name now resolves to 127.0.0.1 sends its own Host (and Origin).
    answer = raw_get(
        keyed.port, b"rebind.attacker.example:" + port, extra=b"Origin: http://rebind.attacker.example\r\n"
    )
    assert answer.startswith(b"HTTP/1.1 400 "), answer[:100]
    body = json.loads(answer.split(b"\r\n\r\n", 1)[1])
    assert body["errors"][0]["field"] == "host" and "rebind.attacker.example" in body["detail"]
    assert b'"jobs"' not in answer
    long_host = raw_get(keyed.port, b"a" * 5000 + b".example")
    assert long_host.startswith(b"HTTP/1.1 400 ") and len(long_host) < 2000  # the Host is not echoed whole
    upgrade = b"Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
    upgrade += b"Sec-WebSocket-Version: 13\r\n"
    stream = b"/api/episodes/x/stream"
    assert raw_get(keyed.port, b"127.0.0.1", stream, upgrade, head_only=True).startswith(b"HTTP/1.1 101 ")
    refused = raw_get(keyed.port, b"rebind.attacker.example", stream, upgrade, head_only=True)
    assert refused.startswith(b"HTTP/1.1 403 "), refused[:100]


def test_allowed_hosts_setting(capped):
    assert raw_get(capped.port, b"lab.example:8000").startswith(b"HTTP/1.1 200 ")
    assert raw_get(capped.port, b"box").startswith(b"HTTP/1.1 200 ")
    assert raw_get(capped.port, b"other.example").startswith(b"HTTP/1.1 400 ")


def test_host_names():
    assert host_name("[::1]:8000") == "[::1]" and host_name("LocalHost:1") == "localhost"
    assert host_name("127.0.0.1") == "127.0.0.1" and host_name("::1") == "::1"
