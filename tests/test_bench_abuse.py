"""The short form of `bench.abuse` (issue 10): the probes replayed against a live loopback server find no
5xx, no error body without the ErrorOut shape, no bad key accepted, no WebSocket violation and no leaked socket."""

from __future__ import annotations

import json
import subprocess
import sys

from server_helpers import REPO


def test_quick_abuse_run_is_clean():
    proc = subprocess.run(
        [sys.executable, "-m", "lanechange.bench.abuse", "--quick"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    lines = proc.stdout.strip().splitlines()
    assert lines, f"no summary (exit {proc.returncode}): {proc.stderr[-3000:]}"
    summary = json.loads(lines[-1])
    assert proc.returncode == 0, summary
    assert summary["requests"] > 100 and summary["5xx"] == 0 and summary["close_wait_after"] == 0, summary
    for key in ("shape_violations", "auth_accepted", "ws_violations", "transport_errors"):
        assert summary[key] == [], (key, summary[key])
    assert summary["status_counts"].get("401", 0) >= 50 and summary["status_counts"].get("422", 0) >= 50
