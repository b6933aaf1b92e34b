"""bench phases cuts blocks out of step_physics' own source: each block it names is still there, once, and ends where
it says (a changed comment in core/step.py must not turn the profile into a profile of something else)."""

from __future__ import annotations

import inspect

from lanechange.bench.phases import BLOCKS
from lanechange.core.step import step_physics


def test_every_block_the_profile_cuts_is_in_step_physics_once() -> None:
    lines = [ln.strip() for ln in inspect.getsource(step_physics.py_func).splitlines()]
    for name, (first, after) in BLOCKS.items():
        assert lines.count(first) == 1, name
        start = lines.index(first)
        assert after in lines[start + 1 :], name
