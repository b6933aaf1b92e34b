"""The built wheel, installed into a fresh venv, works from a folder holding its own `core/` and `server/` packages
(issue 18 item 1 and D6): the only top-level package it installs is `lanechange`, the browser UI is in it, and the
env, `lanechange evaluate` and `lanechange serve` (the real UI page, one planning step) all run there.

Fast: the fresh venv sees this test's own site-packages (the dependencies, already installed) through a .pth file
derived from `sys.prefix`, the wheel goes in with `--no-deps`, and the numba cache is the one this test process
uses (same core/ sources, so the same cache key: the kernels load instead of compiling).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import time
import zipfile
from pathlib import Path

import httpx
import pytest
from server_helpers import REPO, free_port

from lanechange.core import jit

SOURCES = ("pyproject.toml", "README.md", "lanechange", "core", "jobs", "server", "cli", "bench", "static")
"""What the wheel is built from (a copy, so the build writes nothing into the checkout)."""
TRAP = "raise ImportError('the user folder\\'s own {name} package was imported instead of lanechange.{name}')\n"
SERVE_TIMEOUT_S = 600.0  # a server start on a loaded 2-core machine, warm-up included (loads from the warm cache)


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 600) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{cmd[:3]} exited {done.returncode}:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    return done


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Build the wheel, make a fresh venv seeing this test's dependencies, install the wheel with --no-deps."""
    tmp = tmp_path_factory.mktemp("wheel")
    src, dist, venv = tmp / "src", tmp / "dist", tmp / "venv"
    src.mkdir()
    skip = shutil.ignore_patterns("__pycache__", "*.pyc", jit.CACHE_FOLDER, "*.egg-info")
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=skip)
        else:
            shutil.copy(REPO / name, src / name)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("LANECHANGE_", "PYTHON"))}
    _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w", str(dist), str(src)], tmp, env
    )
    (wheel,) = dist.glob("lanechange-*.whl")

    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp, env)
    py = venv / "bin" / "python"
    purelib = Path(
        _run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp, env).stdout.strip()
    )
    ours = sysconfig.get_paths()["purelib"]  # this interpreter's (sys.prefix's) site-packages: the dependencies
    (purelib / "_lanechange_test_deps.pth").write_text(ours + "\n")
    _run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", str(wheel)], tmp, env)

    user = tmp / "user"
    for name in ("core", "server"):
        (user / name).mkdir(parents=True)
        (user / name / "__init__.py").write_text(TRAP.format(name=name))
    env |= {jit.CACHE_ENV: str(jit.cache_dir().parent)}  # this process's cache root: same sources, same key
    return {"wheel": wheel, "venv": venv, "purelib": purelib, "user": user, "tmp": tmp, "env": env}  # type: ignore[dict-item]


def test_the_wheel_installs_one_top_level_package_with_the_ui(installed: dict) -> None:
    with zipfile.ZipFile(installed["wheel"]) as zf:
        names = zf.namelist()
        record = next(n for n in names if n.endswith(".dist-info/RECORD"))
        recorded = [line.split(",")[0] for line in zf.read(record).decode().splitlines() if line]
    top = {n.split("/")[0] for n in recorded if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"lanechange"}
    for ui in ("lanechange/static/index.html", "lanechange/static/js/main.js", "lanechange/static/js/warmup.js"):
        assert ui in names
    assert "lanechange/core/gym_env.py" in names and "lanechange/server/app.py" in names
    site = installed["purelib"]
    assert (site / "lanechange" / "static" / "index.html").is_file()
    assert not (site / "core").exists() and not (site / "server").exists()


def test_the_env_runs_from_a_folder_with_its_own_core(installed: dict) -> None:
    """`import lanechange` resolves to the installed wheel, the user's `core` stays theirs, the env steps."""
    probe = """
import json, gymnasium as gym, numpy as np, lanechange
try:
    import core  # the user's own package: it is theirs, not ours
    shadow = "imported"
except ImportError as exc:
    shadow = str(exc)
env = gym.make(lanechange.ENV_ID)
obs, info = env.reset(seed=3)
rewards = []
for _ in range(5):
    action = int(np.flatnonzero(info["action_mask"])[0])
    obs, reward, terminated, truncated, info = env.step(action)
    rewards.append(float(reward))
print(json.dumps({"file": lanechange.__file__, "shadow": shadow, "steps": len(rewards), "shape": list(obs.shape)}))
"""
    py = installed["venv"] / "bin" / "python"
    out = json.loads(_run([str(py), "-c", probe], installed["user"], installed["env"]).stdout.strip().splitlines()[-1])
    assert Path(out["file"]).is_relative_to(installed["purelib"])
    assert "user folder's own core package" in out["shadow"]
    assert out["steps"] == 5 and out["shape"]


def test_evaluate_runs_from_a_folder_with_its_own_core(installed: dict) -> None:
    cli = installed["venv"] / "bin" / "lanechange"
    db = installed["tmp"] / "evaluate.sqlite"
    argv = [str(cli), "evaluate", "--policy", "lanechange.core.gym_policies:heuristic", "--lams", "1", "--rhos", "0"]
    argv += ["--episodes", "2", "--workers", "1", "--db", str(db), "--json", "--quiet"]
    out = json.loads(_run(argv, installed["user"], installed["env"]).stdout.strip().splitlines()[-1])
    assert out["status"] == "done" and out["episodes"] == 2 and out["failed"] == 0


def test_serve_gives_the_real_ui_and_plans_from_a_folder_with_its_own_server(installed: dict) -> None:
    cli = installed["venv"] / "bin" / "lanechange"
    port = free_port()
    argv = [str(cli), "serve", "--port", str(port), "--viser-port", "0", "--workers", "1", "--log-level", "warning"]
    argv += ["--db", str(installed["tmp"] / "serve.sqlite")]
    log = installed["tmp"] / "serve.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen(argv, cwd=installed["user"], env=installed["env"], stdout=fh, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + SERVE_TIMEOUT_S  # a bound on a hang, not a timed assertion
        page = None
        while page is None and time.monotonic() < deadline:
            assert proc.poll() is None, log.read_text()[-3000:]
            try:
                page = httpx.get(url + "/", timeout=5)
            except httpx.HTTPError:
                time.sleep(0.2)
        assert page is not None and page.status_code == 200, log.read_text()[-3000:]
        assert "not installed" not in page.text and "js/main.js" in page.text and "js/warmup.js" in page.text
        assert httpx.get(url + "/js/warmup.js", timeout=5).status_code == 200
        with httpx.Client(base_url=url, timeout=SERVE_TIMEOUT_S) as c:
            ep = c.post(
                "/api/episodes", json={"planner": "qmdp", "seed": 2, "settings": {"iterations": 20, "depth": 5}}
            )
            assert ep.status_code == 201, ep.text
            step = c.post(f"/api/episodes/{ep.json()['id']}/step", json={"n": 1})
            assert step.status_code == 200 and len(step.json()["steps"]) == 1
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(60)


@pytest.mark.slow
def test_the_base_install_is_lean_and_names_missing_extras(tmp_path: Path) -> None:
    """issue 30 item 6: the wheel with its dependencies and no extra, in a fresh venv, is at most 500 MB
    (scripts/install_size.py, which pip-installs from the machine's indexes); the env steps there, and the commands
    whose extra is missing say in one line which to install (exit 2)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env[jit.CACHE_ENV] = str(jit.cache_dir().parent)  # same sources, same key: the kernels load
    done = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "install_size.py"), "--keep", str(tmp_path / "work")],
        capture_output=True,
        text=True,
        env=env,
        timeout=3600,
    )
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert done.returncode == 0 and out["ok"], out
    assert out["venv_mb"] <= out["limit_mb"] == 500.0
    assert "torch" not in out["largest_mb"] and "rerun" not in out["largest_mb"] and "ray" not in out["largest_mb"]
    assert out["checks"]["missing_serve_line"].endswith("pip install 'lanechange[serve]'")
