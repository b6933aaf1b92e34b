"""Fixed-seed closed-loop episodes of every planner, compared with values captured before the architecture refactor
(issue 12): the planners' numbers must not change when the code around them is reshaped.

Each case runs one seeded episode at a tiny search budget and compares, exactly, the SPEC §8 record (timings left
out), the action and reward of every step, a digest of every step's root action values and visits, and a digest of
the final state and belief (its tracked slots).  Regenerate (only when a change is *meant* to alter results) with
``python tests/test_golden_episodes.py``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from lanechange.core.episode import Episode, EpisodeConfig

GOLDEN = Path(__file__).with_name("data") / "golden_episodes.json"
TIMING_KEYS = ("mean_plan_ms", "max_plan_ms")
PLANNERS = (
    "omniscient",
    "assume-normal",
    "naive-mdp",
    "naive-mdp-terminal",
    "mean-state-mdp",
    "qmdp",
    "pomcpow",
    "heuristic",
)
# (planner, world rho): rho = 1 switches QMDP and POMCPOW to the aggressiveness filter.
CASES = tuple((p, 0.0) for p in PLANNERS) + (("qmdp", 1.0), ("pomcpow", 1.0))


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:20]


def run_case(planner: str, rho: float) -> dict:
    """The compared outcome of one seeded episode."""
    ep = Episode(EpisodeConfig(planner=planner, rho=rho, lam=1.0, seed=7, iterations=20, depth=8))
    actions, rewards, roots = [], [], []
    while not ep.done:
        rec = ep.step()
        actions.append(rec.action)
        rewards.append(rec.reward)
        d = ep.last_decision
        roots.append(_digest(d.q, d.n))
    record = {k: v for k, v in ep.record().items() if k not in TIMING_KEYS}
    out = {
        "record": record,
        "actions": actions,
        "rewards": rewards,
        "roots": _digest(np.array([r.encode() for r in roots])),
        "state": _digest(ep.state.data, ep.state.meta),
    }
    b = ep.belief
    if b is not None:
        tracked = b.ids >= 0  # an untracked slot's particles mean nothing (the filter reuses its buffers)
        out["belief"] = _digest(b.theta[tracked], b.weights[tracked], b.ids)
    return out


def _key(planner: str, rho: float) -> str:
    return f"{planner}@rho={rho:g}"


@pytest.mark.parametrize(("planner", "rho"), CASES, ids=[_key(*c) for c in CASES])
def test_episode_matches_golden(planner: str, rho: float) -> None:
    golden = json.loads(GOLDEN.read_text())[_key(planner, rho)]
    got = json.loads(json.dumps(run_case(planner, rho)))
    assert got["record"] == golden["record"]
    assert got["actions"] == golden["actions"]
    assert got["rewards"] == golden["rewards"]
    assert got == golden


if __name__ == "__main__":
    data = {_key(p, r): run_case(p, r) for p, r in CASES}
    lines = [f"{json.dumps(k)}: {json.dumps(v, sort_keys=True)}" for k, v in sorted(data.items())]
    GOLDEN.write_text("{\n" + ",\n".join(lines) + "\n}\n")
    print(f"wrote {GOLDEN} ({len(data)} cases)", file=sys.stderr)
