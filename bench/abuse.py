"""Bounded loopback abuse run of the HTTP service: the probes of issue 10 replayed against a live server.

    python -m lanechange.bench.abuse [--quick] [--url URL] [--load-only]

Starts `lanechange serve` on a free loopback port with a temporary store, an API key and the views on (or uses
--url, a loopback server started with LANECHANGE_API_KEY=abuse-key), then, while a poller measures GET /health,
sends: malformed and out-of-range requests to every endpoint (bad JSON, bad UTF-8, over-deep JSON, over-long
integers, NaN and absurd values of every bounded field, huge bodies with and without Content-Length, over-long URLs
and ids, absurd job grids), API-key variants on every mutating route, WebSocket streams fed bad frames and dropped
mid-stream, concurrent heavy steps whose clients give up, a flood of recording requests, and issue 28's mixed load
(20 clients stepping 1000-iteration POMCPOW episodes while 5 fetch their largest decision trees; `health_in_load`
and `load` in the summary; --load-only runs it alone).  Prints one JSON
object: requests tried, status counts, 5xx, error bodies without the ErrorOut shape, auth variants that got through,
WebSocket protocol violations and sockets left in CLOSE-WAIT, /health latency (max, p50), the server's RSS before
and after.  Exit code 0 when nothing failed.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from lanechange.bench.server import free_port
from lanechange.bench.server import start_server as serve

KEY = "abuse-key"
QUICK = {"repeat": 1, "auth_repeat": 1, "websockets": 6, "heavy": 2, "recordings": 6, "trees": 6, "slow": 6,
         "steppers": 2, "tree_clients": 1, "load_s": 8}  # fmt: skip
CLOSE_WAIT_S = 60.0  # bounded wait for sockets the clients dropped (an abandoned step ends after its current step)
FULL = {"repeat": 4, "auth_repeat": 3, "websockets": 250, "heavy": 20, "recordings": 45, "trees": 20, "slow": 100,
        "steppers": 20, "tree_clients": 5, "load_s": 60}  # fmt: skip
LOAD_ITERATIONS = 1000  # the issue 28 load: 1000-iteration POMCPOW episodes stepped, and their largest trees fetched
STEPS_PER_FETCH = 4  # a tree client steps its episode (a new tree to build) after this many fetches
TREE_QUERY = {"max_nodes": 20000, "rollouts": "true"}  # issue 19 D2: the largest decision a request may ask for


UNTHROTTLED = 10**9  # wrong keys allowed per window on the bench's server (see start_server)
SLOW_DEADLINE_S = (
    2  # the head / body deadlines the bench's server runs with (10 s by default), so slow clients end soon
)


def start_server(db: Path, log: Path) -> tuple[subprocess.Popen, str]:
    """`lanechange serve` on a free loopback port with the API key and the views on, and short connection deadlines;
    (process, URL)."""
    env = {
        "LANECHANGE_API_KEY": KEY,
        "LANECHANGE_START_VIEWS": "1",
        "LANECHANGE_HEADER_TIMEOUT_S": str(SLOW_DEADLINE_S),
        "LANECHANGE_BODY_TIMEOUT_S": str(SLOW_DEADLINE_S),
        # The probes send hundreds of wrong keys on purpose; throttled, the later probes' right key would be refused
        # too (429).  The throttle has its own probe (tests/test_security.py).
        "LANECHANGE_KEY_ATTEMPTS_PER_CLIENT": str(UNTHROTTLED),
        "LANECHANGE_KEY_ATTEMPTS_TOTAL": str(UNTHROTTLED),
    }
    return serve(db, log, env, ["--workers", "1", "--viser-port", str(free_port())], log_level="error")


def rss_mb(pid: int | None) -> float | None:
    """Resident memory of a process in MiB (None when unknown)."""
    if pid is None:
        return None
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def close_wait(port: int) -> int:
    """Sockets on `port` in CLOSE-WAIT (/proc/net/tcp state 08)."""
    n = 0
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        parts = line.split()
        if int(parts[1].split(":")[1], 16) == port and parts[3] == "08":
            n += 1
    return n


class Tally:
    """Thread-safe counters of what the probes saw."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.status: Counter[str] = Counter()
        self.shape_violations: list[str] = []
        self.auth_accepted: list[str] = []
        self.ws_violations: list[str] = []
        self.transport_errors: list[str] = []

    def response(self, what: str, r: httpx.Response) -> None:
        with self.lock:
            self.status[str(r.status_code)] += 1
            if 400 <= r.status_code < 500 and r.status_code != 404:
                try:
                    body = r.json()
                    ok = isinstance(body.get("detail"), str) and len(body["detail"]) < 2000
                    ok = ok and (r.status_code in (401, 409) or bool(body.get("errors")))
                except ValueError:
                    ok = False
                if not ok:
                    self.shape_violations.append(f"{what}: {r.status_code} {r.text[:120]!r}")

    def error(self, what: str, exc: Exception) -> None:
        with self.lock:
            self.transport_errors.append(f"{what}: {type(exc).__name__}")


def bad_requests(c: httpx.Client, t: Tally, repeat: int) -> None:
    """Malformed and out-of-range bodies, URLs and ids against every endpoint family."""
    from lanechange.core.bounds import EPISODE_BOUNDS

    auth = {"X-API-Key": KEY}
    js = {**auth, "content-type": "application/json"}
    raw_bodies = [
        b"{", b"[]", b"null", b'{"planner": "\xff\xfe"}', b"[" * 20_000 + b"]" * 20_000,
        b'{"seed": ' + b"9" * 5000 + b"}", b'{"lam": NaN}', b'{"lam": Infinity}', b'{"lam": "1"}', b'{"bogus": 1}',
    ]  # fmt: skip
    episode_values: list[dict[str, Any]] = []
    for field, b in EPISODE_BOUNDS.items():
        target = {"iterations": "settings", "depth": "settings"}.get(field)
        for v in (b.lo - 1, b.hi * 10 + 1, 1e308, -1e308, "x", None, True):
            episode_values.append({"settings": {field: v}} if target else {field: v})
    job_values = [
        {"expansions": [1e308]}, {"lams": [1e308]}, {"rhos": [float("1e300")]}, {"seed": 2**63 - 1, "episodes": 5},
        {"planners": ["x" * 10_000]}, {"episodes": 10**9}, {"lams": list(range(5000))}, {"study": "nope"},
    ]  # fmt: skip
    for _ in range(repeat):
        for body in raw_bodies:
            _try(t, "raw body", lambda b=body: c.post("/api/episodes", content=b, headers=js))
            _try(t, "raw job body", lambda b=body: c.post("/api/jobs", content=b, headers=js))
        for body in episode_values:
            _try(t, f"episode {body}", lambda b=body: c.post("/api/episodes", json=b, headers=auth))
        for body in job_values:
            _try(
                t,
                f"job {str(body)[:60]}",
                lambda b=body: c.post("/api/jobs", json={"planners": ["heuristic"], **b}, headers=auth),
            )
        _try(t, "413 length", lambda: c.post("/api/episodes", content=b" " * 200_000, headers=js))
        _try(t, "413 chunked", lambda: c.post("/api/episodes", content=iter([b" " * 10_000] * 20), headers=js))
        paths = (
            "/api/episodes/" + "a" * 6000,
            "/api/jobs/" + "9" * 6000,
            "/api/episodes/x/decision?max_nodes=-1",
            "/api/episodes/x/belief?bins=1e9",
            "/api/jobs?limit=abc",
            "/api/jobs/1/episodes?offset=-5",
        )
        for path in paths:
            _try(t, f"GET {path[:40]}", lambda p=path: c.get(p))
        _try(t, "HEAD /health", lambda: c.head("/health"))
        _try(t, "long URL", lambda: _raw_status(c, "/health?" + "a" * 200_000))


def _raw_status(c: httpx.Client, target: str) -> httpx.Response:
    """A GET whose URL httpx refuses to build, sent over a raw socket; a Response with its status and body."""
    url = httpx.URL(str(c.base_url))
    with socket.create_connection((url.host, url.port), timeout=30) as s:
        s.sendall(f"GET {target} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode())
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    return httpx.Response(int(head.split(b" ", 2)[1]), content=body, headers={"content-type": "application/json"})


def _try(t: Tally, what: str, call: Any) -> httpx.Response | None:
    try:
        r = call()
    except (httpx.HTTPError, OSError) as exc:
        t.error(what, exc)
        return None
    t.response(what, r)
    return r


def auth_variants(c: httpx.Client, t: Tally, episode: str, repeat: int) -> None:
    """Every mutating route with a missing, empty, wrong, near-miss, over-long or non-ASCII key: all must be 401."""
    keys: list[dict[str, Any]] = [{}, {"X-API-Key": ""}, {"X-API-Key": "wrong"}, {"X-API-Key": KEY.upper()},
                                  {"X-API-Key": KEY + "x"}, {"X-API-Key": KEY[:-1]}, {"X-API-Key": "k" * 8000},
                                  {"Authorization": f"Bearer {KEY}"}, {"x-api-key": "é".encode()}]  # fmt: skip
    routes = [("POST", "/api/episodes", {"json": {}}), ("POST", f"/api/episodes/{episode}/step", {"json": {"n": 1}}),
              ("DELETE", f"/api/episodes/{episode}", {}), ("POST", "/api/jobs", {"json": {"planners": ["heuristic"]}}),
              ("DELETE", "/api/jobs/1", {}), ("GET", f"/api/episodes/{episode}/recording.rrd", {})]  # fmt: skip
    for _ in range(repeat):
        for headers in keys:
            for method, path, kw in routes:
                r = _try(
                    t,
                    f"auth {method} {path}",
                    lambda m=method, p=path, k=kw, h=headers: c.request(m, p, headers=h, **k),
                )
                if r is not None and r.status_code != 401:
                    t.auth_accepted.append(f"{method} {path} {list(headers)}: {r.status_code}")
        # A key in the query string counts nowhere (issue 28 item 2): URLs land in access logs.
        for method, path, kw in routes:
            r = _try(t, "query key", lambda m=method, p=path, k=kw: c.request(m, f"{p}?api_key={KEY}", **k))
            if r is not None and r.status_code != 401:
                t.auth_accepted.append(f"query key on {method} {path}: {r.status_code}")


def websockets_probe(url: str, t: Tally, episode: str, n: int) -> None:
    """Streams fed binary frames, NaN intervals, huge unknown commands and dropped mid-stream."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    ws_url = url.replace("http://", "ws://") + f"/api/episodes/{episode}/stream?paused=1&interval=0"
    frames: list[Any] = [
        b"\x00binary",
        '{"cmd": "interval", "value": NaN}',
        "not json",
        "[1, 2]",
        json.dumps({"cmd": "z" * 50_000}),
        json.dumps({"cmd": "interval", "value": 1e308}),
    ]

    def one(k: int) -> None:
        try:
            with connect(ws_url, open_timeout=60, close_timeout=5) as ws:
                ws.send(json.dumps({"cmd": "auth", "key": KEY}))  # first-message auth, as a browser would
                if json.loads(ws.recv(timeout=60)).get("type") != "hello":
                    t.ws_violations.append("no hello")
                for frame in frames[: 1 + k % len(frames)]:
                    ws.send(frame)
                    msg = json.loads(ws.recv(timeout=60))
                    if msg.get("type") != "error" or len(msg.get("detail", "")) > 2000:
                        t.ws_violations.append(f"frame {str(frame)[:20]!r}: {str(msg)[:80]}")
                if k % 3 == 0:
                    ws.send(json.dumps({"cmd": "y" * 200_000}))  # over the frame limit: a clean close
                    try:
                        while True:
                            ws.recv(timeout=30)
                    except ConnectionClosed:
                        pass
                # else: dropped without a close handshake by leaving the block
        except Exception as exc:  # noqa: BLE001 - every failure is counted
            t.ws_violations.append(f"stream {k}: {type(exc).__name__}: {exc}"[:160])

    with ThreadPoolExecutor(8) as pool:
        list(pool.map(one, range(n)))


def heavy_steps(c: httpx.Client, t: Tally, n: int) -> None:
    """n clients each start a heavy episode and ask for 30 steps, giving up after a second."""
    auth = {"X-API-Key": KEY}

    def one(k: int) -> None:
        body = {"planner": "pomcpow", "seed": 100 + k, "settings": {"iterations": 5000, "collect_rollouts": True}}
        r = _try(t, "heavy create", lambda: c.post("/api/episodes", json=body, headers=auth, timeout=120))
        if r is None or r.status_code != 201:
            return
        try:
            c.post(f"/api/episodes/{r.json()['id']}/step", json={"n": 30}, headers=auth, timeout=1.0)
        except httpx.TimeoutException:
            pass  # the point: the client has gone away

    with ThreadPoolExecutor(n) as pool:
        list(pool.map(one, range(n)))


def recording_flood(c: httpx.Client, t: Tally, n: int) -> None:
    """n concurrent recording requests over a few fresh episodes (with the key)."""
    auth = {"X-API-Key": KEY}
    ids = []
    for k in range(3):
        r = c.post("/api/episodes", json={"planner": "qmdp", "seed": 200 + k, "settings": {"iterations": 200}},
                   headers=auth, timeout=120)  # fmt: skip
        c.post(f"/api/episodes/{r.json()['id']}/step", json={"n": 3}, headers=auth, timeout=120)
        ids.append(r.json()["id"])
    with ThreadPoolExecutor(min(n, 16)) as pool:
        list(pool.map(lambda k: _try(t, "recording", lambda: c.get(f"/api/episodes/{ids[k % 3]}/recording.rrd",
                                                                    headers=auth, timeout=300)), range(n)))  # fmt: skip


def tree_flood(c: httpx.Client, t: Tally, n: int) -> float:
    """n concurrent requests for the largest decision tree (rollouts, max_nodes 20000) of a 1000-iteration
    episode, half without the key (issue 19, D2): each 200, 401 or 503 + Retry-After, never a stalled loop.
    Returns when the flood began (after the episode planned), the start of the phase's /health window."""
    auth = {"X-API-Key": KEY}
    body = {
        "planner": "pomcpow",
        "seed": 300,
        "settings": {"iterations": 1000, "collect_tree": True, "collect_rollouts": True},
    }
    r = c.post("/api/episodes", json=body, headers=auth, timeout=120)
    ep = r.json()["id"]
    c.post(f"/api/episodes/{ep}/step", json={"n": 1}, headers=auth, timeout=120)

    def one(k: int) -> None:
        headers = auth if k % 2 else {}
        _try(t, "tree", lambda: c.get(f"/api/episodes/{ep}/decision", params=TREE_QUERY, headers=headers, timeout=120))

    start = time.perf_counter()
    with ThreadPoolExecutor(n) as pool:
        list(pool.map(one, range(n)))
    return start


def mixed_load(url: str, t: Tally, steppers: int, tree_clients: int, seconds: float) -> dict[str, Any]:
    """Issue 28's load for `seconds`: `steppers` clients stepping 1000-iteration POMCPOW episodes one step per
    request, and `tree_clients` clients fetching their own episode's largest decision (rollouts, max_nodes 20000),
    honouring a 503's Retry-After as a client would, and stepping it every STEPS_PER_FETCH fetches.  Returns the
    figures of the phase (steps, fetches by status, fetch latencies, the machine's load average)."""
    auth = {"X-API-Key": KEY}
    settings = {"iterations": LOAD_ITERATIONS, "collect_tree": True, "collect_rollouts": True}
    stop = time.monotonic() + seconds
    lock = threading.Lock()
    steps: list[int] = []
    fetches: Counter[str] = Counter()
    fetch_ms: list[float] = []

    def new_episode(c: httpx.Client, seed: int, keep_tree: bool) -> str | None:
        body = {"planner": "pomcpow", "seed": seed, "settings": settings if keep_tree else settings | {
            "collect_tree": False, "collect_rollouts": False}}  # fmt: skip
        r = _try(t, "load create", lambda: c.post("/api/episodes", json=body, headers=auth, timeout=600))
        return r.json()["id"] if r is not None and r.status_code == 201 else None

    def step(c: httpx.Client, ep: str) -> bool:
        r = _try(t, "load step", lambda: c.post(f"/api/episodes/{ep}/step", json={"n": 1}, headers=auth, timeout=600))
        with lock:
            steps.append(1)
        return r is not None and r.status_code == 200 and not r.json()["done"]

    def stepper(k: int) -> None:
        with httpx.Client(base_url=url, timeout=600) as c:
            ep = new_episode(c, 400 + k, keep_tree=False)
            while ep is not None and time.monotonic() < stop:
                if not step(c, ep):
                    ep = new_episode(c, 400 + k + 1000 * len(steps), keep_tree=False)

    def tree_client(k: int) -> None:
        with httpx.Client(base_url=url, timeout=600) as c:
            ep = new_episode(c, 500 + k, keep_tree=True)
            if ep is None or not step(c, ep):
                return
            n = 0
            while time.monotonic() < stop:
                t0 = time.perf_counter()
                r = _try(t, "load tree", lambda: c.get(f"/api/episodes/{ep}/decision", params=TREE_QUERY,
                                                       headers=auth, timeout=600))  # fmt: skip
                if r is None:
                    continue
                with lock:
                    fetches[str(r.status_code)] += 1
                    if r.status_code == 200:
                        fetch_ms.append((time.perf_counter() - t0) * 1000)
                if r.status_code == 503:
                    time.sleep(float(r.headers.get("retry-after", "1")))
                    continue
                n += 1
                if n % STEPS_PER_FETCH == 0 and not step(c, ep):
                    return

    load_before = os.getloadavg()
    with ThreadPoolExecutor(steppers + tree_clients) as pool:
        jobs = [pool.submit(stepper, k) for k in range(steppers)]
        jobs += [pool.submit(tree_client, k) for k in range(tree_clients)]
        for j in jobs:
            j.result()
    ms = np.asarray(fetch_ms) if fetch_ms else np.zeros(1)
    return {
        "steppers": steppers,
        "tree_clients": tree_clients,
        "seconds": seconds,
        "steps": len(steps),
        "tree_fetches_by_status": dict(sorted(fetches.items())),
        "tree_fetch_ms_p50": round(float(np.median(ms)), 1),
        "tree_fetch_ms_max": round(float(ms.max()), 1),
        "loadavg_1min_before": round(load_before[0], 2),
        "loadavg_1min_after": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(),
    }


def slow_clients(url: str, n: int, wait_s: float) -> int:
    """n connections that never finish a request (silent, a head without its blank line, a body cut short), held
    open by the client (issue 19, D5); how many the server closed within wait_s."""
    u = httpx.URL(url)
    starts = [
        b"",
        b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n",
        b"POST /api/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nX-API-Key: "
        + KEY.encode()
        + b"\r\nContent-Length: 50\r\n\r\n{",
    ]
    socks = []
    for k in range(n):
        s = socket.create_connection((u.host, u.port))
        if starts[k % len(starts)]:
            s.sendall(starts[k % len(starts)])
        socks.append(s)
    closed = 0
    deadline = time.monotonic() + wait_s
    for s in socks:
        s.settimeout(max(0.01, deadline - time.monotonic()))
        try:
            while s.recv(65536):
                pass
            closed += 1
        except OSError:  # still open at the deadline (socket.timeout), or reset
            pass
        finally:
            s.close()
    return closed


def run(url: str, pid: int | None, sizes: dict[str, int], only_load: bool = False) -> dict[str, Any]:
    """Every probe against `url` (with `only_load`: the mixed load alone) with /health measured throughout; the
    summary object."""
    t = Tally()
    health_ms: list[float] = []
    health_at: list[float] = []  # when each /health answered (perf_counter), for the per-phase latencies
    stop = threading.Event()

    def poll_health() -> None:
        with httpx.Client(base_url=url, timeout=60) as hc:
            while not stop.is_set():
                t0 = time.perf_counter()
                try:
                    hc.get("/health")
                    health_at.append(time.perf_counter())
                    health_ms.append((health_at[-1] - t0) * 1000)
                except httpx.HTTPError as exc:
                    t.error("health", exc)
                stop.wait(0.1)

    rss_before = rss_mb(pid)
    t0 = time.perf_counter()
    poller = threading.Thread(target=poll_health, daemon=True)
    poller.start()
    with httpx.Client(base_url=url, timeout=60) as c:
        ep = c.post("/api/episodes", json={"planner": "heuristic", "seed": 1}, headers={"X-API-Key": KEY}).json()["id"]
        phases: dict[str, float] = {}
        windows: dict[str, tuple[float, float]] = {}
        load: dict[str, Any] = {}
        probes = [
            ("bad_requests", lambda: bad_requests(c, t, sizes["repeat"])),
            ("auth", lambda: auth_variants(c, t, ep, sizes["auth_repeat"])),
            ("websockets", lambda: websockets_probe(url, t, ep, sizes["websockets"])),
            ("heavy_steps", lambda: heavy_steps(c, t, sizes["heavy"])),
            ("recordings", lambda: recording_flood(c, t, sizes["recordings"])),
            ("trees", lambda: tree_flood(c, t, sizes["trees"])),
        ]
        mixed = ("load", lambda: load.update(mixed_load(url, t, sizes["steppers"], sizes["tree_clients"],
                                                        sizes["load_s"])))  # fmt: skip
        for name, probe in [mixed] if only_load else [*probes, mixed]:
            start = time.perf_counter()
            began = probe()  # a probe may say when its load began (after its set-up)
            phases[name] = round(time.perf_counter() - start, 1)
            windows[name] = (began if isinstance(began, float) else start, time.perf_counter())
        slow_closed = 0 if only_load else slow_clients(url, sizes["slow"], wait_s=5 * SLOW_DEADLINE_S)
        t_jobs = time.perf_counter()
        _try(t, "jobs after", lambda: c.get("/api/jobs"))
        jobs_ms = (time.perf_counter() - t_jobs) * 1000
    stop.set()
    poller.join(10)
    port = httpx.URL(url).port
    deadline = time.monotonic() + CLOSE_WAIT_S  # the server closes what clients dropped once its work on them ends
    while close_wait(port) and time.monotonic() < deadline:
        time.sleep(0.2)
    lat = np.asarray(health_ms) if health_ms else np.zeros(1)
    at = np.asarray(health_at)

    def lat_in(lo: float, hi: float) -> np.ndarray:
        return lat[(at >= lo) & (at <= hi)] if len(at) == len(lat) else np.zeros(0)

    five = sum(v for k, v in t.status.items() if k.startswith("5") and k not in ("503",))
    return {
        "requests": sum(t.status.values()),
        "status_counts": dict(sorted(t.status.items())),
        "5xx": five,
        "503_busy": t.status.get("503", 0),
        "shape_violations": t.shape_violations[:20],
        "auth_accepted": t.auth_accepted[:20],
        "websockets": sizes["websockets"],
        "ws_violations": t.ws_violations[:20],
        "close_wait_after": close_wait(port),
        "slow_clients": 0 if only_load else sizes["slow"],
        "slow_clients_closed": slow_closed,
        "transport_errors": t.transport_errors[:20],
        "health_requests": len(health_ms),
        "health_max_ms": round(float(lat.max()), 1),
        "health_p50_ms": round(float(np.median(lat)), 1),
        "health_p99_ms": round(float(np.percentile(lat, 99)), 1),
        "health_p99_ms_by_phase": {
            name: round(float(np.percentile(w, 99)), 1) if len(w := lat_in(lo, hi)) else None
            for name, (lo, hi) in windows.items()
        },
        "health_in_load": _health_figures(lat_in(*windows["load"])),
        "load": load,
        "jobs_list_ms_after": round(jobs_ms, 1),
        "rss_mb_before": rss_before,
        "rss_mb_after": rss_mb(pid),
        "seconds": round(time.perf_counter() - t0, 1),
        "phase_seconds": phases,
    }


def _health_figures(ms: np.ndarray) -> dict[str, Any]:
    """n, p50, p99 and max of /health latencies (ms)."""
    if not len(ms):
        return {"n": 0}
    return {
        "n": len(ms),
        "p50_ms": round(float(np.median(ms)), 1),
        "p99_ms": round(float(np.percentile(ms, 99)), 1),
        "max_ms": round(float(ms.max()), 1),
    }


def failed(summary: dict[str, Any]) -> bool:
    """Whether the run found a defect (5xx, bad error shape, accepted bad key, WebSocket violation, leak)."""
    keys = ("shape_violations", "auth_accepted", "ws_violations", "transport_errors")
    slow_open = summary["slow_clients_closed"] < summary["slow_clients"]
    return bool(summary["5xx"] or summary["close_wait_after"] or slow_open or any(summary[k] for k in keys))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lanechange.bench.abuse", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="the short form the test suite runs")
    p.add_argument("--url", default=None, help="a running loopback server (default: start one)")
    p.add_argument("--load-only", action="store_true", help="only the mixed load (steppers and large trees)")
    args = p.parse_args(argv)
    sizes = QUICK if args.quick else FULL
    if args.url:
        if httpx.URL(args.url).host not in ("127.0.0.1", "localhost"):
            print("lanechange.bench.abuse: error: --url must be a loopback address", file=sys.stderr)
            return 2
        summary = run(args.url, None, sizes, args.load_only)
    else:
        with tempfile.TemporaryDirectory(prefix="lanechange-abuse-") as tmp:
            proc, url = start_server(Path(tmp) / "jobs.sqlite", Path(tmp) / "server.log")
            try:
                summary = run(url, proc.pid, sizes, args.load_only)
            finally:
                proc.terminate()
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(10)
    summary["quick"] = args.quick
    summary["load_only"] = args.load_only
    print(json.dumps(summary))
    return 1 if failed(summary) else 0


if __name__ == "__main__":
    sys.exit(main())
