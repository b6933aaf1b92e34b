"""The small model interface the compiled searches call: legal actions, a sampled transition, a rollout value,
the Naive MDP's behaviour redraw and the POMCPOW observation weight, dispatched on an integer model id.

Numba cannot cache a kernel that takes functions as arguments, so the searches take a model id instead and stay
generic over every model registered here: the freeway world and the two reference problems of core.toy.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from core import params as P
from core import toy
from core.actions import legal_actions
from core.filters.kernels import car_likelihood
from core.jit import kernel
from core.planners.common import redraw_all, rollout
from core.step import draw_step_randoms, step_core


class ModelId(IntEnum):
    """The models the compiled searches can plan in (passed to the kernels as ints)."""

    LANECHANGE = 0  # the freeway world (SPEC §1-5)
    LANECHANGE_REDRAW = 1  # the freeway with every car's behaviour redrawn from Θ before each step (OutcomeMDP)
    CHAIN = 2  # core.toy's chain MDP
    TIGER = 3  # core.toy's tiger POMDP


MODEL_LANECHANGE = int(ModelId.LANECHANGE)
MODEL_LANECHANGE_REDRAW = int(ModelId.LANECHANGE_REDRAW)
MODEL_CHAIN = int(ModelId.CHAIN)
MODEL_TIGER = int(ModelId.TIGER)


@kernel
def is_freeway(model: int) -> bool:
    """The freeway world, with or without the behaviour redraw."""
    return model == MODEL_LANECHANGE or model == MODEL_LANECHANGE_REDRAW


@kernel
def m_legal(model: int, s: np.ndarray, pv: np.ndarray, mask: np.ndarray, acc: np.ndarray, lat: np.ndarray) -> None:
    """Legal-action mask plus each action's acceleration and lateral direction (the freeway's only)."""
    if is_freeway(model):
        legal_actions(s, pv, mask, acc, lat)
        return
    for k in range(P.N_ACTIONS):
        acc[k] = 0.0
        lat[k] = 0
    if model == MODEL_CHAIN:
        toy.chain_legal(s, mask)
    else:
        toy.tiger_legal(s, mask)


@kernel
def m_transition(
    model: int,
    s: np.ndarray,
    meta: np.ndarray,
    action: int,
    acc: float,
    lat: int,
    pv: np.ndarray,
    rng: np.random.Generator,
    s2: np.ndarray,
    meta2: np.ndarray,
    info: np.ndarray,
    work: np.ndarray,
    th: np.ndarray,
    rnd: np.ndarray,
) -> None:
    """Sample (s2, meta2) ~ G(s, a); info holds the reward and the terminal code.

    The redraw model first gives every car of s (in place) a fresh behaviour from Θ: the Naive MDP's transition.
    """
    if model == MODEL_LANECHANGE_REDRAW:
        redraw_all(s, pv, rng, th)
    if is_freeway(model):
        draw_step_randoms(rng, rnd, s.shape[1])
        step_core(s, meta, acc, lat, False, rnd, pv, s2, meta2, info, work, th)
        return
    meta2[:] = meta
    meta2[P.M_STEPS] += 1.0
    if model == MODEL_CHAIN:
        toy.chain_step(s, action, rng, s2, info)
    else:
        toy.tiger_step(s, action, rng, s2, info)


@kernel
def m_rollout(
    model: int,
    s: np.ndarray,
    meta: np.ndarray,
    pv: np.ndarray,
    rng: np.random.Generator,
    depth: int,
    record: bool,
    rx: np.ndarray,
    ry: np.ndarray,
    rid: np.ndarray,
    rdist: np.ndarray,
    rtime: np.ndarray,
) -> float:
    """Value of a new leaf: the heuristic rollout on the freeway (redrawing behaviours in the redraw model), 0 for
    the reference problems."""
    if is_freeway(model):
        redraw = model == MODEL_LANECHANGE_REDRAW
        return rollout(s, meta, pv, rng, depth, redraw, record, rx, ry, rid, rdist, rtime)
    return 0.0


@kernel
def m_weight(model: int, nxt: np.ndarray, obs: np.ndarray, c: int, pv: np.ndarray) -> float:
    """Weight of car c's behaviour in the simulated next state nxt given an observation node's observation."""
    if model == MODEL_TIGER:
        return toy.tiger_weight(nxt, obs, c)
    if nxt[P.PRES, c] < 0.5 or obs[P.PRES, c] < 0.5 or nxt[P.ID, c] != obs[P.ID, c]:
        return 0.0
    if model == MODEL_CHAIN:
        return 1.0
    return car_likelihood(
        nxt[P.X, c], nxt[P.Y, c], nxt[P.V, c], nxt[P.TH0 + P.A_MAX, c], obs[P.X, c], obs[P.Y, c], obs[P.V, c], pv
    )
