"""A real two-node Ray cluster on this machine (issue 10): a sweep spreads over both nodes, and when the worker node
is killed mid-sweep the sweep still completes with exactly cells x episodes rows, no duplicates, equal to a local run.

Each node is its own `ray start --block` in its own session (process group), temp dir and ports, with its own CPU
count; token authentication with a token of this test's own; teardown kills exactly those process groups and any
process naming this test's temp dir (never `ray stop`, which would stop other users' Ray).  Ray advertises the
machine's own interface address for its nodes; no traffic leaves the machine.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from lanechange.jobs.executors import InlineExecutor
from lanechange.jobs.runner import JobRunner
from lanechange.jobs.spec import parse_spec
from lanechange.jobs.store import RECORD_KEYS, Store

ray = pytest.importorskip("ray")
psutil = pytest.importorskip("psutil")

# 40 episodes: on a loaded machine the worker node's first episode came after the head had stored 19 of 20, too late
# to be killed mid-sweep; twice the sweep gives the worker node twice the time to join.
SPEC = {"planners": ["qmdp"], "lams": [1.0], "rhos": [0.0, 1.0], "episodes": 20, "seed": 31, "iterations": 20,
        "depth": 10}  # fmt: skip
TIMING = {"mean_plan_ms", "max_plan_ms"}
NODE_UP_S = 90.0  # bounded waits: a node that is not up by then fails the test
SWEEP_S = 240.0
REPO = Path(__file__).resolve().parents[1]
RAY = str(Path(sys.executable).with_name("ray"))


_TAKEN: set[int] = set()
WORKER_PORTS = 24  # worker processes a 1-CPU node may start (each needs its own port)


def free_port() -> int:
    """A free port not handed out before in this process (so no two Ray components share one)."""
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _TAKEN:
            _TAKEN.add(port)
            return port


class RayNode:
    """One `ray start --block` process group."""

    def __init__(self, base: Path, name: str, env: dict[str, str], *, cpus: int, address: str | None) -> None:
        temp = base / name
        temp.mkdir()
        cmd = [
            RAY, "start", "--block", f"--num-cpus={cpus}", "--disable-usage-stats", f"--temp-dir={temp}",
            f"--node-manager-port={free_port()}", f"--object-manager-port={free_port()}",
            f"--runtime-env-agent-port={free_port()}", f"--dashboard-agent-grpc-port={free_port()}",
            f"--dashboard-agent-listen-port={free_port()}", f"--metrics-export-port={free_port()}",
            f"--worker-port-list={','.join(str(free_port()) for _ in range(WORKER_PORTS))}",
            "--object-store-memory=100000000",
        ]  # fmt: skip
        if address is None:
            self.port = free_port()
            cmd += ["--head", f"--port={self.port}", "--include-dashboard=false", "--node-ip-address=127.0.0.1"]
        else:
            cmd += [f"--address={address}"]
        self.log = base / f"{name}.log"
        with open(self.log, "wb") as fh:
            self.proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True)

    def wait_started(self, deadline: float) -> None:
        """Until `ray start` says the runtime started (bounded by `deadline`, monotonic)."""
        while "Ray runtime started" not in self.log.read_text(errors="replace"):
            assert time.monotonic() < deadline and self.proc.poll() is None, self.log.read_text()[-3000:]
            time.sleep(0.5)

    def kill(self) -> None:
        """SIGKILL the node's whole process group (raylet, its workers and agents)."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(10)


def kill_named(base: Path) -> int:
    """SIGKILL every process whose command line names `base` (this cluster's temp dir), nothing else."""
    n = 0
    for p in psutil.process_iter(["pid", "cmdline"]):
        with contextlib.suppress(psutil.Error):
            if str(base) in " ".join(p.info["cmdline"] or []):
                p.kill()
                n += 1
    return n


def alive_nodes() -> list[dict]:
    return [n for n in ray.nodes() if n["Alive"]]


@contextlib.contextmanager
def two_node_cluster() -> Iterator[tuple[RayNode, RayNode, str, dict[str, str]]]:
    """(head, worker, the address to join, the environment a driver needs: this cluster's auth token)."""
    # A short path: Ray puts unix sockets under the temp dir (107-character limit).
    base = Path(tempfile.mkdtemp(prefix="lcray-", dir="/tmp"))
    token = base / "token"
    token.write_text(secrets.token_hex(32))
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(token)}
    nodes: list[RayNode] = []
    try:
        deadline = time.monotonic() + NODE_UP_S
        head = RayNode(base, "head", env, cpus=1, address=None)
        nodes.append(head)
        head.wait_started(deadline)
        # 127.0.0.2 is loopback too; Ray rewrites 127.0.0.1 itself to the machine's interface address.
        address = f"127.0.0.2:{head.port}"
        worker = RayNode(base, "worker", env, cpus=1, address=address)
        nodes.append(worker)
        worker.wait_started(deadline)
        yield head, worker, address, env
    finally:
        for node in reversed(nodes):
            node.kill()
        kill_named(base)
        shutil.rmtree(base, ignore_errors=True)


def rows(store: Store, job_id: int) -> list[tuple]:
    return [(r["cell"], r["episode"], *(r[k] for k in RECORD_KEYS if k not in TIMING)) for r in store.episodes(job_id)]


def stored(db: Path) -> dict[str, int]:
    """Episode rows in the sweep's store so far, by the node that ran them (empty before the store exists)."""
    try:
        with contextlib.closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)) as conn:
            return {str(n): int(c) for n, c in conn.execute("SELECT node, COUNT(*) FROM episodes GROUP BY node")}
    except sqlite3.Error:
        return {}


def sweep_args(db: Path) -> list[str]:
    return [
        "sweep", "--planners", ",".join(SPEC["planners"]), "--lams", ",".join(map(str, SPEC["lams"])),
        "--rhos", ",".join(map(str, SPEC["rhos"])), "--episodes", str(SPEC["episodes"]), "--seed", str(SPEC["seed"]),
        "--iterations", str(SPEC["iterations"]), "--depth", str(SPEC["depth"]), "--db", str(db), "--json", "--quiet",
    ]  # fmt: skip


def test_sweep_survives_losing_the_worker_node(tmp_path):
    spec = parse_spec(SPEC)
    total = spec.total_episodes
    local_store = Store(tmp_path / "local.sqlite")
    local = JobRunner(local_store, InlineExecutor()).run_job(local_store.create_job(spec))
    assert local["status"] == "done"

    db = tmp_path / "ray.sqlite"
    with two_node_cluster() as (_head, worker, address, env):
        cmd = [sys.executable, "-c", "import sys; from cli.main import main; sys.exit(main())", *sweep_args(db)]
        sweep = subprocess.Popen(
            [*cmd, "--backend", "ray", "--ray-address", address], cwd=REPO, env=env, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            deadline = time.monotonic() + SWEEP_S
            # Kill the worker node once both nodes have stored episodes and about a third of the sweep is stored.
            while len(at_kill := stored(db)) < 2 or sum(at_kill.values()) < total // 3:
                assert time.monotonic() < deadline and sweep.poll() is None, sweep.stderr.read()[-3000:]
                time.sleep(0.1)
            worker.kill()
            out, err = sweep.communicate(timeout=max(1.0, deadline - time.monotonic()))
        finally:
            if sweep.poll() is None:
                sweep.kill()
                sweep.wait(10)
    assert sweep.returncode == 0, err[-3000:]
    result = json.loads(out.strip().splitlines()[-1])  # Ray may print its own notes (task retries) before it
    assert sum(at_kill.values()) < total and result["status"] == "done" and result["episodes"] == total, result
    nodes = result["nodes"]
    assert len(nodes) == 2 and all(n > 0 for n in nodes.values()) and sum(nodes.values()) == total, nodes
    store = Store(db)
    assert store.episodes_per_node(result["job_id"]) == nodes  # recorded per node in the store too
    job = store.get_job(result["job_id"])
    assert job["backend"] == "ray" and job["episodes_done"] == total and job["episodes_failed"] == 0
    got = rows(store, job["id"])
    assert len({(r[0], r[1]) for r in got}) == len(got) == total  # no duplicates
    assert got == rows(local_store, local["id"])  # the same rows as the local run
