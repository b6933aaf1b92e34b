"""`lanechange bench compare` (bench/compare.py): the commits' copies import as their own packages, and a
comparison against a commit runs end to end through the command line, its JSON as documented."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lanechange.bench.compare import CURRENT, checkout_root, rename_imports

ROOT = Path(__file__).resolve().parents[1]


def test_rename_imports_moves_both_layouts_and_the_c_symbols_only():
    src = (
        "from lanechange.core.step import step_core\n"
        "import lanechange.bench.sim as sim\n"
        "from core.params import X\n"
        "    from bench import phases\n"
        "import core.jit\n"
        "from lanechange.jobs.store import Store\n"
        'SYMBOL = "lanechange_step_core"\n'
        "# the core of it; corebench; score.core\n"
    )
    out = rename_imports(src, "lc_abc")
    assert out.splitlines() == [
        "from lc_abc.core.step import step_core",
        "import lc_abc.bench.sim as sim",
        "from lc_abc.core.params import X",
        "    from lc_abc.bench import phases",
        "import lc_abc.core.jit",
        "from lanechange.jobs.store import Store",  # only core/ and bench/ are copied
        'SYMBOL = "lc_abc_step_core"',
        "# the core of it; corebench; score.core",
    ]


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="bench compare copies commits from a git checkout")
def test_compare_against_head_end_to_end(tmp_path):
    assert checkout_root() == ROOT
    cmd = [sys.executable, "-m", "lanechange.cli.main", "bench", "compare", "--against", "HEAD", "--what", "rollout"]
    cmd += ["--rounds", "1", "--trees", str(tmp_path / "trees"), "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "bench compare: rollout pool 1/1" in proc.stderr  # progress on stderr, the JSON alone on stdout
    res = json.loads(proc.stdout)
    (package,) = res["against"]
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout
    assert res["against"][package] == {"commit": "HEAD", "sha": head.strip()[:12]}
    assert package == f"lc_{head.strip()[:12]}" and (tmp_path / "trees" / package / "core" / "step.py").is_file()
    assert res["current"]["head"] == head.strip() and res["rounds"] == 1
    (row,) = res["rollout"]["rollout_step_us"]
    assert set(row) == {package, CURRENT} and all(v > 0 for v in row.values())
    ratio = res["rollout"]["ratio"][package]
    assert ratio["n"] == 1 and ratio["min"] == ratio["median"] == ratio["max"] == row[CURRENT] / row[package]
