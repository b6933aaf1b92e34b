"""The numba cache folder follows core's sources and old folders are pruned."""

from __future__ import annotations

import os
import time
from pathlib import Path

from lanechange.core import jit


def test_cache_dir_is_keyed_by_core_sources(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv("LANECHANGE_NUMBA_CACHE", str(tmp_path))
    d = jit.cache_dir()
    assert d.parent == tmp_path and len(d.name) == 16
    assert d.name == jit._source_hash()


def test_prune_stale_keeps_current_and_recent(tmp_path: Path) -> None:
    current, recent, old = (tmp_path / n for n in ("cur", "recent", "old"))
    for p in (current, recent, old):
        p.mkdir()
    past = time.time() - 3 * 86400
    os.utime(old, (past, past))
    os.utime(current, (past, past))
    jit.prune_stale(current)
    assert current.exists() and recent.exists() and not old.exists()


def test_cache_key_leaves_out_the_oracles(monkeypatch, tmp_path: Path) -> None:
    """Editing a test-only source (core/testing/) keeps the kernels' cache; editing a kernel source does not."""
    core = tmp_path / "core"
    (core / "testing").mkdir(parents=True)
    (core / "step.py").write_text("x = 1\n")
    (core / "testing" / "reference.py").write_text("y = 1\n")
    monkeypatch.setattr(jit, "_CORE", core)
    before = jit._source_hash()
    (core / "testing" / "reference.py").write_text("y = 2\n")
    assert jit._source_hash() == before
    (core / "step.py").write_text("x = 2\n")
    assert jit._source_hash() != before


_EPISODES = """
import json, sys
import numpy as np
from lanechange.core.episode import EpisodeConfig, run_episode
from lanechange.core.planners.dpw import dpw_search
from lanechange.core.planners.pomcpow_kernel import pomcpow_search
TIMING = {"mean_plan_ms", "max_plan_ms", "elapsed_s"}
if sys.argv[1] == "with-toys":  # a test process: the chain MDP is solved with the same search kernel
    from lanechange.core.planners import PlannerSettings, make_planner
    from lanechange.core.testing.toy import ChainMDP
    chain = ChainMDP()
    rng = np.random.default_rng(0)
    make_planner("omniscient", chain, PlannerSettings(iterations=10, depth=2)).plan(chain.initial_state(rng), None, rng)
out = []
for planner in ("qmdp", "pomcpow"):
    for seed in (40001, 40002):
        rec = run_episode(EpisodeConfig(planner=planner, lam=1.0, rho=1.0, seed=seed, iterations=1000, depth=40))
        out.append({k: v for k, v in rec.items() if k not in TIMING})
searches = (dpw_search, pomcpow_search)
print(json.dumps({
    "episodes": out,
    "hits": sum(sum(d.stats.cache_hits.values()) for d in searches),
    "misses": sum(sum(d.stats.cache_misses.values()) for d in searches),
    "testing": sorted(m for m in sys.modules if m.startswith("lanechange.core.testing")),
}))
"""


def test_compiled_and_cached_kernels_give_the_same_episodes(tmp_path: Path) -> None:
    """An episode is a function of its seed alone: the process that compiles the kernels and the one that loads them
    from the on-disk cache must play it identically.  With fast math on, QMDP at seed 40002 took 34 steps compiled
    and 24 loaded.

    The second process loads both searches from the cache (no compilation), although the first also compiled the
    search for the chain MDP (core.testing.toy); that specialisation was kept out of the cache, so loading the
    search's cache index does not import core.testing into the production process (issue 12 item 5)."""
    import json
    import subprocess
    import sys

    env = {**os.environ, "LANECHANGE_NUMBA_CACHE": str(tmp_path)}
    runs = []
    for mode in ("with-toys", "production"):  # the first compiles into the empty cache, the second loads from it
        done = subprocess.run(
            [sys.executable, "-c", _EPISODES, mode], env=env, capture_output=True, text=True, timeout=600, check=True
        )
        runs.append(json.loads(done.stdout.strip().splitlines()[-1]))
    assert any(p.suffix == ".nbi" for p in tmp_path.rglob("*")), "the first run wrote no cache"
    assert runs[0]["episodes"] == runs[1]["episodes"]
    assert runs[0]["misses"] == 3 and runs[0]["testing"], "freeway DPW, freeway POMCPOW and chain DPW compiled"
    assert runs[1]["misses"] == 0 and runs[1]["hits"] == 2, "both freeway searches loaded from the cache"
    assert runs[1]["testing"] == []


def test_only_test_types_stay_out_of_the_cache() -> None:
    """is_test_only tells a signature on a core/testing model type from a production one."""
    from numba import typeof

    from lanechange.core.model import FreewayModel
    from lanechange.core.testing.toy import ChainModel, TigerModel

    assert not jit.is_test_only((typeof(FreewayModel(True)), typeof(1.0)))
    assert jit.is_test_only((typeof(ChainModel()), typeof(1.0)))
    assert jit.is_test_only((typeof(1.0), typeof(TigerModel())))
