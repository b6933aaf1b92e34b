"""Production code never reaches the oracles (issue 12 item 5), and core never imports jobs, server or cli.

Every production module is imported, not only the entry points: `cli.main` loads its subcommands' modules in
`build_parser()`, and server or jobs modules may be reached only through a route or an executor, so importing a
few entry points would leave most of the graph unchecked.  bench/ may import core.testing (bench only) and is no
production package.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import tomllib
from pathlib import Path

from server_helpers import REPO

PRODUCTION_PACKAGES = ("lanechange.core", "lanechange.jobs", "lanechange.server", "lanechange.cli")
ORACLES = "lanechange.core.testing"

# Run in a fresh interpreter: walk the packages' folders with pkgutil.iter_modules (pkgutil.walk_packages would
# import core.testing itself to look inside it), import every module found, report what was walked and loaded.
_WALK = """
import importlib, json, pkgutil, sys
from pathlib import Path

def walk(path, prefix):
    for m in pkgutil.iter_modules([str(path)]):
        name = prefix + m.name
        if name == ORACLES:
            continue
        yield name
        if m.ispkg:
            yield from walk(path / m.name, name + ".")

walked = []
for pkg in PACKAGES:
    walked += [pkg, *walk(Path(importlib.import_module(pkg).__file__).parent, pkg + ".")]
for name in walked:
    importlib.import_module(name)
print(json.dumps({"walked": walked, "loaded": sorted(sys.modules)}))
"""


def _import_all(packages: tuple[str, ...]) -> tuple[list[str], set[str]]:
    """(modules walked and imported, every module loaded afterwards) of a fresh interpreter."""
    code = f"PACKAGES = {list(packages)!r}\nORACLES = {ORACLES!r}\n{_WALK}"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    return res["walked"], set(res["loaded"])


def test_production_never_imports_the_oracles() -> None:
    walked, loaded = _import_all(PRODUCTION_PACKAGES)
    # The walk reached the modules the CLI and the server load lazily, not only the entry points.
    assert {
        "lanechange.core.episode",
        "lanechange.jobs.runner",
        "lanechange.server.app",
        "lanechange.server.views.scene",
        "lanechange.cli.main",
        "lanechange.cli.simulate",
    } <= set(walked)
    assert not [m for m in walked if m.startswith(ORACLES)]
    assert not {m for m in loaded if m == ORACLES or m.startswith(ORACLES + ".")}


def test_core_imports_no_outer_layer() -> None:
    walked, loaded = _import_all(("lanechange.core",))
    assert {
        "lanechange.core.episode",
        "lanechange.core.batch",
        "lanechange.core.planners.pomcpow",
        "lanechange.core.filters.belief",
    } <= set(walked)
    assert not {m for m in loaded if m.split(".")[:2] in (["lanechange", p] for p in ("jobs", "server", "cli"))}


def _module_files() -> dict[str, Path]:
    """Every production module's name and source file, from pyproject.toml's package folders (core/testing/, the
    oracles, left out)."""
    dirs = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    out: dict[str, Path] = {}
    for pkg in (*PRODUCTION_PACKAGES, "lanechange"):
        root = REPO / dirs[pkg]
        for path in root.rglob("*.py"):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[0] == ORACLES.rsplit(".", 1)[1] and pkg == "lanechange.core":
                continue
            if pkg == "lanechange" and len(parts) > 1:
                continue  # lanechange/ holds only the package's own __init__
            name = ".".join((pkg, *(p for p in parts if p != "__init__")))
            out[name] = path
    return out


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules a source file imports anywhere in it (a function's deferred import counts too):
    ``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" for a in node.names]
            subs = [n for n in names if n in modules]
            out |= set(subs) if len(subs) == len(names) else {node.module, *subs}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
    return {m for m in out if m in modules}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_the_cycle_finder_finds_a_circle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_in_production_code() -> None:
    """issue 30 item 7: core.bounds -> core.planners -> core.planners.base -> core.bounds was a circle (a deferred
    import in check_planner), and the planner table -> the searches -> the table another."""
    modules = _module_files()
    assert {"lanechange.core.bounds", "lanechange.core.planners.registry", "lanechange.jobs.store"} <= set(modules)
    graph = {name: _imports(path, modules) - {name} for name, path in modules.items()}
    assert "lanechange.core.planner_names" in graph["lanechange.core.bounds"]
    assert _cycles(graph) == []


MODULE_LINES = 500
"""The length over which a production module's docstring says why it is one module (issue 30 item 7)."""
LENGTH_REASON = "Length ("


def test_long_modules_say_why_they_are_one_module() -> None:
    long = {}
    for name, path in _module_files().items():
        lines = len(path.read_text().splitlines())
        if lines > MODULE_LINES:
            long[name] = LENGTH_REASON in (ast.get_docstring(ast.parse(path.read_text())) or "")
    assert "lanechange.jobs.store" not in long  # split by what it holds: schema, records, owners, jobs, results
    assert long and all(long.values()), {name for name, ok in long.items() if not ok}
