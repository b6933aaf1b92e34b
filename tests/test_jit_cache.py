"""The numba cache folder follows core's sources and old folders are pruned."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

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


_USER_AND_OURS = """
import json, sys
from pathlib import Path
import numba
sys.path.insert(0, sys.argv[1])
import lanechange.core.gym_env  # noqa: F401  (imports most of the kernels)
import pytest

from lanechange.core import jit
from lanechange.core.idm import braking_scale
import user_kernels
before = numba.config.CACHE_DIR
braking_scale(1.5, 2.0)  # one of ours, compiled into the project's cache
user_kernels.plus_one(1.0)  # the user's own cache=True kernel
print(json.dumps({"config": numba.config.CACHE_DIR, "before": before, "ours": str(jit.cache_dir())}))
"""


def test_numba_settings_and_user_kernels_untouched(tmp_path: Path) -> None:
    """Importing the project changes no process-wide numba setting: a user's NUMBA_CACHE_DIR stays, their own
    cache=True kernel is cached there, and ours go to LANECHANGE_NUMBA_CACHE (issue 18 item 4)."""
    import json
    import subprocess
    import sys

    user, ours, src = tmp_path / "user-cache", tmp_path / "our-cache", tmp_path / "src"
    src.mkdir()
    (src / "user_kernels.py").write_text(
        "from numba import njit\n\n\n@njit(cache=True)\ndef plus_one(x):\n    return x + 1.0\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(user), "LANECHANGE_NUMBA_CACHE": str(ours)}
    done = subprocess.run(
        [sys.executable, "-c", _USER_AND_OURS, str(src)], env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["config"] == out["before"] == str(user)
    user_files = {p.name for p in user.rglob("*.nbi")}
    our_files = {p.name for p in ours.rglob("*.nbi")}
    assert any(n.startswith("user_kernels.plus_one") for n in user_files)
    assert not any(n.startswith("user_kernels") for n in our_files)
    assert any(n.startswith("idm.braking_scale") for n in our_files)
    assert not any(n.startswith("idm.") for n in user_files)
    assert Path(out["ours"]).parent == ours
    assert not (src / "__pycache__").exists() or not any((src / "__pycache__").glob("*.nbi"))


def test_an_unwritable_package_folder_falls_back_to_the_user_cache(tmp_path: Path, caplog) -> None:
    """Where the folder beside the package cannot be written (a read-only site-packages), the cache goes to the
    fallback (the user's cache folder, platformdirs), and one log line says where."""
    import logging

    blocked = tmp_path / "site-packages"
    blocked.write_text("a file, so no folder can be made under it")  # unwritable even for root
    fallback = tmp_path / "user-cache"
    with caplog.at_level(logging.WARNING, logger=jit.__name__):
        assert jit.choose_root(blocked / jit.CACHE_FOLDER, fallback) == fallback
        assert jit.choose_root(tmp_path / "writable", fallback) == tmp_path / "writable"
    (record,) = caplog.records
    assert str(fallback) in record.getMessage() and str(blocked) in record.getMessage()


def test_the_default_fallback_is_the_platform_user_cache(monkeypatch, tmp_path: Path) -> None:
    """No LANECHANGE_NUMBA_CACHE and an unwritable package folder: platformdirs' user cache folder of lanechange."""
    monkeypatch.delenv(jit.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    blocked = tmp_path / "pkg"
    blocked.write_text("")
    monkeypatch.setattr(jit, "_CORE", blocked / "core")
    monkeypatch.setattr(jit, "_source_hash", lambda: "0" * 16)
    jit._cache_dir.cache_clear()
    try:
        assert jit.cache_dir() == tmp_path / "xdg" / jit.APP_NAME / "numba" / ("0" * 16)
    finally:
        jit._cache_dir.cache_clear()


_SIGNATURES = """
import json, sys
import pytest

from lanechange.core import jit
mode = sys.argv[1]
if mode == "warm":
    from lanechange.server.warmup import warm
    warm()
else:  # every planner, filter and the env, as the service, the job workers and the RL users run them
    from lanechange.core.episode import Episode, EpisodeConfig, run_episode
    from lanechange.core.gym_env import FreewayEnv
    from lanechange.core.gym_policies import PlannerPolicy, random_legal
    from lanechange.core.planners import PLANNER_NAMES
    for name in PLANNER_NAMES:
        for rho in (0.0, 0.75, 1.0):
            for tree in (True, False):
                cfg = EpisodeConfig(planner=name, rho=rho, seed=3, iterations=6, depth=4, collect_tree=tree,
                                    collect_rollouts=tree, terminate_unsafe=not tree)
                ep = Episode(cfg)
                for _ in range(3):
                    if not ep.done:
                        ep.step()
        policy = PlannerPolicy(name, iterations=6, depth=4)
        env = FreewayEnv(**policy.env_kwargs)
        obs, info = env.reset(seed=5)
        for _ in range(3):
            obs, _, _, _, info = env.step(policy(obs, info))
    env = FreewayEnv(render_mode="rgb_array")
    obs, info = env.reset(seed=1)
    for _ in range(5):
        obs, _, _, _, info = env.step(random_legal(obs, info))
    env.render()
    from lanechange.cli.simulate import simulate  # `lanechange simulate`'s compiled loop
    from lanechange.core.settings import ModelSettings
    for policy in ("heuristic", "keep-lane"):
        simulate(ModelSettings(rho=0.75), policy, 2, 0)
names = {d: f"{d.py_func.__module__}.{d.py_func.__qualname__}" for d in jit.KERNELS}
print(json.dumps({
    "signatures": sorted(f"{names[d]}{s}" for d in jit.KERNELS for s in d.signatures),
    "misses": {names[d]: sum(d.stats.cache_misses.values()) for d in jit.KERNELS if d.stats.cache_misses},
    "separate": {sep.symbol: sep.origin for sep in jit.SEPARATE},
}))
"""


def test_after_a_warm_up_a_fresh_process_compiles_nothing() -> None:
    """The warm-up (server.warmup) covers every kernel: a second process running every planner at ρ 0, 0.75 and 1
    (both filters), with and without trees, through Episode and through the env's PlannerPolicy, plus the env with
    rendering, loads all it needs from the cache and compiles nothing (the separately compiled world step included),
    and calls no kernel signature the warm-up did not (issue 18 item 6)."""
    import json
    import subprocess
    import sys

    runs = {}
    for mode in ("warm", "use"):
        done = subprocess.run(
            [sys.executable, "-c", _SIGNATURES, mode], capture_output=True, text=True, timeout=900, env=os.environ
        )
        assert done.returncode == 0, done.stderr
        runs[mode] = json.loads(done.stdout.strip().splitlines()[-1])
    assert runs["use"]["misses"] == {}
    assert set(runs["use"]["separate"].values()) == {"loaded"}  # the world step's C function too (core.jit)
    assert set(runs["use"]["signatures"]) <= set(runs["warm"]["signatures"])


def test_a_separate_kernel_names_a_wrong_argument() -> None:
    """The world step's C function takes C-contiguous float64 arrays only: a strided one is a typing error naming
    the symbol, not a wrong pointer (core.jit.SeparateKernel)."""
    import numpy as np
    from numba.core.errors import TypingError

    from lanechange.core import params as P
    from lanechange.core.step import N_WORK, SEPARATE_STEP, step_core

    C = 4
    s = np.zeros((P.NF, 2 * C))[:, ::2]  # every other column: not C-contiguous
    with pytest.raises(TypingError, match=SEPARATE_STEP.symbol):
        step_core(
            s,
            np.zeros(P.N_META),
            0.0,
            0,
            False,
            np.zeros(P.n_rand(C)),
            np.zeros(4),
            s.copy(),
            np.zeros(P.N_META),
            np.zeros(P.N_INFO),
            np.zeros((N_WORK, C)),
            np.zeros(P.N_THETA),
        )


_READ_ONLY_PROBE = """
import json, logging, sys
logging.basicConfig(level=logging.WARNING)
import gymnasium as gym, lanechange
from lanechange.core import jit
from lanechange.core.episode import Episode, EpisodeConfig
env = gym.make(lanechange.ENV_ID, render_mode="rgb_array")
obs, info = env.reset(seed=1)
for _ in range(3):
    obs, *_ = env.step(9)
env.render()
Episode(EpisodeConfig(planner="heuristic", seed=2)).step_n(3)
names = {d: f"{d.py_func.__module__}.{d.py_func.__qualname__}" for d in jit.KERNELS}
print(json.dumps({"dir": str(jit.cache_dir()),
                  "misses": {names[d]: sum(d.stats.cache_misses.values()) for d in jit.KERNELS if d.stats.cache_misses},
                  "hits": sum(sum(d.stats.cache_hits.values()) for d in jit.KERNELS)}))
"""


def test_a_read_only_warm_cache_is_used_as_it_is(tmp_path: Path) -> None:
    """issue 30 item 5: a deployer warms the cache, then mounts it read-only.  A fresh process loads every kernel
    from it (no compile, no fallback folder, no warning), here on a real read-only bind mount in a private mount
    namespace (unshare -m)."""
    import json
    import shutil
    import subprocess
    import sys

    from lanechange.core import warmup
    from lanechange.core.episode import warm_group

    unshare = shutil.which("unshare")
    if unshare is None or subprocess.run([unshare, "-m", "true"], capture_output=True).returncode != 0:
        pytest.skip("needs unshare -m (a private mount namespace) for a real read-only mount")
    warmup.ensure([warmup.SIMULATOR], "the read-only cache test", warm_group, quiet=True)  # this process's cache
    src, ro = tmp_path / "src", tmp_path / "ro"
    shutil.copytree(jit.cache_dir(), src / jit.cache_dir().name)
    ro.mkdir()
    script = tmp_path / "probe.py"
    script.write_text(_READ_ONLY_PROBE)
    mount = f"mount --bind {src} {ro} && mount -o remount,bind,ro {ro} && exec {sys.executable} {script}"
    env = {**os.environ, jit.CACHE_ENV: str(ro), "XDG_CACHE_HOME": str(tmp_path / "xdg")}
    done = subprocess.run([unshare, "-m", "sh", "-c", mount], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["dir"] == str(ro / jit.cache_dir().name)  # the read-only folder itself, no fallback
    assert out["misses"] == {} and out["hits"] > 0
    assert "not writable" not in done.stderr and "compiling" not in done.stderr
    assert not (tmp_path / "xdg").exists()  # nothing was written to the user's cache folder
