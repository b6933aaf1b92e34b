"""Without a container engine, check the Dockerfile stays consistent with pyproject.toml, the CLI and
scripts/docker_check.py (which builds and runs it where an engine exists: `make docker-check`)."""

from __future__ import annotations

import re
import shlex
import tomllib
from pathlib import Path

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
    """Runtime dependencies + the serve, record and ray extras (no dev tools) from pyproject.toml alone, then the
    sources --no-deps."""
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
    extras = project["optional-dependencies"]
    want = PYPROJECT["build-system"]["requires"] + project["dependencies"]
    want += [d for extra in ("serve", "record", "ray") for d in extras[extra]]  # the service's extras (issue 30)
    assert listed == want
    dev_only = set(project["optional-dependencies"]["dev"]) - set(want)
    assert dev_only and not dev_only & set(listed)
    assert all("==" in req for req in project["dependencies"])  # pinned


def _warm_i(ins: list[tuple[str, str]]) -> int:
    return next(i for i, (w, a) in enumerate(ins) if w == "RUN" and "lanechange.server.warmup" in a)


def test_portable_numba_cache_for_warm_up_and_service():
    """NUMBA_CPU_NAME=generic is set before the warm-up and stays for CMD, so the cache is valid on any CPU."""
    ins = _instructions()
    env_i = next(i for i, (w, a) in enumerate(ins) if w == "ENV" and "NUMBA_CPU_NAME=generic" in a)
    assert env_i < _warm_i(ins)
    assert not any("NUMBA_CPU_NAME" in a for w, a in ins[env_i + 1 :] if w in ("ENV", "RUN", "CMD"))


def test_only_core_and_the_warm_up_come_before_the_warm_up_layer():
    """An edit outside core/ (and server/warmup.py) reuses the warm-up layer: before it, only the dependency layer,
    the package root, core/ and server/warmup.py are copied; everything else after (issue 18 item 6)."""
    ins = _instructions()
    warm_i = _warm_i(ins)
    before = [shlex.split(a) for w, a in ins[:warm_i] if w == "COPY"]
    sources = {src for args in before for src in args[1:-1] if not src.startswith("--")}
    assert sources == {"pyproject.toml", "lanechange", "core", "server/__init__.py", "server/warmup.py"}
    after = {shlex.split(a)[1] for w, a in ins[warm_i:] if w == "COPY"}
    assert {"jobs", "server", "cli", "bench", "static"} <= after


def test_the_warm_up_runs_from_core_and_its_own_module_alone(tmp_path: Path):
    """What the warm-up layer has (lanechange/, core/, server/__init__.py, server/warmup.py) is enough to import the
    warm-up and list its groups: it imports nothing else of the project."""
    import shutil
    import subprocess
    import sys

    for folder in ("lanechange", "core"):
        shutil.copytree(REPO / folder, tmp_path / folder, ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "server").mkdir()
    for name in ("__init__.py", "warmup.py"):
        shutil.copy(REPO / "server" / name, tmp_path / "server" / name)
    probe = "import lanechange.server.warmup as w; print(w.__file__); print(len(w.groups()))"
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(tmp_path), "LANECHANGE_NUMBA_CACHE": str(tmp_path / "cache")}
    res = subprocess.run(
        [sys.executable, "-c", probe], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr
    where, count = res.stdout.split()
    assert Path(where).is_relative_to(tmp_path) and int(count) > 1


def test_healthy_only_after_the_warm_up():
    """The HEALTHCHECK probes every 2 s while starting (--start-interval) and fails while /health says `warming`."""
    (health,) = [a for w, a in _instructions() if w == "HEALTHCHECK"]
    assert re.search(r"--start-interval=\d+s", health) and re.search(r"--start-period=\d+s", health)
    assert "/health" in health and "['warming']" in health


def _docker_check():
    """scripts/docker_check.py as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("docker_check", REPO / "scripts" / "docker_check.py")
    dc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(dc)
    return dc


def test_registry_digest_fallback_for_an_imported_base():
    """docker_check's base_digest: a pulled base gives its registry digest; an imported or loaded one (docker: no
    RepoDigests, `[]` or `null`; podman: only a localhost/ digest of its local manifest) gives its image id."""
    dc = _docker_check()
    pulled = "docker.io/library/python@sha256:" + "a" * 64
    assert dc.registry_digest([pulled], "sha256:1") == pulled
    assert dc.registry_digest(["localhost/python@sha256:" + "b" * 64, pulled], "sha256:1") == pulled
    for imported in ([], None, ["localhost/python@sha256:" + "b" * 64]):
        assert dc.registry_digest(imported, "sha256:1") == "id sha256:1 (local image, no registry digest)"
    plain = dc.without_start_interval(DOCKERFILE)  # what it builds where a builder refuses --start-interval
    assert "--start-interval=" not in plain and "HEALTHCHECK --interval" in plain
    assert plain.count("--start-period=") == 1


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


def test_make_install_does_not_compile_before_serving():
    """`make serve` on a fresh clone serves at once: the install step no longer runs the warm-up (issue 21 item 6)."""
    install = MAKEFILE[MAKEFILE.index("$(STAMP): pyproject.toml") : MAKEFILE.index("install: $(STAMP)")]
    assert "pip install" in install and "warmup" not in install
