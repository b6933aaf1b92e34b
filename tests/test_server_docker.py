"""Without a container engine, check the Dockerfile stays consistent with pyproject.toml, the CLI and
scripts/docker_check.py (which builds and runs it where an engine exists: `make docker-check`)."""

from __future__ import annotations

import re
import shlex
import tomllib
from pathlib import Path

from lanechange.cli.main import build_parser

REPO = Path(__file__).resolve().parents[1]
DOCKERFILE = (REPO / "Dockerfile").read_text()
MAKEFILE = (REPO / "Makefile").read_text()
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
BASE_IMAGE = re.search(r'^BASE_IMAGE = "([^"]+)"', (REPO / "scripts" / "docker_check.py").read_text(), re.M).group(1)


def _instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) with line continuations joined and comments dropped."""
    text = re.sub(r"\\\n", " ", "\n".join(ln for ln in DOCKERFILE.splitlines() if not ln.lstrip().startswith("#")))
    out = []
    for line in text.splitlines():
        if line.strip():
            word, _, rest = line.strip().partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def test_pinned_slim_base_non_root_ports_healthcheck():
    ins = _instructions()
    assert ins[0] == ("FROM", BASE_IMAGE) and re.fullmatch(r"python:3\.11-slim-\w+", BASE_IMAGE)
    assert "# Digest:" in DOCKERFILE or "# digest: sha256:" in DOCKERFILE
    assert "--format docker" in DOCKERFILE  # podman's default OCI format drops HEALTHCHECK
    users = [arg for word, arg in ins if word == "USER"]
    assert users and users[-1] not in ("root", "0")
    exposed = " ".join(arg for word, arg in ins if word == "EXPOSE").split()
    assert {"8000", "8080"} <= set(exposed)
    health = [arg for word, arg in ins if word == "HEALTHCHECK"]
    assert health and "/health" in health[0]


def _requirements_script() -> str:
    """The python -c program of the dependency layer, run here on this pyproject.toml."""
    runs = [arg for word, arg in _instructions() if word == "RUN"]
    layer = next(r for r in runs if "tomllib" in r)
    return re.search(r'-c "(.*?)"', layer).group(1)  # sh keeps \n inside double quotes; Python reads it


def test_dependencies_first_then_sources_without_deps():
    """Runtime dependencies + the ray extra (no dev tools) from pyproject.toml alone, then the sources --no-deps."""
    ins = _instructions()
    copies = [(i, arg) for i, (word, arg) in enumerate(ins) if word == "COPY"]
    runs = [(i, arg) for i, (word, arg) in enumerate(ins) if word == "RUN"]
    first_copy_i, first_copy = copies[0]
    assert shlex.split(first_copy)[1:] == ["pyproject.toml", "./"]
    deps_i = next(i for i, arg in runs if "pip install" in arg and "-r /tmp/requirements.txt" in arg)
    src_i = next(i for i, arg in runs if "--no-deps" in arg)
    assert first_copy_i < deps_i < min(i for i, _ in copies[1:]) and max(i for i, _ in copies) < src_i
    assert "make install" not in " ".join(arg for _, arg in runs) and ".[dev]" not in DOCKERFILE
    assert not any("apt-get" in arg for _, arg in runs)  # no system packages needed any more

    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.chdir(REPO), contextlib.redirect_stdout(buf):
        exec(_requirements_script(), {})  # noqa: S102 - the Dockerfile's own one-liner, on this pyproject.toml
    listed = buf.getvalue().split()
    project = PYPROJECT["project"]
    want = PYPROJECT["build-system"]["requires"] + project["dependencies"] + project["optional-dependencies"]["ray"]
    assert listed == want
    dev_only = set(project["optional-dependencies"]["dev"]) - set(want)
    assert dev_only and not dev_only & set(listed)
    assert all("==" in req for req in project["dependencies"])  # pinned


def test_portable_numba_cache_for_warm_up_and_service():
    """NUMBA_CPU_NAME=generic is set before the warm-up and stays for CMD, so the cache is valid on any CPU."""
    ins = _instructions()
    env_i = next(i for i, (w, a) in enumerate(ins) if w == "ENV" and "NUMBA_CPU_NAME=generic" in a)
    warm_i = next(i for i, (w, a) in enumerate(ins) if w == "RUN" and "lanechange simulate" in a)
    assert env_i < warm_i
    assert not any("NUMBA_CPU_NAME" in a for w, a in ins[env_i + 1 :] if w in ("ENV", "RUN", "CMD"))


def test_cmd_is_what_make_serve_runs():
    assert "$(BIN)/lanechange serve" in MAKEFILE
    cmd = [arg for word, arg in _instructions() if word == "CMD"][-1]
    assert "lanechange" in cmd and "serve" in cmd


def test_make_docker_check_runs_the_script_and_exits_2_without_an_engine(tmp_path):
    """With no engine on PATH the script says so in one line and exits 2 (`make docker-check` is documented)."""
    import subprocess
    import sys

    assert "docker-check:" in MAKEFILE and "scripts/docker_check.py" in MAKEFILE
    res = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "docker_check.py")],
        env={"PATH": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("docker-check: error: no working container engine")


def test_copied_paths_exist():
    for word, arg in _instructions():
        if word == "COPY":
            sources = [a for a in shlex.split(arg) if not a.startswith("--")][:-1]
            for src in sources:
                assert (REPO / src).exists(), src


def test_warm_up_commands_parse():
    """Each `lanechange ...` warm-up command of the image is accepted by the CLI parser."""
    runs = " ".join(arg for word, arg in _instructions() if word == "RUN")
    commands = re.findall(r"\.venv/bin/lanechange ([^&;>]+)", runs)
    assert any(c.startswith("simulate") for c in commands) and any(c.startswith("episode") for c in commands)
    parser = build_parser()
    for c in commands:
        parser.parse_args(shlex.split(c.replace('"$planner"', "qmdp")))
