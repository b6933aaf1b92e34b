"""schemathesis over the live OpenAPI schema of a real server (auth on, small limits): no 5xx, responses match
their schemas, documented status codes and content types, 401 without the key, bad input rejected."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from server_helpers import LiveServer

SCHEMATHESIS = Path(sys.executable).with_name("schemathesis")
LIMITS = {
    "LANECHANGE_API_KEY": "schema-key",
    "LANECHANGE_MAX_ITERATIONS": "50",
    "LANECHANGE_MAX_DEPTH": "10",
    "LANECHANGE_MAX_STEPS_PER_REQUEST": "3",
    "LANECHANGE_MAX_JOB_EPISODES": "40",
    "LANECHANGE_MAX_LIVE_EPISODES": "16",
}


@pytest.mark.parametrize("key", [True, False], ids=["with-key", "without-key"])
def test_schemathesis_finds_no_server_errors(tmp_path, key):
    """With the key (every operation reachable) and without it (issue 28: 405 before 401, every 401 documented)."""
    with LiveServer(tmp_path / "jobs.sqlite", env=LIMITS) as server:
        cmd = [
            str(SCHEMATHESIS),
            "run",
            f"{server.url}/openapi.json",
            *(["--header", "X-API-Key: schema-key"] if key else []),
            "--checks",
            "all",
            # Cross-field limits (cells × episodes <= max_job_episodes) cannot be written in JSON Schema, so some
            # schema-valid specs are rightly refused.
            # DELETE /api/jobs/{id} cancels (the job and its rows stay readable, as the API specifies), which
            # use_after_free takes for a delete that did not happen; episode deletion is tested in test_server_api.
            "--exclude-checks",
            "positive_data_acceptance,use_after_free",
            # The SSE stream follows a job to its end and a recording replays an episode: both tested elsewhere.
            "--exclude-path-regex",
            "events|recording",
            "--max-examples",
            "8",
            "--seed",
            "7",
            # One worker: hypothesis' lambda descriptions call ast.parse, which CPython 3.11 does not make thread-safe
            # ("AST constructor recursion depth mismatch").
            "--workers",
            "1",
            "--no-shrink",
            "--request-timeout",
            "120",
            # A first request may compile numba kernels (a fresh cache after a core edit): not a latency test.
            "--max-response-time",
            "120",
        ]
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=240, cwd=tmp_path
        )  # its cache dir goes there
        log = server.log.read_text()
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-6000:]
    assert "unhandled error" not in log, log[-4000:]
