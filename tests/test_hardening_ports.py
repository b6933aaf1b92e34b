"""Issue 10 defect 3: a port left in TIME-WAIT by a killed server is free to a restart (checked as uvicorn binds)."""

from __future__ import annotations

import socket

import pytest
from server_helpers import LiveServer, free_port

from lanechange.server.ports import port_free


def time_wait_port() -> int:
    """A loopback port whose server side closed first: that socket sits in TIME-WAIT, nothing listens."""
    port = free_port()
    with socket.socket() as srv:
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", port))
        srv.listen(1)
        cli = socket.create_connection(("127.0.0.1", port))
        conn, _ = srv.accept()
        conn.close()  # the server closes first: TIME-WAIT is on its side, on `port`
        cli.recv(1)
        cli.close()
    return port


def test_time_wait_port_is_free_and_a_server_starts_on_it(tmp_path):
    port = time_wait_port()
    with socket.socket() as plain, pytest.raises(OSError):  # what the old check did: refused
        plain.bind(("127.0.0.1", port))
    assert port_free("127.0.0.1", port)
    with LiveServer(tmp_path / "jobs.sqlite", env={"LANECHANGE_START_JOBS": "0"}, port=port) as server:
        assert server.port == port
        assert not port_free("127.0.0.1", port)  # a listening port is still refused
