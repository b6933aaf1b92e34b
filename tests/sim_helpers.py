"""Shared helpers for the simulator tests: scene builders and step wrappers (SPEC §1-5)."""

from __future__ import annotations

import numpy as np

from lanechange.core import params as P
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State
from lanechange.core.step import N_WORK, step_core


def make_state(settings: ModelSettings, cars: list[dict], ego: dict | None = None) -> State:
    """A state with the ego (slot 0, x = ego_x) and the given other cars; theta defaults to the normal driver."""
    st = State.empty(settings)
    if ego:
        for key, row in (("y", P.Y), ("v", P.V), ("ydot", P.YD)):
            if key in ego:
                st.data[row, 0] = ego[key]
    for k, car in enumerate(cars):
        i = k + 1
        st.data[P.X, i] = car["x"]
        st.data[P.Y, i] = car.get("y", 1.0)
        st.data[P.V, i] = car.get("v", 30.0)
        st.data[P.YD, i] = car.get("ydot", 0.0)
        st.data[P.PRES, i] = 1.0
        st.data[P.ID, i] = st.meta[P.M_NEXT_ID]
        st.meta[P.M_NEXT_ID] += 1
        th = np.array(car.get("theta", P.NORMAL), dtype=float)
        st.data[P.TH0 :, i] = th
    return st


def kernel_step(
    st: State,
    pv: np.ndarray,
    ego_acc: float = 0.0,
    ego_lat: int = 0,
    ego_idm: bool = False,
    rnd: np.ndarray | None = None,
) -> tuple[State, np.ndarray]:
    """One compiled step with explicit randoms (default: noise-free-ish mid uniforms, no-entry normals)."""
    C = st.capacity
    if rnd is None:
        rnd = np.concatenate([np.full(C, 0.5), np.zeros(10)])
    s2 = np.empty_like(st.data)
    m2 = np.empty_like(st.meta)
    info = np.empty(P.N_INFO)
    work = np.empty((N_WORK, C))
    step_core(st.data, st.meta, float(ego_acc), int(ego_lat), ego_idm, rnd, pv, s2, m2, info, work, np.empty(8))
    return State(s2, m2), info


def no_entry(settings: ModelSettings) -> np.ndarray:
    """Settings vector with scene entry switched off (for constructed scenes)."""
    pv = settings.vector()
    pv[P.P_ENTRY] = 0.0
    return pv


def step_randoms(rng: np.random.Generator, capacity: int) -> np.ndarray:
    """One step's random vector: `capacity` uniforms then 10 standard normals (core.step.draw_step_randoms)."""
    return np.concatenate([rng.random(capacity), rng.standard_normal(10)])


def theta_with(**changes: float) -> np.ndarray:
    """The normal driver's parameters with some changed by name (v0, T, s0, a, b, p, b_safe, a_thr)."""
    th = P.NORMAL.copy()
    for name, value in changes.items():
        th[P.THETA_NAMES.index(name)] = value
    return th


def overlapping_pairs(st: State, l_car: float = 4.0, width_lanes: float = 0.5) -> list[tuple[int, int]]:
    """Pairs of present cars whose 4 m x 2 m boxes overlap (lanes are 4 m wide, so 2 m is half a lane)."""
    idx = np.nonzero(st.present)[0]
    out = []
    for a, i in enumerate(idx):
        for j in idx[a + 1 :]:
            if abs(st.x[i] - st.x[j]) < l_car and abs(st.y[i] - st.y[j]) < width_lanes:
                out.append((int(i), int(j)))
    return out


def random_scene(settings: ModelSettings, rng: np.random.Generator) -> State:
    """A random, not necessarily calm, scene: up to N_max cars (some mid-change) with no two boxes touching."""
    from lanechange.core.copula import sample_theta

    n = int(rng.integers(1, settings.n_max + 1))
    ego_y = float(rng.integers(1, settings.n_lanes + 1))
    ego_ydot = 0.0
    if rng.random() < 0.3 and ego_y < settings.n_lanes:
        ego_y += 0.5
        ego_ydot = (1.0 if rng.random() < 0.5 else -1.0) * settings.ydot_lc
    placed = [(settings.ego_x, ego_y)]
    theta = sample_theta(settings, n, rng)
    cars: list[dict] = []
    for _ in range(1000):
        if len(cars) == n:
            break
        x = rng.uniform(0.0, settings.scene_length)
        y = float(rng.integers(1, settings.n_lanes + 1))
        ydot = 0.0
        if rng.random() < 0.25 and y < settings.n_lanes:
            y += 0.5
            ydot = (1.0 if rng.random() < 0.5 else -1.0) * settings.ydot_lc
        if any(abs(x - px) < settings.l_car + rng.uniform(0.0, 3.0) and abs(y - py) <= 1.0 for px, py in placed):
            continue
        placed.append((x, y))
        cars.append(dict(x=x, y=y, v=rng.uniform(15.0, 40.0), ydot=ydot, theta=theta[len(cars)]))
    return make_state(settings, cars, ego=dict(y=ego_y, v=rng.uniform(15.0, 40.0), ydot=ego_ydot))
