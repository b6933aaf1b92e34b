"""ServerSettings from defaults, LANECHANGE_* variables and flags; `lanechange serve` flag checks."""

from __future__ import annotations

import os

import pytest

from lanechange.cli.main import main
from lanechange.server.settings import ServerSettings


def test_defaults_are_safe():
    s = ServerSettings.from_env({})
    assert s.host == "127.0.0.1" and s.port == 8000 and s.viser_port == 8080
    assert s.api_key is None and s.cors_origins == ()
    assert s.db_path.endswith("jobs.sqlite")
    assert s.planning_threads() == (os.cpu_count() or 1)  # steps planning at once: one per core


def test_environment_then_overrides():
    env = {
        "LANECHANGE_API_KEY": "123",
        "LANECHANGE_CORS_ORIGINS": "http://a.example, http://b.example",
        "LANECHANGE_PORT": "9000",
        "LANECHANGE_DB": "/tmp/x.sqlite",
        "LANECHANGE_MAX_ITERATIONS": "77",
        "LANECHANGE_STREAM_INTERVAL": "0.05",
        "LANECHANGE_START_VIEWS": "0",
        "LANECHANGE_WORKERS": "3",
        "LANECHANGE_MAX_PLANNING": "5",
    }
    s = ServerSettings.from_env(env, port=9100, workers=None)
    assert s.api_key == "123" and s.cors_origins == ("http://a.example", "http://b.example")
    assert s.port == 9100 and s.workers == 3  # a None override keeps the environment's value
    assert s.db_path == "/tmp/x.sqlite" and s.max_iterations == 77 and s.stream_interval == 0.05
    assert s.start_views is False
    assert s.planning_threads() == 5


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["serve", "--port", "70000"], "--port"),
        (["serve", "--workers", "0"], "--workers"),
        (["serve", "--viser-port", "-1"], "--viser-port"),
    ],
)
def test_serve_rejects_bad_flags(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_serve_rejects_bad_environment(monkeypatch, capsys):
    monkeypatch.setenv("LANECHANGE_PORT", "eighty")
    assert main(["serve"]) == 2
    assert "LANECHANGE_" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--port", "--viser-port"])
def test_serve_refuses_a_port_in_use(flag, capsys):
    """A taken port is an error at once, never a silent move to the next port (viser's habit)."""
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        other = "--viser-port" if flag == "--port" else "--port"
        with socket.socket() as free:
            free.bind(("127.0.0.1", 0))
            free_port = free.getsockname()[1]
        assert main(["serve", flag, str(port), other, str(free_port)]) == 2
    assert f"{flag} {port} is already in use" in capsys.readouterr().err


@pytest.mark.parametrize("changes", [{"max_iterations": 10**7}, {"max_iterations": 0}, {"max_depth": 5000}])
def test_service_caps_stay_within_core_bounds(changes):
    """A service may lower the search budget's limit, never raise it above core.bounds (one limit per field)."""
    from lanechange.server.settings import ServerSettings

    with pytest.raises(ValueError, match="must be within"):
        ServerSettings(**changes)
