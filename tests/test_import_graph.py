"""Production code never reaches the oracles (issue 12 item 5), and core never imports jobs, server or cli.

Every production module is imported, not only the entry points: `cli.main` loads its subcommands' modules in
`build_parser()`, and server or jobs modules may be reached only through a route or an executor, so importing a
few entry points would leave most of the graph unchecked.  bench/ may import core.testing (bench only) and is no
production package.
"""

from __future__ import annotations

import json
import subprocess
import sys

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
