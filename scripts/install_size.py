"""The base install's size (issue 30 item 6): build the wheel, install it with its dependencies and no extra into a
fresh venv, and measure the venv; then check, in that venv, that the env steps, that `lanechange simulate` runs, and
that each command whose extra is missing says in one line which to install (exit 2).

Prints one JSON object (the venv's size in MB, its ten largest distributions, each check's outcome); exit code 0
when the size is at most --limit-mb and every check passes, else 1.  pip takes the pinned wheels from its usual
indexes (here, the machine's warm cache and find-links).  The numba kernels load from the cache root named by
LANECHANGE_NUMBA_CACHE when given (the same core/ sources share one cache: core.jit), else they compile on first use.

    python scripts/install_size.py [--limit-mb 500] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "lanechange", "core", "jobs", "server", "cli", "bench", "static")
"""What the wheel is built from (a copy, so the build writes nothing into the checkout)."""
LIMIT_MB = 500.0
"""The issue's target for the base install (highway-env with moviepy: 496 MB)."""
MB = 1024 * 1024
LARGEST = 10
MISSING_EXTRA_EXIT = 2
ENV_PROBE = """
import json, gymnasium as gym, lanechange
env = gym.make(lanechange.ENV_ID)
obs, info = env.reset(seed=3)
for _ in range(5):
    obs, reward, terminated, truncated, info = env.step(9)
print(json.dumps({"shape": list(obs.shape), "steps": info["steps"]}))
"""
MISSING = {
    "serve": ["serve", "--port", "0"],
    "record": ["record", "--out", "x.rrd"],
}
"""A command per extra that the base install lacks, with the extra its one-line error must name."""


def du_bytes(path: Path) -> int:
    """Bytes of the regular files under path (links not followed)."""
    return sum(p.lstat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


def run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 1800) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def measure(work: Path) -> dict[str, object]:
    """Build, install, measure and check in `work`; the JSON report."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    src, dist, venv = work / "src", work / "dist", work / "venv"
    src.mkdir()
    skip = shutil.ignore_patterns("__pycache__", "*.pyc", ".numba-cache", "*.egg-info")
    for name in SOURCES:
        (shutil.copytree if (REPO / name).is_dir() else shutil.copy)(
            REPO / name, src / name, **({"ignore": skip} if (REPO / name).is_dir() else {})
        )
    built = run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w", str(dist), str(src)],
        work,
        env,
    )
    if built.returncode != 0:
        return {"ok": False, "error": "wheel build failed: " + built.stderr[-500:]}
    (wheel,) = dist.glob("lanechange-*.whl")
    run([sys.executable, "-m", "venv", str(venv)], work, env)
    py, cli = venv / "bin" / "python", venv / "bin" / "lanechange"
    installed = run([str(py), "-m", "pip", "install", "--quiet", str(wheel)], work, env)
    if installed.returncode != 0:
        return {"ok": False, "error": "install failed: " + installed.stderr[-500:]}
    site = Path(
        run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], work, env).stdout.strip()
    )
    sizes: dict[str, int] = {}
    for entry in site.iterdir():
        key = entry.name.split("-")[0].removesuffix(".libs").lower()
        sizes[key] = sizes.get(key, 0) + (du_bytes(entry) if entry.is_dir() else entry.lstat().st_size)
    largest = sorted(sizes.items(), key=lambda kv: -kv[1])[:LARGEST]
    checks: dict[str, object] = {}
    probe = run([str(py), "-c", ENV_PROBE], work, env)
    checks["env"] = probe.returncode == 0 and json.loads(probe.stdout.strip().splitlines()[-1])["steps"] == 5
    argv = ["simulate", "--policy", "heuristic", "--rho", "0", "--episodes", "2", "--seed", "0", "--json"]
    sim = run([str(cli), *argv], work, env)
    checks["simulate"] = sim.returncode == 0
    for extra, argv in MISSING.items():
        done = run([str(cli), *argv], work, env)
        lines = done.stderr.strip().splitlines()
        checks[f"missing_{extra}"] = (
            done.returncode == MISSING_EXTRA_EXIT
            and len(lines) == 1
            and f"pip install 'lanechange[{extra}]'" in lines[0]
        )
        checks[f"missing_{extra}_line"] = lines[-1] if lines else ""
    size_mb = du_bytes(venv) / MB
    return {
        "venv_mb": round(size_mb, 1),
        "site_packages_mb": round(du_bytes(site) / MB, 1),
        "largest_mb": {k: round(v / MB, 1) for k, v in largest},
        "checks": checks,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit-mb", type=float, default=LIMIT_MB)
    parser.add_argument("--keep", default=None, help="build in this folder and keep it (default: a temporary one)")
    args = parser.parse_args()
    if args.keep:
        work = Path(args.keep)
        work.mkdir(parents=True, exist_ok=False)
        out = measure(work)
    else:
        with tempfile.TemporaryDirectory(prefix="lanechange-size-") as tmp:
            out = measure(Path(tmp))
    checks = out.get("checks", {})
    ok = "venv_mb" in out and out["venv_mb"] <= args.limit_mb
    ok = ok and all(v for k, v in checks.items() if not k.endswith("_line"))
    out |= {"limit_mb": args.limit_mb, "ok": bool(ok)}
    print(json.dumps(out))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
