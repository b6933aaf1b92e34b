"""The kernels' stack scratch (core.arrays.stack_table and its kin) is released when its function returns: a kernel
that calls them a million times in a loop, as the searches' rollouts do, runs on a default 8 MB thread stack.  A
scratch array that stayed on the caller's stack would take about 80 MB here and crash the process (as a loop of
stack_floats calls written straight into a kernel does: numba inlines them, so each pass takes more stack)."""

from __future__ import annotations

import numpy as np
from numba import njit

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.copula import draw_theta
from lanechange.core.entry import try_entry
from lanechange.core.lanes import build_tables, table_shape
from lanechange.core.model import LaneChangeModel
from lanechange.core.settings import ModelSettings
from lanechange.core.step import N_WORK, step_core

CALLS = 1_000_000


@njit
def _tables_many(s: np.ndarray, n_lanes: int, tab: np.ndarray, calls: int) -> int:
    total = 0
    for _ in range(calls):
        total += build_tables(s, n_lanes, tab)
    return total


@njit
def _entries_many(s: np.ndarray, meta: np.ndarray, z: np.ndarray, pv: np.ndarray, th: np.ndarray, calls: int) -> int:
    total = 0
    for _ in range(calls):
        s2 = s.copy()
        total += try_entry(s2, meta.copy(), z, pv, th)
    return total


@njit
def _draws_many(rs: np.ndarray, pv: np.ndarray, th: np.ndarray, calls: int) -> float:
    total = 0.0
    for _ in range(calls):
        draw_theta(rs, pv, th)
        total += th[0]
    return total


@njit
def _steps_many(s, meta, rnd, pv, s2, meta2, info, work, th, calls):  # noqa: ANN001, ANN202
    total = 0.0
    for _ in range(calls):
        step_core(s, meta, 0.0, 0, False, rnd, pv, s2, meta2, info, work, th)
        total += info[P.I_REWARD]
    return total


def _scene() -> tuple[LaneChangeModel, np.ndarray, np.ndarray]:
    model = LaneChangeModel(ModelSettings())
    st = model.initial_state(np.random.default_rng(3))
    return model, st.data, st.meta


def test_neighbour_tables_in_a_loop_keep_the_stack() -> None:
    model, s, _ = _scene()
    n_lanes = int(model.pv[P.P_N_LANES])
    tab = np.empty(table_shape(n_lanes, s.shape[1]), dtype=np.int64)
    n = build_tables(s, n_lanes, tab)
    assert _tables_many(s, n_lanes, tab, CALLS) == n * CALLS


def test_entry_in_a_loop_keeps_the_stack() -> None:
    model, s, meta = _scene()
    s = s.copy()
    s[P.PRES, 1:] = 0.0  # an empty road: every call places a car
    z = np.zeros(P.N_STEP_NORMALS)
    th = np.empty(P.N_THETA)
    assert _entries_many(s, meta, z, model.pv, th, CALLS // 10) == CALLS // 10


def test_world_step_in_a_loop_keeps_the_stack() -> None:
    model, s, meta = _scene()
    C = s.shape[1]
    rnd = np.full(P.n_rand(C), 0.5)
    out = _steps_many(
        s, meta, rnd, model.pv, np.empty_like(s), np.empty_like(meta), np.empty(P.N_INFO), np.empty((N_WORK, C)),
        np.empty(P.N_THETA), CALLS,
    )  # fmt: skip
    assert np.isfinite(out)


def test_behaviour_draws_in_a_loop_keep_the_stack() -> None:
    pv = LaneChangeModel(ModelSettings(rho=0.5)).pv  # 0 < rho < 1: the copula's normals
    with pcg64.kernel_state(np.random.default_rng(1)) as rs:
        assert np.isfinite(_draws_many(rs, pv, np.empty(P.N_THETA), CALLS))
