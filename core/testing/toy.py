"""Two small reference problems with known answers, behind the freeway's Python model interface (core.model:
`settings`, `gamma`, `initial_state`, `actions`, `step`, `heuristic`, `search_model`), so the tests solve them with
`core.planners.make_planner` like any user, the way POMCPOW.jl runs `test_solver(solver, BabyPOMDP())`.

- Chain MDP: from A, action 0 pays 0.5 and ends; action 1 pays 0 and moves to B (p = 0.7) or C (0.3); in B action 0
  pays 1.0, in C action 1 pays 0.2, and every action there ends the episode.  Q(A, 1) = 0.95 * 0.76 = 0.722 > 0.5.
- Tiger POMDP (Kaelbling et al.): the tiger is behind the left (0) or right (1) door, hidden in car 1's first
  behaviour parameter; listening (action 0) costs 1 and hears the right side with p = 0.85; opening a door
  (1 left, 2 right) pays +10 without the tiger behind it and -100 with it, and ends the episode.  The heard side is the
  observation, stored in car 1's x row (-1: nothing heard).

Both live in the state-array layout (core.state) and give the compiled searches their model by type: ChainModel and
TigerModel register their own overloads of core.planners.models' stubs when this module is imported, so production
kernels carry no branch for them; specialisations on these types are never written to numba's cache (core.jit).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import overload

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.jit import KERNEL_OPTIONS
from lanechange.core.model import StepResult
from lanechange.core.planners.models import is_model, m_legal, m_rollout, m_transition, m_weight
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State
from lanechange.core.step import N_WORK

CHAIN_A, CHAIN_B, CHAIN_C, CHAIN_END = 0.0, 1.0, 2.0, 3.0
CHAIN_ACTIONS = 2  # actions 0 and 1 in every state
CHAIN_TO_B_P = 0.7
CHAIN_QUIT_REWARD = 0.5  # action 0 in A
CHAIN_B_REWARD = 1.0  # action 0 in B
CHAIN_C_REWARD = 0.2  # action 1 in C

TIGER_LISTEN, TIGER_OPEN_LEFT, TIGER_OPEN_RIGHT = 0, 1, 2
TIGER_ACTIONS = 3
TIGER_LEFT, TIGER_RIGHT = 0.0, 1.0
TIGER_HEAR_P = 0.85
TIGER_LISTEN_REWARD = -1.0
TIGER_ESCAPE_REWARD = 10.0
TIGER_EATEN_REWARD = -100.0
TIGER_NOTHING_HEARD = -1.0
TIGER_CAR = 1  # the car slot whose first behaviour parameter hides the tiger and whose x row holds what was heard
TOY_CAPACITY = 2
TOY_END = P.TERM_LANE  # the terminal code both problems end with


class ChainModel(NamedTuple):
    """The chain MDP as the compiled searches see it (its type picks the overloads below)."""


class TigerModel(NamedTuple):
    """The tiger POMDP as the compiled searches see it."""


@overload(m_legal, jit_options=KERNEL_OPTIONS)
def _toy_legal(model, s, pv, mask, acc, lat):
    if is_model(model, ChainModel):
        n = CHAIN_ACTIONS
    elif is_model(model, TigerModel):
        n = TIGER_ACTIONS
    else:
        return None

    def impl(model, s, pv, mask, acc, lat):
        for k in range(P.N_ACTIONS):
            mask[k] = k < n
            acc[k] = 0.0
            lat[k] = 0

    return impl


@overload(m_transition, jit_options=KERNEL_OPTIONS)
def _chain_transition(model, s, meta, action, acc, lat, pv, rs, s2, meta2, info, work, th, rnd):
    if not is_model(model, ChainModel):
        return None

    def impl(model, s, meta, action, acc, lat, pv, rs, s2, meta2, info, work, th, rnd):
        s2[:, :] = s
        meta2[:] = meta
        meta2[P.M_STEPS] += 1.0
        st = s[P.X, 0]
        r = 0.0
        nxt = CHAIN_END
        if st == CHAIN_A:
            if action == 0:
                r = CHAIN_QUIT_REWARD
            else:
                nxt = CHAIN_B if pcg64.random(rs) < CHAIN_TO_B_P else CHAIN_C
        elif st == CHAIN_B:
            r = CHAIN_B_REWARD if action == 0 else 0.0
        elif st == CHAIN_C:
            r = CHAIN_C_REWARD if action == 1 else 0.0
        s2[P.X, 0] = nxt
        info[P.I_REWARD] = r
        info[P.I_TERM] = TOY_END if nxt == CHAIN_END else P.TERM_NONE

    return impl


@overload(m_transition, jit_options=KERNEL_OPTIONS)
def _tiger_transition(model, s, meta, action, acc, lat, pv, rs, s2, meta2, info, work, th, rnd):
    if not is_model(model, TigerModel):
        return None

    def impl(model, s, meta, action, acc, lat, pv, rs, s2, meta2, info, work, th, rnd):
        s2[:, :] = s
        meta2[:] = meta
        meta2[P.M_STEPS] += 1.0
        tiger = s[P.TH0, TIGER_CAR]
        if action == TIGER_LISTEN:
            correct = pcg64.random(rs) < TIGER_HEAR_P
            s2[P.X, TIGER_CAR] = tiger if correct else TIGER_LEFT + TIGER_RIGHT - tiger  # the other door
            info[P.I_REWARD] = TIGER_LISTEN_REWARD
            info[P.I_TERM] = P.TERM_NONE
            return
        opened = TIGER_LEFT if action == TIGER_OPEN_LEFT else TIGER_RIGHT
        s2[P.X, TIGER_CAR] = TIGER_NOTHING_HEARD
        info[P.I_REWARD] = TIGER_EATEN_REWARD if opened == tiger else TIGER_ESCAPE_REWARD
        info[P.I_TERM] = TOY_END

    return impl


@overload(m_rollout, jit_options=KERNEL_OPTIONS)
def _toy_rollout(model, s, meta, pv, rs, depth, record, rx, ry, rid, rdist, rtime):
    """A new leaf is worth 0: the searches' answers on these problems come from the tree alone."""
    if not (is_model(model, ChainModel) or is_model(model, TigerModel)):
        return None

    def impl(model, s, meta, pv, rs, depth, record, rx, ry, rid, rdist, rtime):
        return 0.0

    return impl


@overload(m_weight, jit_options=KERNEL_OPTIONS)
def _tiger_weight(model, nxt, obs, c, pv):
    """Probability of the observation in obs given the tiger's side in nxt (1 for the other slot)."""
    if not is_model(model, TigerModel):
        return None

    def impl(model, nxt, obs, c, pv):
        heard = obs[P.X, TIGER_CAR]
        if c != TIGER_CAR or heard < 0.0:
            return 1.0
        return TIGER_HEAR_P if heard == nxt[P.TH0, TIGER_CAR] else 1.0 - TIGER_HEAR_P

    return impl


@njit(**KERNEL_OPTIONS)
def _legal(model, s, pv, mask, acc, lat) -> None:
    m_legal(model, s, pv, mask, acc, lat)


@njit(**KERNEL_OPTIONS)
def _step(model, s, meta, action, pv, rs, s2, meta2, info) -> None:
    C = s.shape[1]
    work, th, rnd = np.empty((N_WORK, C)), np.empty(P.N_THETA), np.empty(P.n_rand(C))
    m_transition(model, s, meta, action, 0.0, 0, pv, rs, s2, meta2, info, work, th, rnd)


class _ToyProblem:
    """The Python model interface of core.model.LaneChangeModel over a toy's compiled overloads."""

    def __init__(self, search_model: NamedTuple, settings: ModelSettings | None = None) -> None:
        self.settings = settings or ModelSettings()
        self.pv = self.settings.vector()
        self._search_model = search_model

    @property
    def gamma(self) -> float:
        return self.settings.gamma

    def search_model(self, redraw: bool = False) -> NamedTuple:
        """The value the compiled searches plan in (a toy has no behaviours to redraw)."""
        if redraw:
            raise ValueError(f"{type(self).__name__} has no behaviour model to redraw")
        return self._search_model

    def actions(self, state: State) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(legal mask, acceleration, lateral direction) of the ten actions (the toys' are all 0)."""
        mask = np.empty(P.N_ACTIONS, dtype=np.bool_)
        acc = np.empty(P.N_ACTIONS)
        lat = np.empty(P.N_ACTIONS, dtype=np.int64)
        _legal(self._search_model, state.data, self.pv, mask, acc, lat)
        return mask, acc, lat

    def heuristic(self, state: State) -> int:
        """The first action."""
        return 0

    def step(self, state: State, action: int, rng: np.random.Generator) -> StepResult:
        """Sample the next state and reward with the same compiled transition the searches use."""
        mask, _, _ = self.actions(state)
        if not 0 <= action < P.N_ACTIONS or not mask[action]:
            raise ValueError(f"action {action} is not legal in this state")
        nxt = State(np.empty_like(state.data), np.empty_like(state.meta))
        info = np.zeros(P.N_INFO)
        with pcg64.kernel_state(rng) as rs:
            _step(self._search_model, state.data, state.meta, int(action), self.pv, rs, nxt.data, nxt.meta, info)
        return StepResult(nxt, float(info[P.I_REWARD]), P.TERMINAL_NAMES[int(info[P.I_TERM])], 0, False, 0.0, -1)


class ChainMDP(_ToyProblem):
    """The chain MDP (fully observable: plan on the true state)."""

    def __init__(self, settings: ModelSettings | None = None) -> None:
        super().__init__(ChainModel(), settings)

    def initial_state(self, rng: np.random.Generator) -> State:
        """State A (the ego slot's x row holds the chain state)."""
        s = State(np.zeros((P.NF, TOY_CAPACITY)), np.zeros(P.N_META))
        s.data[P.X, 0] = CHAIN_A
        s.data[P.PRES, 0] = 1.0
        return s


class TigerPOMDP(_ToyProblem):
    """The tiger POMDP: plan on `state.observation()` (the tiger's side hidden) with a TigerBelief."""

    def __init__(self, settings: ModelSettings | None = None) -> None:
        super().__init__(TigerModel(), settings)

    def initial_state(self, rng: np.random.Generator) -> State:
        """Nothing heard yet; the tiger behind a door drawn uniformly."""
        s = State(np.zeros((P.NF, TOY_CAPACITY)), np.zeros(P.N_META))
        s.data[P.PRES, :] = 1.0
        s.data[P.ID, TIGER_CAR] = TIGER_CAR
        s.data[P.X, TIGER_CAR] = TIGER_NOTHING_HEARD
        s.data[P.TH0, TIGER_CAR] = TIGER_RIGHT if rng.random() < 0.5 else TIGER_LEFT
        return s


class TigerBelief:
    """P(tiger left) as two weighted particles of the tiger slot's behaviour: what the searches read of a belief
    (`theta`, `cdf()`, `ids`, core.planners.search.belief_arrays) plus the Bayes update of core.filters' protocol."""

    def __init__(self, p_left: float = 0.5) -> None:
        self.theta = np.zeros((TOY_CAPACITY, 2, P.N_THETA))
        self.theta[TIGER_CAR, 1, 0] = TIGER_RIGHT  # particle 0: tiger left, particle 1: tiger right
        self.weights = np.ones((TOY_CAPACITY, 2)) / 2
        self.weights[TIGER_CAR] = (p_left, 1.0 - p_left)
        self.ids = np.array([-1, TIGER_CAR])  # only the tiger slot is tracked

    @property
    def p_left(self) -> float:
        return float(self.weights[TIGER_CAR, 0])

    def cdf(self) -> np.ndarray:
        return np.cumsum(self.weights, axis=1)

    def update(self, obs: State, action: int, next_obs: State, rng: np.random.Generator) -> None:
        """Bayes' rule on what was heard after listening; an opened door starts a new problem (uniform again)."""
        if action != TIGER_LISTEN:
            self.weights[TIGER_CAR] = 0.5
            return
        heard = next_obs.data[P.X, TIGER_CAR]
        like = np.where(self.theta[TIGER_CAR, :, 0] == heard, TIGER_HEAR_P, 1.0 - TIGER_HEAR_P)
        w = self.weights[TIGER_CAR] * like
        self.weights[TIGER_CAR] = w / w.sum()
