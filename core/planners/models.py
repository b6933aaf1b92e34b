"""The small model interface the compiled searches call (SPEC §7): legal actions, a sampled transition, a leaf value
and the POMCPOW observation weight, chosen by the TYPE of the model value the searches are given.

Numba cannot cache a kernel that takes functions (or closures) as arguments, so the searches take a model value, a
NamedTuple owned by the Python model (its `search_model`), and each m_* stub below is a `numba.extending.overload`
whose implementation is picked at compile time by the NamedTuple's class: one specialisation per model type, each
cached like any kernel.  This module holds the freeway's (core.model.FreewayModel); another model registers its own
overloads of the same stubs where it is defined (the toy problems of core.testing.toy, imported only by the tests),
so the searches carry no branch for any one model.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import types
from numba.extending import overload

from lanechange.core import params as P
from lanechange.core.actions import legal_actions
from lanechange.core.jit import KERNEL_OPTIONS
from lanechange.core.model import FreewayModel
from lanechange.core.observation import car_likelihood
from lanechange.core.planners.common import redraw_all, rollout
from lanechange.core.step import call_step_core, draw_step_randoms


def is_model(model: types.Type, cls: type) -> bool:
    """Whether the numba type `model` is that of a NamedTuple of class cls (for the overloads' type dispatch)."""
    return isinstance(model, types.BaseNamedTuple) and model.instance_class is cls


def m_legal(model: NamedTuple, s: np.ndarray, pv: np.ndarray, mask: np.ndarray, acc: np.ndarray, lat: np.ndarray):
    """Legal-action mask of state s plus each action's acceleration and lateral direction (compiled code only)."""
    raise NotImplementedError("m_legal is implemented per model type by numba overloads")


def m_transition(
    model: NamedTuple,
    s: np.ndarray,
    meta: np.ndarray,
    action: int,
    acc: float,
    lat: int,
    pv: np.ndarray,
    rs: np.ndarray,
    s2: np.ndarray,
    meta2: np.ndarray,
    info: np.ndarray,
    work: np.ndarray,
    th: np.ndarray,
    rnd: np.ndarray,
):
    """Sample (s2, meta2) ~ G(s, a); info holds the reward and the terminal code (compiled code only)."""
    raise NotImplementedError("m_transition is implemented per model type by numba overloads")


def m_rollout(
    model: NamedTuple,
    s: np.ndarray,
    meta: np.ndarray,
    pv: np.ndarray,
    rs: np.ndarray,
    depth: int,
    record: bool,
    rx: np.ndarray,
    ry: np.ndarray,
    rid: np.ndarray,
    rdist: np.ndarray,
    rtime: np.ndarray,
):
    """Value of a new leaf with `depth` steps left, optionally recording its rollout (compiled code only)."""
    raise NotImplementedError("m_rollout is implemented per model type by numba overloads")


def m_weight(model: NamedTuple, nxt: np.ndarray, obs: np.ndarray, c: int, pv: np.ndarray):
    """Weight of car c's behaviour in the simulated next state nxt given an observation node's observation
    (compiled code only)."""
    raise NotImplementedError("m_weight is implemented per model type by numba overloads")


@overload(m_legal, jit_options=KERNEL_OPTIONS)
def _freeway_legal(model, s, pv, mask, acc, lat):
    if not is_model(model, FreewayModel):
        return None

    def impl(model, s, pv, mask, acc, lat):
        legal_actions(s, pv, mask, acc, lat)

    return impl


@overload(m_transition, jit_options=KERNEL_OPTIONS)
def _freeway_transition(model, s, meta, action, acc, lat, pv, rs, s2, meta2, info, work, th, rnd):
    """The redraw model first gives every car of s (in place) a fresh behaviour from Θ: the Naive MDP's transition."""
    if not is_model(model, FreewayModel):
        return None

    def impl(model, s, meta, action, acc, lat, pv, rs, s2, meta2, info, work, th, rnd):
        if model.redraw:
            redraw_all(s, pv, rs, th)
        draw_step_randoms(rs, rnd, s.shape[1])
        call_step_core(s, meta, acc, lat, False, rnd, pv, s2, meta2, info, work, th)

    return impl


@overload(m_rollout, jit_options=KERNEL_OPTIONS)
def _freeway_rollout(model, s, meta, pv, rs, depth, record, rx, ry, rid, rdist, rtime):
    """The heuristic rollout (redrawing behaviours in the redraw model)."""
    if not is_model(model, FreewayModel):
        return None

    def impl(model, s, meta, pv, rs, depth, record, rx, ry, rid, rdist, rtime):
        return rollout(s, meta, pv, rs, depth, model.redraw, record, rx, ry, rid, rdist, rtime)

    return impl


@overload(m_weight, jit_options=KERNEL_OPTIONS)
def _freeway_weight(model, nxt, obs, c, pv):
    """The filter's likelihood of the observed car given the simulated one (0: the car is not the same one)."""
    if not is_model(model, FreewayModel):
        return None

    def impl(model, nxt, obs, c, pv):
        if nxt[P.PRES, c] < 0.5 or obs[P.PRES, c] < 0.5 or nxt[P.ID, c] != obs[P.ID, c]:
            return 0.0
        return car_likelihood(
            nxt[P.X, c], nxt[P.Y, c], nxt[P.V, c], nxt[P.TH0 + P.A_MAX, c], obs[P.X, c], obs[P.Y, c], obs[P.V, c], pv
        )

    return impl
