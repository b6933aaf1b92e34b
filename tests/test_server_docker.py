"""No Docker engine runs here: check the Dockerfile stays consistent with the tested Makefile path and the CLI."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

from cli.main import build_parser

REPO = Path(__file__).resolve().parents[1]
DOCKERFILE = (REPO / "Dockerfile").read_text()
MAKEFILE = (REPO / "Makefile").read_text()


def _instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) with line continuations joined and comments dropped."""
    text = re.sub(r"\\\n", " ", "\n".join(ln for ln in DOCKERFILE.splitlines() if not ln.lstrip().startswith("#")))
    out = []
    for line in text.splitlines():
        if line.strip():
            word, _, rest = line.strip().partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def test_slim_base_non_root_ports_healthcheck():
    ins = _instructions()
    assert ins[0] == ("FROM", "python:3.11-slim")
    users = [arg for word, arg in ins if word == "USER"]
    assert users and users[-1] not in ("root", "0")
    exposed = " ".join(arg for word, arg in ins if word == "EXPOSE").split()
    assert {"8000", "8080"} <= set(exposed)
    health = [arg for word, arg in ins if word == "HEALTHCHECK"]
    assert health and "/health" in health[0]


def test_installs_the_way_the_makefile_does():
    runs = " ".join(arg for word, arg in _instructions() if word == "RUN")
    assert "make install" in runs
    assert "pip install --quiet -e '.[dev]'" in MAKEFILE and "$(BIN)/lanechange serve" in MAKEFILE
    cmd = [arg for word, arg in _instructions() if word == "CMD"][-1]
    assert "lanechange" in cmd and "serve" in cmd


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
