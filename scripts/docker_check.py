"""`make docker-check`: build the image with docker or podman, run it on loopback and check it end to end (issue 11).

Steps: build (timed, its log kept: whether the warm-up layer was built or reused; podman with ``--format docker`` so
the HEALTHCHECK is kept, ``--network=host`` and ``--pull=never``, as the base is a local stand-in: scripts/
podman_base.sh), image size, the base's registry digest (or its local image id: registry_digest), run it with an API
key on a fresh volume, ``/health`` (time to the first answer with the warm-up over), the engine's HEALTHCHECK status
turning healthy (read with ``podman healthcheck run`` where no timer runs the check: engine_runs_healthchecks), a
keyed episode create and two steps (the first step's latency), a 401 without the key, a tiny job to the end, a
longer job running when the container is stopped (a graceful stop: exit code 0, the job back in the queue), a new
container on the same volume (the job resumes and finishes with no episode lost or stored twice).  Prints one JSON
object; exit code 0 when every check passes, 1 when one fails, 2 when no container engine works (one line).

Standard library only, so it runs with the system python3 before any set-up.  Everything listens on 127.0.0.1.
Settings (environment): DOCKER_CHECK_ENGINE (docker / podman; default the first that works),
DOCKER_CHECK_NETWORK (host: the container shares the host's network and binds 127.0.0.1, the default for podman;
publish: ``-p 127.0.0.1:PORT:8000``, the default for docker), DOCKER_CHECK_TAG (default lanechange:check),
DOCKER_CHECK_BUILD_LOG (where the build's output is written; default a file in the temporary folder, named in the
summary as build_log).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
BASE_IMAGE = "python:3.11-slim-bookworm"  # the Dockerfile's FROM (tests/test_server_docker.py keeps them equal)
API_KEY = "docker-check-key"
HEALTH_TIMEOUT_S = 180.0
STOP_TIMEOUT_S = 30  # seconds `stop` waits before SIGKILL; a graceful stop takes well under it
JOB_TIMEOUT_S = 300.0
BUILD_TIMEOUT_S = 3600.0  # a build from nothing downloads every dependency and compiles every kernel
HEALTH_PROBE_S = 2.0  # the Dockerfile HEALTHCHECK's --start-interval: how often `healthcheck run` probes while starting
WARM_UP_DONE = re.compile(r"numba kernels warm \(([0-9.]+) s\)")
"""The last line of `python -m lanechange.server.warmup` (server/warmup.py main): in the build log when the warm-up
layer was built, absent when the builder reused it."""
CACHED_STEP = re.compile(r"^--> Using cache|^#\d+ CACHED", re.M)
"""A build step the builder reused: podman / buildah's line, BuildKit's line."""
SYSTEMD_RUNTIME = Path("/run/systemd/system")
"""Present when systemd runs the machine (sd_booted(3)): podman schedules HEALTHCHECKs with systemd timers."""
TINY_JOB = {"planners": ["heuristic"], "lams": [1.0], "rhos": [0.0], "episodes": 4, "seed": 0}
LONG_JOB = {"planners": ["qmdp"], "lams": [1.0], "rhos": [0.0], "episodes": 40, "seed": 100, "iterations": 1000}
EPISODE = {"planner": "pomcpow", "lam": 1.0, "rho": 0.75, "seed": 3}  # the SPEC §7 budget: 1000 iterations


START_INTERVAL = "start-interval"
"""The HEALTHCHECK flag (Docker 25+) that older builders refuse."""


def without_start_interval(dockerfile: str) -> str:
    """The Dockerfile with HEALTHCHECK's --start-interval=... removed (for a builder that refuses it)."""
    return re.sub(r"\s--start-interval=\S+", "", dockerfile)


class CheckError(RuntimeError):
    """A step that could not be carried out (the summary records it and the exit code is 1)."""


def engine_works(name: str) -> str | None:
    """None when `name info` answers, else why not (missing binary, no daemon)."""
    if shutil.which(name) is None:
        return "not installed"
    try:
        res = subprocess.run([name, "info"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"`{name} info` failed: {exc}"
    if res.returncode != 0:
        return (res.stderr.strip().splitlines() or ["no output"])[-1]
    return None


def pick_engine() -> str:
    """DOCKER_CHECK_ENGINE, else docker, else podman; exit 2 with one line when none works."""
    wanted = os.environ.get("DOCKER_CHECK_ENGINE")
    why = {}
    for name in [wanted] if wanted else ["docker", "podman"]:
        reason = engine_works(name)
        if reason is None:
            return name
        why[name] = reason
    detail = "; ".join(f"{k}: {v}" for k, v in why.items())
    print(f"docker-check: error: no working container engine ({detail})", file=sys.stderr)
    raise SystemExit(2)


def engine_runs_healthchecks(engine: str) -> bool:
    """Whether the engine runs the image's HEALTHCHECK by itself: docker's daemon does; podman does through systemd
    timers only, so without systemd a container's health stays `starting` under `inspect` and only `podman
    healthcheck run` (one probe, exit 0 when healthy) moves it (LIBRARY-NOTES, "Containers")."""
    return engine != "podman" or SYSTEMD_RUNTIME.is_dir()


def build_facts(attempts: list[str]) -> dict[str, Any]:
    """From the outputs of a build's attempts (a second one follows where the builder refused --start-interval, and
    reuses all that the first built): the warm-up layer built in one of them (with the warm-up's own seconds) or
    reused, and how many steps the first attempt, the one that met the cache as it was, reused (an edit outside
    core/ must reuse every step up to the warm-up's)."""
    warm = next((m for m in map(WARM_UP_DONE.search, attempts) if m), None)
    return {
        "warm_up_layer": "built" if warm else "reused",
        "warm_up_s": float(warm.group(1)) if warm else None,
        "cached_steps": len(CACHED_STEP.findall(attempts[0])),
    }


def sh(*args: str, timeout: float = 1800.0, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run a command; CheckError with its last stderr line when it fails and `check`."""
    res = subprocess.run(list(args), capture_output=True, text=True, timeout=timeout)
    if check and res.returncode != 0:
        tail = (res.stderr.strip() or res.stdout.strip()).splitlines()[-3:]
        raise CheckError(f"{' '.join(args[:3])} ... exited {res.returncode}: {' | '.join(tail)}")
    return res


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def http(method: str, url: str, body: Any = None, key: str | None = None, timeout: float = 120.0) -> tuple[int, Any]:
    """(status, decoded JSON or None) of one request; HTTP errors are returned, not raised."""
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method)
    req.add_header("Content-Type", "application/json")
    if key is not None:
        req.add_header("X-API-Key", key)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            raw = r.read()
            return r.status, json.loads(raw) if raw else None
    except urllib.error.HTTPError as exc:
        raw = exc.read()
        try:
            return exc.code, json.loads(raw) if raw else None
        except ValueError:
            return exc.code, None


class Container:
    """One run of the image on loopback with the API key and a named volume."""

    def __init__(self, engine: str, image: str, volume: str, name: str, network: str) -> None:
        self.engine, self.name = engine, name
        self.port = free_port()
        args = [engine, "run", "-d", "--name", name, "-e", f"LANECHANGE_API_KEY={API_KEY}", "-v", f"{volume}:/app/data"]
        if network == "host":
            args += ["--network=host", "-e", "LANECHANGE_HOST=127.0.0.1", "-e", f"LANECHANGE_PORT={self.port}"]
            args += ["-e", f"LANECHANGE_VISER_PORT={free_port()}"]
        else:
            args += ["-p", f"127.0.0.1:{self.port}:8000", "-p", f"127.0.0.1:{free_port()}:8080"]
        self.started = time.monotonic()
        sh(*args, image, timeout=120)
        self.url = f"http://127.0.0.1:{self.port}"

    def wait_healthy(self) -> float:
        """Seconds from `run` to the first 200 from /health that says the warm-up is over (what the image's
        HEALTHCHECK waits for: healthy only once warm)."""
        while time.monotonic() - self.started < HEALTH_TIMEOUT_S:
            try:
                status, body = http("GET", self.url + "/health", timeout=2)
                if status == 200 and isinstance(body, dict) and not body.get("warming", False):
                    return time.monotonic() - self.started
            except OSError:
                pass
            state = sh(self.engine, "inspect", "--format", "{{.State.Status}}", self.name, check=False).stdout.strip()
            if state in ("exited", "dead"):
                raise CheckError(f"the container {state}: {self.logs()}")
            time.sleep(0.2)
        raise CheckError(f"/health did not answer warm within {HEALTH_TIMEOUT_S:.0f} s: {self.logs()}")

    def engine_health(self) -> str:
        """The engine's own health status of the container (healthy / starting / unhealthy; empty if none)."""
        res = sh(self.engine, "inspect", "--format", "{{.State.Health.Status}}", self.name, check=False)
        return res.stdout.strip()

    def wait_engine_healthy(self, by_timer: bool) -> str:
        """The engine's health status once it is no longer `starting` (or after HEALTH_TIMEOUT_S): read as the
        engine's timer leaves it (`by_timer`), else after running the HEALTHCHECK with `podman healthcheck run`
        every HEALTH_PROBE_S until one probe passes."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < HEALTH_TIMEOUT_S:
            if by_timer:
                if self.engine_health() != "starting":
                    break
                time.sleep(0.5)
            else:
                if sh(self.engine, "healthcheck", "run", self.name, check=False, timeout=60).returncode == 0:
                    break
                time.sleep(HEALTH_PROBE_S)
        return self.engine_health()

    def stop(self) -> tuple[float, int]:
        """(seconds `stop` took, the container's exit code)."""
        t0 = time.monotonic()
        sh(self.engine, "stop", "-t", str(STOP_TIMEOUT_S), self.name, timeout=STOP_TIMEOUT_S + 60)
        took = time.monotonic() - t0
        code = sh(self.engine, "inspect", "--format", "{{.State.ExitCode}}", self.name).stdout.strip()
        return took, int(code)

    def logs(self) -> str:
        res = sh(self.engine, "logs", "--tail", "5", self.name, check=False)
        return " | ".join((res.stdout + res.stderr).strip().splitlines()[-5:])

    def remove(self) -> None:
        sh(self.engine, "rm", "-f", self.name, check=False)


def wait_job(url: str, job_id: int, until: tuple[str, ...], min_done: int = 0) -> dict[str, Any]:
    """Poll GET /api/jobs/{id} until its status is in `until` and at least `min_done` episodes are stored."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < JOB_TIMEOUT_S:
        status, job = http("GET", f"{url}/api/jobs/{job_id}")
        if status == 200 and job["status"] in until and job["done"] >= min_done:
            return job
        if status == 200 and job["status"] in ("failed", "cancelled") and job["status"] not in until:
            raise CheckError(f"job {job_id} {job['status']}: {job.get('error')}")
        time.sleep(0.5)
    raise CheckError(f"job {job_id} did not reach {until} within {JOB_TIMEOUT_S:.0f} s")


def build_image(build: list[str], log_path: Path, append: bool = False) -> str:
    """Run the build command on the repository with its output going to `log_path` as it comes (to follow a long
    build: ``tail -f``; after an earlier attempt's output when `append`), and return this build's output; CheckError
    with its last lines when it fails."""
    with log_path.open("ab" if append else "wb") as out:
        start = out.tell()
        res = subprocess.run([*build, str(REPO)], stdout=out, stderr=subprocess.STDOUT, timeout=BUILD_TIMEOUT_S)
    log = log_path.read_bytes()[start:].decode(errors="replace")
    if res.returncode != 0:
        tail = " | ".join(log.strip().splitlines()[-3:])
        raise CheckError(f"{' '.join(build[:3])} ... exited {res.returncode} (log: {log_path}): {tail}")
    return log


LOCAL_REPOSITORY = "localhost/"
"""podman's repository of images made locally (import, load, build): their "digests" are of a local manifest."""


def registry_digest(repo_digests: list[str] | None, image_id: str) -> str:
    """The base's registry digest (``repo@sha256:...``) when it was pulled from a registry, else its image id marked
    as local.  An imported or loaded base has no registry digest: docker lists none (``[]``, or ``null``), podman
    lists only ``localhost/...@sha256:`` ones, the digests of its own local manifest, which no registry serves."""
    pulled = [d for d in repo_digests or [] if "@sha256:" in d and not d.startswith(LOCAL_REPOSITORY)]
    return pulled[0] if pulled else f"id {image_id} (local image, no registry digest)"


def image_facts(engine: str, image: str) -> tuple[float, str | None]:
    """(image size in MB, the base image's registry digest or local image id; None when the base is not found under
    its name or podman's local name for it)."""
    size = float(sh(engine, "image", "inspect", "--format", "{{.Size}}", image).stdout.strip()) / 1e6
    for name in (BASE_IMAGE, LOCAL_REPOSITORY + BASE_IMAGE):
        res = sh(engine, "image", "inspect", "--format", "{{json .RepoDigests}}|{{.Id}}", name, check=False)
        if res.returncode == 0:
            digests, _, image_id = res.stdout.strip().partition("|")
            try:
                listed = json.loads(digests)
            except ValueError:
                listed = None
            return size, registry_digest(listed if isinstance(listed, list) else None, image_id)
    return size, None


def run_checks(engine: str) -> dict[str, Any]:
    network = os.environ.get("DOCKER_CHECK_NETWORK") or ("host" if engine == "podman" else "publish")
    tag = os.environ.get("DOCKER_CHECK_TAG", "lanechange:check")
    suffix = f"{os.getpid()}"
    volume, results = f"lanechange-check-{suffix}", {}
    summary: dict[str, Any] = {"engine": engine, "network": network, "image": tag, "results": results}
    build = [engine, "build", "-t", tag]
    if engine == "podman":
        build += ["--format", "docker", "--network=host", "--pull=never"]
    build_log = Path(os.environ.get("DOCKER_CHECK_BUILD_LOG") or Path(tempfile.gettempdir()) / f"{volume}-build.log")
    summary["build_log"] = str(build_log)
    t0 = time.monotonic()
    try:
        attempts = [build_image(build, build_log)]
        summary["start_interval"] = True
    except CheckError as exc:
        if START_INTERVAL not in str(exc):
            raise
        attempts = [build_log.read_text(errors="replace")]
        # An older builder (podman / buildah before containers/podman#21701's fix, Docker before 25) refuses the
        # flag: build the same Dockerfile without it, and say so in the summary.
        with tempfile.TemporaryDirectory() as tmp:
            dockerfile = Path(tmp) / "Dockerfile"
            dockerfile.write_text(without_start_interval((REPO / "Dockerfile").read_text()))
            attempts.append(build_image([*build, "-f", str(dockerfile)], build_log, append=True))
        summary["start_interval"] = False
    summary["build_s"] = round(time.monotonic() - t0, 1)
    summary.update(build_facts(attempts))
    summary["image_mb"], summary["base_digest"] = image_facts(engine, tag)
    summary["image_mb"] = round(summary["image_mb"], 1)
    health = sh(engine, "image", "inspect", "--format", "{{json .Config.Healthcheck}}", tag, check=False)
    results["healthcheck_in_image"] = "/health" in health.stdout
    first = second = None
    try:
        first = Container(engine, tag, volume, f"lanechange-check-{suffix}-a", network)
        summary["health_s"] = round(first.wait_healthy(), 2)
        url = first.url
        results["health"] = True
        by_timer = engine_runs_healthchecks(engine)
        summary["engine_health_by"] = "the engine's timer" if by_timer else f"{engine} healthcheck run"
        summary["engine_health"] = first.wait_engine_healthy(by_timer)
        summary["engine_healthy_s"] = round(time.monotonic() - first.started, 2)
        results["engine_healthy"] = summary["engine_health"] == "healthy"
        status, ep = http("POST", url + "/api/episodes", EPISODE, key=API_KEY)
        results["episode_create_with_key"] = status == 201
        if status == 201:
            times = []
            for _ in range(2):
                t1 = time.monotonic()
                status, steps = http("POST", f"{url}/api/episodes/{ep['id']}/step", {"n": 1}, key=API_KEY)
                times.append(time.monotonic() - t1)
                results["episode_steps"] = status == 200 and results.get("episode_steps", True)
            summary["first_step_s"], summary["second_step_s"] = round(times[0], 3), round(times[1], 3)
            print(f"docker-check: first planning step {times[0]:.3f} s, second {times[1]:.3f} s", file=sys.stderr)
        status, _ = http("POST", url + "/api/episodes", EPISODE)
        results["no_key_is_401"] = status == 401
        status, job = http("POST", url + "/api/jobs", TINY_JOB, key=API_KEY)
        results["tiny_job_done"] = status == 201 and wait_job(url, job["id"], ("done",))["done"] == TINY_JOB["episodes"]
        status, long_job = http("POST", url + "/api/jobs", LONG_JOB, key=API_KEY)
        if status != 201:
            raise CheckError(f"POST /api/jobs answered {status}")
        before = wait_job(url, long_job["id"], ("running",), min_done=1)
        stop_s, exit_code = first.stop()
        summary["stop_s"], summary["stop_exit_code"] = round(stop_s, 2), exit_code
        results["graceful_stop"] = exit_code == 0 and stop_s < STOP_TIMEOUT_S
        second = Container(engine, tag, volume, f"lanechange-check-{suffix}-b", network)
        second.wait_healthy()
        status, after_restart = http("GET", f"{second.url}/api/jobs/{long_job['id']}")
        results["job_survived_restart"] = status == 200 and after_restart["done"] >= before["done"]
        final = wait_job(second.url, long_job["id"], ("done",))
        _, cells = http("GET", f"{second.url}/api/jobs/{long_job['id']}/cells")
        stored = sum(int(c["n"]) for c in cells["cells"]) if isinstance(cells, dict) else -1
        results["job_resumed_to_the_end"] = final["done"] == LONG_JOB["episodes"] == stored
        summary["job_done_at_stop"] = before["done"]
    except CheckError as exc:
        summary["error"] = str(exc)
    finally:
        for c in (first, second):
            if c is not None:
                c.remove()
        sh(engine, "volume", "rm", "-f", volume, check=False)
    summary["passed"] = "error" not in summary and bool(results) and all(results.values())
    return summary


def main() -> int:
    engine = pick_engine()
    try:
        summary = run_checks(engine)
    except CheckError as exc:  # the build failed
        summary = {"engine": engine, "passed": False, "error": str(exc)}
    print(json.dumps(summary))
    return 0 if summary["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
