"""Without a container engine, check the Dockerfile stays consistent with pyproject.toml, the CLI and
scripts/docker_check.py (which builds and runs it where an engine exists: `make docker-check`)."""

from __future__ import annotations

import json
import os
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


def _image_requirements():
    """scripts/image_requirements.py as a module (what the dependency layer runs on pyproject.toml)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("image_requirements", REPO / "scripts" / "image_requirements.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_dependencies_first_then_sources_without_deps():
    """pyproject.toml and the script that reads it come first, then the dependency install, then every source; the
    sources are installed --no-deps at the end."""
    ins = _instructions()
    copies = [(i, shlex.split(arg)) for i, (word, arg) in enumerate(ins) if word == "COPY"]
    runs = [(i, arg) for i, (word, arg) in enumerate(ins) if word == "RUN"]
    assert [args[1:] for _, args in copies[:2]] == [
        ["pyproject.toml", "./"],
        ["scripts/image_requirements.py", "./scripts/"],
    ]
    deps_i, deps = next((i, arg) for i, arg in runs if "pip install" in arg and "-r /tmp/requirements.txt" in arg)
    assert "scripts/image_requirements.py pyproject.toml > /tmp/requirements.txt" in deps
    src_i = next(i for i, arg in runs if "--no-deps" in arg)
    assert copies[1][0] < deps_i < copies[2][0] and copies[-1][0] < src_i
    assert "make install" not in " ".join(arg for _, arg in runs) and ".[dev]" not in DOCKERFILE
    assert not any("apt-get" in arg for _, arg in runs)  # no system packages needed any more


def test_the_image_installs_every_extra_but_the_development_ones():
    """The runtime dependencies, the build backend and each optional group except dev / docs / human, from
    pyproject.toml alone: on this pyproject.toml, and on one with the service / recordings / Ray extras and an `all`
    extra that names the project itself (left out: pip would look the project up in the registry)."""
    mod = _image_requirements()
    project = PYPROJECT["project"]
    listed = mod.image_requirements(PYPROJECT)
    assert listed[: len(PYPROJECT["build-system"]["requires"])] == PYPROJECT["build-system"]["requires"]
    assert set(project["dependencies"]) <= set(listed) and all("==" in req for req in project["dependencies"])
    dev_only = set(project["optional-dependencies"]["dev"]) - {
        req for group, reqs in project["optional-dependencies"].items() if group != "dev" for req in reqs
    }
    assert dev_only and not dev_only & set(listed)
    assert not set(project["optional-dependencies"]["human"]) & set(listed)  # no desktop window in a headless image
    extras = {
        "build-system": {"requires": ["setuptools>=68"]},
        "project": {
            "name": "lane-change",
            "dependencies": ["numpy==2.4.6"],
            "optional-dependencies": {
                "serve": ["fastapi==0.167.0", "uvicorn[standard]==0.56.0"],
                "record": ["rerun-sdk==0.41.0"],
                "ray": ["ray[default]==2.60.0 ; python_version < '3.14'"],
                "all": ["Lane_Change[serve,record,ray]", "lane.change[ray]"],
                "dev": ["pytest==9.2.0", "ray[default]==2.60.0 ; python_version < '3.14'"],
                "docs": ["mkdocs==1.6.1"],
            },
        },
    }
    assert mod.image_requirements(extras) == [
        "setuptools>=68",
        "numpy==2.4.6",
        "fastapi==0.167.0",
        "uvicorn[standard]==0.56.0",
        "rerun-sdk==0.41.0",
        "ray[default]==2.60.0 ; python_version < '3.14'",
    ]


def _warm_i(ins: list[tuple[str, str]]) -> int:
    return next(i for i, (w, a) in enumerate(ins) if w == "RUN" and "lanechange.server.warmup" in a)


def test_portable_numba_cache_for_warm_up_and_service():
    """NUMBA_CPU_NAME=generic is set before the warm-up and stays for CMD, so the cache is valid on any CPU."""
    ins = _instructions()
    env_i = next(i for i, (w, a) in enumerate(ins) if w == "ENV" and "NUMBA_CPU_NAME=generic" in a)
    assert env_i < _warm_i(ins)
    assert not any("NUMBA_CPU_NAME" in a for w, a in ins[env_i + 1 :] if w in ("ENV", "RUN", "CMD"))


def _copies_before_warm_up() -> list[tuple[list[str], str]]:
    """(sources, destination) of each COPY before the warm-up's RUN, in order."""
    ins = _instructions()
    out = []
    for word, arg in ins[: _warm_i(ins)]:
        if word == "COPY":
            *sources, dest = [a for a in shlex.split(arg) if not a.startswith("--")]
            out.append((sources, dest))
    return out


def test_only_core_and_the_warm_up_come_before_the_warm_up_layer():
    """An edit outside core/ (and server/warmup.py) reuses the warm-up layer: before it, only the dependency layer,
    the package root, core/ and server/warmup.py are copied; everything else after (issue 18 item 6)."""
    ins = _instructions()
    sources = {src for srcs, _ in _copies_before_warm_up() for src in srcs}
    assert sources == {
        "pyproject.toml",
        "scripts/image_requirements.py",
        "lanechange",
        "core",
        "server/__init__.py",
        "server/warmup.py",
    }
    after = {shlex.split(a)[1] for w, a in ins[_warm_i(ins) :] if w == "COPY"}
    assert {"jobs", "server", "cli", "bench", "static"} <= after


def _lay_out_warm_up_layer(app: Path) -> None:
    """Copy what the Dockerfile's COPY instructions before the warm-up put in /app into `app`, as the builder does:
    a folder's contents into the destination, a file into a destination ending in / under its own name."""
    import shutil

    for sources, dest in _copies_before_warm_up():
        target = app / dest
        for src in sources:
            if (REPO / src).is_dir():
                shutil.copytree(REPO / src, target, ignore=shutil.ignore_patterns("__pycache__"), dirs_exist_ok=True)
            else:
                into = target / Path(src).name if dest.endswith("/") or len(sources) > 1 else target
                into.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy(REPO / src, into)


def _module_file(app: Path, module: str) -> Path | None:
    """Where `module` (lanechange.X.Y) lies in a source tree laid out as the image's /app: lanechange/ holds the
    package's own __init__ and its shared modules (lanechange.extras, lanechange.disk), and its sub-packages are the
    folders beside it (lanechange/__init__.py puts lanechange/ first on the package's path, then its parent)."""
    parts = module.split(".")
    bases = [app / "lanechange"] if parts == ["lanechange"] else [app.joinpath("lanechange", *parts[1:])]
    bases += [app.joinpath(*parts[1:])] if len(parts) > 1 else []
    for base in bases:
        for candidate in (base / "__init__.py", base.with_suffix(".py")):
            if candidate.is_file():
                return candidate
    return None


def test_the_warm_up_layer_names_no_module_it_lacks(tmp_path: Path):
    """Every `lanechange` import in the warm-up layer's Python files, at the top of a module or inside a function
    (the warm-up imports core lazily), names a module the layer has: the warm-up's work itself, not only its import,
    runs on those files alone."""
    import ast

    _lay_out_warm_up_layer(tmp_path)
    missing = set()
    for path in tmp_path.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("lanechange"):
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names if a.name.split(".")[0] == "lanechange"]
            else:
                continue
            missing |= {f"{path.relative_to(tmp_path)}: {n}" for n in names if _module_file(tmp_path, n) is None}
    assert not missing
    assert _module_file(tmp_path, "lanechange.server.warmup") is not None  # the check above walked the real layout
    assert _module_file(tmp_path, "lanechange.server.offloop") is None


def test_the_warm_up_runs_from_core_and_its_own_module_alone(tmp_path: Path):
    """What the Dockerfile copies before the warm-up's RUN (read from the Dockerfile) is enough to import the warm-up
    and list its groups, in an interpreter that cannot see this checkout: `python -S` skips site-packages' .pth
    files, so the editable install's path hook (which would find a missing module in the checkout, LIBRARY-NOTES)
    is never loaded; only the dependencies' site-packages folders and the copied tree are on its path."""
    import site
    import subprocess
    import sys

    _lay_out_warm_up_layer(tmp_path)
    (warm_run,) = [a for w, a in _instructions() if w == "RUN" and "lanechange.server.warmup" in a]
    module = re.search(r"-m (\S+)", warm_run).group(1)
    probe = (
        "import importlib, json, sys; w = importlib.import_module(sys.argv[1]); "
        "print(json.dumps({'file': w.__file__, 'groups': len(w.groups()), 'path': sys.path, "
        "'finders': [type(f).__module__ for f in sys.meta_path], "
        "'loaded': sorted(getattr(m, '__file__', None) or '' for n, m in sys.modules.items() "
        "if n.split('.')[0] == 'lanechange')}))"
    )
    path = os.pathsep.join([str(tmp_path), *site.getsitepackages()])
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": path, "LANECHANGE_NUMBA_CACHE": str(tmp_path / "cache")}
    res = subprocess.run(
        [sys.executable, "-S", "-c", probe, module],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    seen = json.loads(res.stdout)
    assert not any(Path(p).resolve() in (REPO, *(REPO / f for f in ("lanechange", "core"))) for p in seen["path"] if p)
    assert not any("editable" in finder for finder in seen["finders"])  # the editable install's hook is not loaded
    assert seen["loaded"] and all(Path(f).is_relative_to(tmp_path) for f in seen["loaded"])
    assert Path(seen["file"]).is_relative_to(tmp_path) and seen["groups"] > 1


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


def test_build_facts_tell_a_built_warm_up_layer_from_a_reused_one():
    """docker_check reads from the build log whether the warm-up ran (its own last line) and how many steps were
    reused, so an edit outside core/ can be shown to compile nothing; the line it looks for is the one
    `python -m lanechange.server.warmup` prints."""
    dc = _docker_check()
    assert 'print(f"numba kernels warm ({warm():.1f} s)"' in (REPO / "server" / "warmup.py").read_text()
    built = "STEP 9/20: RUN ...\nnumba kernels warm (187.4 s)\n--> 3f2a\nSTEP 10/20: COPY ...\n"
    reused = "STEP 8/20: COPY core ./core\n--> Using cache 1a2b\nSTEP 9/20: RUN ...\n--> Using cache 3f2a\n"
    buildkit = "#9 [5/12] RUN PYTHONPATH=/app .venv/bin/python -m lanechange.server.warmup\n#9 CACHED\n"
    assert dc.build_facts([built]) == {"warm_up_layer": "built", "warm_up_s": 187.4, "cached_steps": 0}
    assert dc.build_facts([reused]) == {"warm_up_layer": "reused", "warm_up_s": None, "cached_steps": 2}
    # A first attempt refused at HEALTHCHECK --start-interval after building the warm-up, then one reusing it all:
    assert dc.build_facts([built, reused]) == {"warm_up_layer": "built", "warm_up_s": 187.4, "cached_steps": 0}
    assert dc.build_facts([reused, reused])["cached_steps"] == 2
    assert dc.build_facts([buildkit])["cached_steps"] == 1
    assert dc.engine_runs_healthchecks("docker")  # docker's daemon runs HEALTHCHECKs itself
    assert dc.engine_runs_healthchecks("podman") == dc.SYSTEMD_RUNTIME.is_dir()
