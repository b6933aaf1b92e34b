"""Production code never reaches the oracles (issue 12 item 5), and core never imports jobs, server or cli."""

from __future__ import annotations

import subprocess
import sys

PRODUCTION = ("core.episode", "core.batch", "jobs.runner", "jobs.worker", "server.app", "cli.main")


def _loaded_after(imports: tuple[str, ...]) -> set[str]:
    code = f"import sys\nfor m in {list(imports)!r}: __import__(m)\nprint('\\n'.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    return set(out.stdout.split())


def test_production_never_imports_the_oracles() -> None:
    mods = _loaded_after(PRODUCTION)
    assert "core.episode" in mods and "server.app" in mods
    assert not {m for m in mods if m.startswith("core.testing")}


def test_core_imports_no_outer_layer() -> None:
    core = ("core.episode", "core.batch", "core.planners.mdp", "core.planners.pomcpow", "core.filters", "core.record")
    mods = _loaded_after(core)
    assert not {m for m in mods if m.split(".")[0] in ("jobs", "server", "cli")}
