"""Shared helpers of the server tests: app settings for tests, a real `lanechange serve` process on a free port."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx

from lanechange.server.settings import ServerSettings

REPO = Path(__file__).resolve().parents[1]
FAST = {"iterations": 20, "depth": 10}  # a tiny search budget for tests
TEST_CLIENT_HOST = "testserver"  # the Host header of Starlette's TestClient, allowed in the in-process apps' settings


def make_settings(tmp_path: Path, **changes: object) -> ServerSettings:
    """Settings for an in-process app: temporary store and static dir, no viser, no views."""
    base = ServerSettings(
        db_path=str(tmp_path / "jobs.sqlite"),
        static_dir=str(tmp_path / "static"),
        viser_port=0,
        workers=1,
        start_views=False,
        start_jobs=False,
        warm_up=False,
        allowed_hosts=(TEST_CLIENT_HOST,),
    )
    return base.with_(**changes)


def free_port() -> int:
    """A free TCP port on the loopback interface."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveServer:
    """`lanechange serve` in a subprocess on a free loopback port."""

    def __init__(
        self, db: Path, env: dict[str, str] | None = None, port: int | None = None, log_level: str = "warning"
    ) -> None:
        self.db = db
        self.log_level = log_level  # "info": uvicorn's access log too
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        clean = {k: v for k, v in os.environ.items() if not k.startswith("LANECHANGE_")}
        self.env = {**clean, "LANECHANGE_VISER_PORT": "0", "LANECHANGE_START_VIEWS": "0", **(env or {})}
        self.proc: subprocess.Popen | None = None
        self.log = db.parent / f"server-{self.port}.log"

    def start(self, timeout: float = 60.0) -> LiveServer:
        """Start and wait until /health answers."""
        cmd = [
            sys.executable,
            "-c",
            "import sys; from cli.main import main; sys.exit(main())",
            "serve",
            "--port",
            str(self.port),
            "--db",
            str(self.db),
            "--workers",
            "1",
            "--viser-port",
            "0",
            "--log-level",
            self.log_level,
        ]
        self._fh = open(self.log, "ab")  # noqa: SIM115
        self.proc = subprocess.Popen(cmd, cwd=REPO, env=self.env, stdout=self._fh, stderr=subprocess.STDOUT)
        deadline = time.time() + timeout
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}:\n{self.log.read_text()[-3000:]}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.url + "/health", timeout=1.0).status_code == 200:
                    return self
            time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"server did not start:\n{self.log.read_text()[-3000:]}")

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 30.0) -> int | None:
        """Stop the process (SIGTERM: graceful; SIGKILL: a crash) and wait for it."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._fh.close()
        code = self.proc.returncode
        self.proc = None
        return code

    def __enter__(self) -> LiveServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def sse_events(client: httpx.Client, url: str, timeout: float = 120.0) -> Iterator[tuple[str, dict]]:
    """(event, data) pairs of a server-sent event stream."""
    with client.stream("GET", url, timeout=timeout) as resp:
        resp.raise_for_status()
        event, data = "message", []
        for line in resp.iter_lines():
            if line.startswith("event:"):
                event = line[6:].strip()
            elif line.startswith("data:"):
                data.append(line[5:].strip())
            elif line == "" and data:
                yield event, json.loads("\n".join(data))
                event, data = "message", []
