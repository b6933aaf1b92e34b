"""A `lanechange serve` on a free loopback port for the benches that drive a live server (bench.load, bench.abuse)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 600  # generous: a loaded machine with a cold numba cache starts slowly (a bound, not a timing check)


def free_port() -> int:
    """A port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(
    db: Path, log: Path, env: dict[str, str], args: list[str], log_level: str = "warning"
) -> tuple[subprocess.Popen, str]:
    """`lanechange serve --db db` with `args`, the caller's LANECHANGE_* variables only (`env`), output to `log`;
    returns (process, URL) once /health answers, or raises RuntimeError with the log's tail."""
    port = free_port()
    child_env = {k: v for k, v in os.environ.items() if not k.startswith("LANECHANGE_")}
    child_env.update(env)
    cmd = [sys.executable, "-c", "import sys; from lanechange.cli.main import main; sys.exit(main())", "serve"]
    cmd += ["--port", str(port), "--db", str(db), *args, "--log-level", log_level]
    fh = open(log, "ab")  # noqa: SIM115 - closed with the process
    proc = subprocess.Popen(cmd, cwd=REPO, env=child_env, stdout=fh, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited: {log.read_text()[-2000:]}")
        try:
            if httpx.get(url + "/health", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise RuntimeError(f"server did not start within {START_TIMEOUT_S} s: {log.read_text()[-2000:]}")
