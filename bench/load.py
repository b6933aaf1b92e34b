"""Bounded loopback load test of the HTTP service: many concurrent clients poll a job's status while a sweep runs.

    python -m lanechange.bench.load [--clients 200] [--duration 10] [--interval 0] [--episodes 300]
        [--workers 1] [--url URL]

Starts `lanechange serve` on a free loopback port with a temporary store (unless --url names a running server),
submits a sweep, then runs `clients` concurrent pollers of GET /api/jobs/{id} (every 10th request GET /health) for
`duration` seconds, back to back (saturation) or `interval` seconds apart (a UI polling its jobs). Prints one JSON
object: requests/s, latency percentiles (ms), errors, and the job's progress.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from lanechange.bench.server import start_server as serve


def start_server(db: Path, workers: int, log: Path) -> tuple[subprocess.Popen, str]:
    """`lanechange serve` on a free loopback port without the views; (process, URL)."""
    return serve(db, log, {"LANECHANGE_START_VIEWS": "0"}, ["--workers", str(workers), "--viser-port", "0"])


async def _get(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, host: str, path: str) -> int:
    """One keep-alive HTTP/1.1 GET on an open connection; returns the status (the body is read and dropped).

    A minimal client keeps the load generator's own CPU cost far below the server's on this small machine."""
    writer.write(f"GET {path} HTTP/1.1\r\nHost: {host}\r\nAccept: application/json\r\n\r\n".encode())
    await writer.drain()
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split(" ", 2)[1])
    length = next((int(h.split(":", 1)[1]) for h in lines[1:] if h.lower().startswith("content-length:")), None)
    if length is None:
        raise ValueError("response without Content-Length")
    await reader.readexactly(length)
    return status


async def _client(
    url: str, path: str, stop_at: float, interval: float, lat: list[float], errors: list[str], idx: int
) -> None:
    """One poller on its own connection until stop_at (every 10th request is GET /health), `interval` s apart."""
    u = httpx.URL(url)
    host = f"{u.host}:{u.port}"
    reader, writer = await asyncio.open_connection(u.host, u.port)
    k = idx
    try:
        while time.perf_counter() < stop_at:
            k += 1
            target = "/health" if k % 10 == 0 else path
            t0 = time.perf_counter()
            try:
                status = await asyncio.wait_for(_get(reader, writer, host, target), 30.0)
                if status != 200:
                    errors.append(f"{target}: HTTP {status}")
            except (OSError, ValueError, asyncio.IncompleteReadError, TimeoutError) as exc:
                errors.append(f"{target}: {type(exc).__name__}")
                writer.close()
                reader, writer = await asyncio.open_connection(u.host, u.port)
            lat.append(time.perf_counter() - t0)
            if interval > 0:
                await asyncio.sleep(interval)
    finally:
        writer.close()


async def run_load(url: str, job_id: int, clients: int, duration: float, interval: float = 0.0) -> dict[str, Any]:
    """Run the pollers and summarise their latencies."""
    lat: list[float] = []
    errors: list[str] = []
    t0 = time.perf_counter()
    stop_at = t0 + duration
    path = f"/api/jobs/{job_id}"
    if interval > 0:
        await asyncio.sleep(0)
    tasks = []
    for i in range(clients):
        tasks.append(asyncio.create_task(_client(url, path, stop_at, interval, lat, errors, i)))
        if interval > 0:
            await asyncio.sleep(interval / clients)  # spread the pollers' phases over one interval
    await asyncio.gather(*tasks)
    wall = time.perf_counter() - t0
    ms = np.array(lat) * 1e3
    return {
        "clients": clients,
        "interval_s": interval,
        "duration_s": round(wall, 3),
        "requests": len(lat),
        "requests_per_s": round(len(lat) / wall, 1),
        "p50_ms": round(float(np.percentile(ms, 50)), 2),
        "p95_ms": round(float(np.percentile(ms, 95)), 2),
        "p99_ms": round(float(np.percentile(ms, 99)), 2),
        "max_ms": round(float(ms.max()), 2),
        "errors": len(errors),
        "error_samples": sorted(set(errors))[:5],
    }


def main(argv: list[str] | None = None) -> int:
    """Parse flags, start (or use) a server, submit a sweep, load it, print one JSON object."""
    p = argparse.ArgumentParser(prog="python -m lanechange.bench.load", description=__doc__.split("\n\n")[0])
    p.add_argument("--clients", type=int, default=200, help="concurrent pollers (default 200)")
    p.add_argument("--duration", type=float, default=10.0, help="seconds of load (default 10)")
    p.add_argument(
        "--interval", type=float, default=0.0, help="seconds each client waits between polls (default 0: saturate)"
    )
    p.add_argument("--episodes", type=int, default=300, help="episodes per cell of the background sweep")
    p.add_argument("--workers", type=int, default=1, help="job worker processes of the started server")
    p.add_argument("--url", default=None, help="load a running server instead of starting one")
    p.add_argument("--api-key", default=os.environ.get("LANECHANGE_API_KEY"), help="X-API-Key for the submit")
    args = p.parse_args(argv)
    if not 1 <= args.clients <= 2000 or not 0 < args.duration <= 300:
        p.error("--clients must be in 1..2000 and --duration in (0, 300]")

    tmp = tempfile.TemporaryDirectory(prefix="lanechange-load-")
    proc = None
    try:
        url = args.url
        if url is None:
            proc, url = start_server(Path(tmp.name) / "jobs.sqlite", args.workers, Path(tmp.name) / "server.log")
        headers = {"X-API-Key": args.api_key} if args.api_key else {}
        spec = {"planners": ["omniscient"], "lams": [1.0, 2.0], "episodes": args.episodes, "iterations": 50}
        r = httpx.post(url + "/api/jobs", json=spec, headers=headers, timeout=30)
        r.raise_for_status()
        job_id = r.json()["id"]
        time.sleep(1.0)  # let the runner pick it up
        before = httpx.get(f"{url}/api/jobs/{job_id}", timeout=30).json()
        result = asyncio.run(run_load(url, job_id, args.clients, args.duration, args.interval))
        after = httpx.get(f"{url}/api/jobs/{job_id}", timeout=30).json()
        if proc is not None:
            httpx.delete(f"{url}/api/jobs/{job_id}", headers=headers, timeout=30)
        result["endpoint"] = "GET /api/jobs/{id} (every 10th request GET /health)"
        result["job"] = {
            "status_before": before["status"],
            "status_after": after["status"],
            "done_before": before["done"],
            "done_after": after["done"],
            "total": after["total"],
        }
        result["server_workers"] = args.workers if proc is not None else None
        result["cpus"] = os.cpu_count()
        print(json.dumps(result))
        return 0 if result["errors"] == 0 else 1
    finally:
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
        tmp.cleanup()


if __name__ == "__main__":
    sys.exit(main())
