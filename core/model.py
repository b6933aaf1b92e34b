"""The generative model behind a small interface: (state, action, rng) -> (next state, reward), SPEC §1–5."""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np

from lanechange.core import params as P
from lanechange.core.actions import heuristic_action, legal_actions
from lanechange.core.jit import kernel
from lanechange.core.scene import initial_state
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State
from lanechange.core.step import N_WORK, call_step_core


class FreewayModel(NamedTuple):
    """The freeway world as the compiled searches see it: its type picks the freeway's implementations of the
    searches' model interface (core.planners.models), its field the planning variant."""

    redraw: bool  # every car's behaviour redrawn from Θ before each step: the Naive MDP's model (OutcomeMDP)


class StepResult(NamedTuple):
    """One transition's outcome (SPEC §5); an immutable record (a NamedTuple: cheap to create per step)."""

    state: State
    reward: float
    terminal: str  # "" while running, else distance / lane / steps / brake / speed
    hard_brakes: int
    unsafe: bool
    min_speed: float
    entered_slot: int


TERMINAL_NAMES = P.TERMINAL_NAMES


class Model(Protocol):
    """What the planners use of a generative model (POMDPs.jl's `gen` / `actions`): LaneChangeModel, and the toy
    problems of core.testing.toy the tests solve through the same `make_planner`."""

    settings: ModelSettings  # the planners' settings vector (discount, Θ bounds) comes from these
    pv: np.ndarray

    @property
    def gamma(self) -> float: ...

    def initial_state(self, rng: np.random.Generator) -> State: ...

    def actions(self, state: State) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def heuristic(self, state: State) -> int: ...

    def step(self, state: State, action: int, rng: np.random.Generator) -> StepResult: ...

    def search_model(self, redraw: bool = False) -> NamedTuple:
        """The value the compiled searches plan in: its NamedTuple type picks the model's compiled interface
        (core.planners.models)."""
        ...


class LaneChangeModel:
    """Seedable generative freeway model; the world, the planners and the filters all step through it."""

    def __init__(self, settings: ModelSettings | None = None) -> None:
        self.settings = settings or ModelSettings()
        self.pv = self.settings.vector()
        c = self.settings.capacity
        self._rnd = np.empty(P.n_rand(c))
        self._bind_random_views()
        self._info = np.empty(P.N_INFO)
        self._scratch = np.empty((N_WORK + 1, max(c, P.N_THETA)))  # step_core's work rows and its theta scratch

    def _bind_random_views(self) -> None:
        """Point the views the numpy draws fill (same stream as core.step.draw_step_randoms) into `_rnd`."""
        c = self.settings.capacity
        self._rnd_u = self._rnd[:c]
        self._rnd_z = self._rnd[c:]

    def __getstate__(self) -> dict[str, Any]:
        """What a pickle or ``copy.deepcopy`` keeps: everything but the views into `_rnd`, which a copy would turn
        into detached arrays, so the copy's steps read stale randoms (issue 18 item 3); __setstate__ re-binds them."""
        state = self.__dict__.copy()
        del state["_rnd_u"], state["_rnd_z"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore a pickled or copied model, its random views bound into its own `_rnd` again."""
        self.__dict__.update(state)
        self._bind_random_views()

    @property
    def gamma(self) -> float:
        return self.settings.gamma

    def initial_state(self, rng: np.random.Generator) -> State:
        return initial_state(self.settings, rng)

    def search_model(self, redraw: bool = False) -> FreewayModel:
        """The value the compiled searches plan in; `redraw`: the Naive MDP's behaviour redraw before each step."""
        return FreewayModel(bool(redraw))

    def actions(self, state: State) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(legal mask, acceleration, effective lateral direction) of the ten actions."""
        mask = np.empty(P.N_ACTIONS, dtype=np.bool_)
        acc = np.empty(P.N_ACTIONS)
        lat = np.empty(P.N_ACTIONS, dtype=np.int64)
        legal_actions(state.data, self.pv, mask, acc, lat)
        return mask, acc, lat

    def heuristic(self, state: State) -> int:
        return int(heuristic_action(state.data, self.pv))

    def step_with(self, state: State, action: int, rnd: np.ndarray, out: State | None = None) -> StepResult:
        """Step with explicit random numbers (C uniforms, then 10 normals, SPEC §1–5); the oracle tests use this."""
        data = state.data
        nxt = out or State(np.empty(data.shape), np.empty(P.N_META))
        legal, reward, term, n_hard, unsafe, min_v, entered = _transition(
            data, state.meta, int(action), rnd, self.pv, nxt.data, nxt.meta, self._info, self._scratch
        )
        if not legal:
            self._refuse(state, action, rnd)
        return StepResult(nxt, reward, TERMINAL_NAMES[term], n_hard, unsafe, min_v, entered)

    def step(self, state: State, action: int, rng: np.random.Generator, out: State | None = None) -> StepResult:
        """Sample the next state and reward with the generator (fixed draw count per step, SPEC §1–5).

        The draws are numpy's `rng.random(C)` then `rng.standard_normal(10)`: the same stream as the compiled
        core.step.draw_step_randoms, without the cost of handing a Generator to numba.  (step_with written out
        once more: this is the per-step path of every episode.)
        """
        rng.random(out=self._rnd_u)
        rng.standard_normal(out=self._rnd_z)
        data = state.data
        nxt = out or State(np.empty(data.shape), np.empty(P.N_META))
        legal, reward, term, n_hard, unsafe, min_v, entered = _transition(
            data, state.meta, int(action), self._rnd, self.pv, nxt.data, nxt.meta, self._info, self._scratch
        )
        if not legal:
            self._refuse(state, action, self._rnd)
        return StepResult(nxt, reward, TERMINAL_NAMES[term], n_hard, unsafe, min_v, entered)

    def _refuse(self, state: State, action: int, rnd: np.ndarray) -> None:
        """Raise the reason why _transition refused the step."""
        if rnd.shape != (P.n_rand(state.capacity),) or state.capacity != self.settings.capacity:
            raise ValueError(f"state capacity {state.capacity} does not match the model's {self.settings.capacity}")
        raise ValueError(f"action {action} is not legal in this state")


@kernel
def _transition(
    s: np.ndarray,
    meta: np.ndarray,
    action: int,
    rnd: np.ndarray,
    pv: np.ndarray,
    s2: np.ndarray,
    meta2: np.ndarray,
    info: np.ndarray,
    scratch: np.ndarray,
) -> tuple[bool, float, int, int, bool, float, int]:
    """Check that `action` is legal (SPEC §5 pruning) and step with it.

    Returns (legal, reward, terminal code, hard brakes, unsafe, min speed, entered slot); nothing is written when
    the action is not legal (or the random vector / scratch do not fit the state).
    """
    C = s.shape[1]
    if action < 0 or action >= P.N_ACTIONS or rnd.shape[0] != P.n_rand(C) or scratch.shape[1] < C:
        return False, 0.0, 0, 0, False, 0.0, -1
    mask = np.empty(P.N_ACTIONS, dtype=np.bool_)
    acc = np.empty(P.N_ACTIONS)
    lat = np.empty(P.N_ACTIONS, dtype=np.int64)
    legal_actions(s, pv, mask, acc, lat)
    if not mask[action]:
        return False, 0.0, 0, 0, False, 0.0, -1
    # step_core's work rows as a C-contiguous (N_WORK, C) array, the layout every other caller passes: one compiled
    # world step, not a second one for a strided slice (issue 20 item 2).  Only a capacity below N_THETA copies.
    work = scratch[:N_WORK] if scratch.shape[1] == C else np.ascontiguousarray(scratch[:N_WORK, :C])
    call_step_core(
        s, meta, acc[action], lat[action], False, rnd, pv, s2, meta2, info, work, scratch[N_WORK, : P.N_THETA]
    )
    return (
        True,
        info[P.I_REWARD],
        int(info[P.I_TERM]),
        int(info[P.I_NHARD]),
        info[P.I_UNSAFE] > 0.5,
        info[P.I_MINV],
        int(info[P.I_ENTERED]),
    )
