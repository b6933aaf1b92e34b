"""Connection deadlines of `lanechange serve` (issue 19, D5): a client that sends nothing, a request head that never
completes and a body that stalls are all closed by the server (the 408 closes its connection at once, issue 28
item 6); a normal request on the same server still answers."""

from __future__ import annotations

import socket

import httpx
from server_helpers import LiveServer

KEEP_ALIVE_S = 40.0  # the idle keep-alive deadline: a 408 must close sooner than this (issue 28: 5 s after it)
DEADLINES = {
    "LANECHANGE_HEADER_TIMEOUT_S": "1",
    "LANECHANGE_BODY_TIMEOUT_S": "1",
    "LANECHANGE_WARM_UP": "0",
    "LANECHANGE_KEEP_ALIVE_S": str(KEEP_ALIVE_S),
}
WAIT_S = KEEP_ALIVE_S / 2  # far beyond the 1 s deadlines, and well within the keep-alive one


def read_until_closed(sock: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection (socket.timeout if it never does)."""
    sock.settimeout(WAIT_S)
    data = b""
    while chunk := sock.recv(65536):
        data += chunk
    return data


def test_silent_slow_head_and_slow_body_clients_are_closed(tmp_path):
    with LiveServer(tmp_path / "jobs.sqlite", env=DEADLINES) as server:
        addr = ("127.0.0.1", server.port)
        with socket.create_connection(addr) as silent, socket.create_connection(addr) as slow_head:
            slow_head.sendall(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # the head's final blank line never comes
            assert read_until_closed(silent) == b""
            assert read_until_closed(slow_head) == b""
        with socket.create_connection(addr) as slow_body:
            head = b"POST /api/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
            slow_body.sendall(head + b"Content-Length: 100\r\n\r\n" + b'{"episodes":')  # 12 of 100 bytes
            answer = read_until_closed(slow_body)  # closed with the 408, not after the keep-alive deadline
            assert answer.startswith(b"HTTP/1.1 408 "), answer[:200]
            assert b"connection: close" in answer.lower()
            assert b"the body did not arrive within 1 s" in answer
        assert httpx.get(f"{server.url}/health", timeout=30).json()["status"] == "ok"
