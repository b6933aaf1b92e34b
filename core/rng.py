"""Random streams of one episode, derived from its seed with SeedSequence.spawn (common random numbers)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STREAMS = ("scene", "world", "filter", "planner")


@dataclass(frozen=True)
class EpisodeStreams:
    """scene: initial-scene warm-up; world: the world's noise and entries; filter: belief updates; planner: search.

    The world consumes a fixed count of draws per step whatever the ego does, so the same seed gives every planner
    the same initial scene and the same world noise.
    """

    scene: np.random.Generator
    world: np.random.Generator
    filter: np.random.Generator
    planner: np.random.Generator

    @classmethod
    def from_seed(cls, seed: int) -> EpisodeStreams:
        children = np.random.SeedSequence(int(seed)).spawn(len(STREAMS))
        return cls(*(np.random.Generator(np.random.PCG64(c)) for c in children))
