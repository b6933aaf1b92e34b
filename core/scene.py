"""Initial scene (SPEC §4): the ego alone, then a 200-step warm-up as a lane-keeping normal IDM car."""

from __future__ import annotations

import numpy as np

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.arrays import copy_matrix, copy_vector
from lanechange.core.jit import kernel
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State
from lanechange.core.step import N_WORK, call_step_core, draw_step_randoms


@kernel
def warm_up(s: np.ndarray, meta: np.ndarray, pv: np.ndarray, rs: np.ndarray, steps: int) -> None:
    """Run `steps` world steps in place with the ego as an IDM car, then reset distance, time and step count; rs is
    the scene generator's PCG64 kernel state (core.pcg64)."""
    C = s.shape[1]
    rnd = np.empty(P.n_rand(C))
    s2 = np.empty_like(s)
    meta2 = np.empty_like(meta)
    info = np.empty(P.N_INFO)
    work = np.empty((N_WORK, C))
    th = np.empty(P.N_THETA)
    for _ in range(steps):
        draw_step_randoms(rs, rnd, C)
        call_step_core(s, meta, 0.0, 0, True, rnd, pv, s2, meta2, info, work, th)
        copy_matrix(s, s2)
        copy_vector(meta, meta2)
    meta[P.M_DIST] = 0.0
    meta[P.M_TIME] = 0.0
    meta[P.M_STEPS] = 0.0


def initial_state(settings: ModelSettings, rng: np.random.Generator) -> State:
    """The initial scene, a function of the scene generator's seed only."""
    st = State.empty(settings)
    with pcg64.kernel_state(rng) as rs:
        warm_up(st.data, st.meta, settings.vector(), rs, settings.warmup_steps)
    return st
