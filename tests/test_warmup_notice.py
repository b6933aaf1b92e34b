"""First use is never silent, warm use is quiet (issue 30 item 5): core.warmup's one line and progress bar while a
group compiles, its stamps in the cache, `lanechange warmup`, and a fresh process on a warm cache saying nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lanechange.core import jit, warmup

WARM_PROBE = """
import sys, time
t0 = time.perf_counter()
import gymnasium as gym, lanechange
t1 = time.perf_counter()
env = gym.make(lanechange.ENV_ID)
obs, info = env.reset(seed=0)
t2 = time.perf_counter()
env.step(9)
print(round(t1 - t0, 3), round(t2 - t1, 3))
"""


@pytest.fixture
def fresh_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty cache root for this test (the stamps go there); this process's groups forgotten."""
    monkeypatch.setenv(jit.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(warmup, "_done", set())
    monkeypatch.setattr(warmup, "_notices", True)
    return tmp_path / "cache"


def test_a_cold_group_is_announced_in_one_line_with_a_bar_then_stamped(fresh_cache: Path, capsys) -> None:
    ran: list[str] = []

    def work(name: str) -> None:
        ran.append(name)
        time.sleep(2 * warmup.TICK_S)  # the bar moves at least once

    warmup.ensure(["simulator", "qmdp"], "the test", work)
    err = capsys.readouterr().err
    first = err.splitlines()[0]
    assert ran == ["simulator", "qmdp"]
    assert first.startswith("lanechange: compiling the numba kernels before the test once (about ")
    assert str(jit.cache_dir()) in first and "`lanechange warmup`" in first
    assert "compiling" in err.splitlines()[-1] and "done" in err  # tqdm's bar, closed at 100 %
    assert f"{round(warmup.NOMINAL_S['simulator'] + warmup.DEFAULT_NOMINAL_S)}/" in err  # the ETA's total
    assert warmup.is_warm("simulator") and warmup.is_warm("qmdp")
    assert (jit.cache_dir() / warmup.STAMP_FOLDER / "qmdp").read_text().startswith("numba ")
    warmup.ensure(["simulator", "qmdp"], "the test", work)  # warm now: nothing runs, nothing is said
    assert ran == ["simulator", "qmdp"] and capsys.readouterr().err == ""


def test_a_stamp_from_another_process_is_enough(fresh_cache: Path, capsys) -> None:
    warmup.mark_warm("pomcpow")
    warmup._done.clear()
    warmup.ensure(["pomcpow"], "the test", lambda name: pytest.fail("a stamped group ran again"))
    assert capsys.readouterr().err == ""


def test_quiet_warms_without_a_word_and_notices_off_do_nothing(
    fresh_cache: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    ran: list[str] = []
    warmup.ensure(["simulator"], "a job", ran.append, quiet=True)
    assert ran == ["simulator"] and capsys.readouterr().err == "" and warmup.is_warm("simulator")
    monkeypatch.setenv(warmup.NOTICE_ENV, "0")  # a job worker: the process that started it has said it
    warmup.ensure(["omniscient"], "a job", ran.append)
    warmup.set_notices(False)  # the service
    monkeypatch.delenv(warmup.NOTICE_ENV)
    warmup.ensure(["omniscient"], "a job", ran.append)
    assert ran == ["simulator"] and not warmup.is_warm("omniscient")


def test_a_warm_process_says_nothing_and_lanechange_warmup_has_nothing_to_do() -> None:
    """After `lanechange warmup`, a fresh process's gym.make + reset prints nothing (and its time is reported)."""
    cli = Path(sys.executable).parent / "lanechange"
    env = {k: v for k, v in os.environ.items() if k != warmup.NOTICE_ENV}
    first = subprocess.run([str(cli), "warmup", "--json"], capture_output=True, text=True, env=env, timeout=1800)
    assert first.returncode == 0, first.stderr[-2000:]
    again = subprocess.run([str(cli), "warmup", "--json"], capture_output=True, text=True, env=env, timeout=600)
    out = json.loads(again.stdout.strip().splitlines()[-1])
    assert again.returncode == 0 and out["compiled"] == [] and out["seconds"] == 0.0 and again.stderr == ""
    assert out["groups"][0] == "simulator" and "pomcpow" in out["groups"]
    probe = subprocess.run([sys.executable, "-c", WARM_PROBE], capture_output=True, text=True, env=env, timeout=600)
    assert probe.returncode == 0 and probe.stderr == "", probe.stderr[-2000:]
    imports_s, make_reset_s = map(float, probe.stdout.split())
    print(f"fresh process, warm cache: import {imports_s} s, gym.make + reset {make_reset_s} s")


def test_warmup_refuses_an_unwritable_cache_folder(tmp_path: Path) -> None:
    blocked = tmp_path / "file"
    blocked.write_text("")
    cli = Path(sys.executable).parent / "lanechange"
    done = subprocess.run([str(cli), "warmup", "--cache", str(blocked / "x")], capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.strip().splitlines() == [
        f"lanechange warmup: error: --cache: cannot write the folder {blocked / 'x'}"
    ]


@pytest.mark.slow
def test_the_env_on_a_cold_cache_announces_the_compile(tmp_path: Path) -> None:
    """A fresh process with an empty cache: the env's first reset says what compiles and shows the bar (about a
    minute of compiling on this machine), then steps."""
    env = {**os.environ, jit.CACHE_ENV: str(tmp_path / "cold")}
    env.pop(warmup.NOTICE_ENV, None)
    done = subprocess.run([sys.executable, "-c", WARM_PROBE], capture_output=True, text=True, env=env, timeout=1800)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stderr.splitlines()
    assert lines[0].startswith("lanechange: compiling the numba kernels before the env's first reset() once")
    assert "100%" in done.stderr and "done" in done.stderr
    assert (next((tmp_path / "cold").iterdir()) / warmup.STAMP_FOLDER / warmup.SIMULATOR).is_file()
