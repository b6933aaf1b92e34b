"""The generative model behind a small interface: (state, action, rng) -> (next state, reward), SPEC §1–5."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core import params as P
from core.actions import heuristic_action, legal_actions
from core.scene import initial_state
from core.settings import ModelSettings
from core.state import State
from core.step import draw_step_randoms, step_core


@dataclass(frozen=True)
class StepResult:
    """One transition's outcome (SPEC §5)."""

    state: State
    reward: float
    terminal: str  # "" while running, else distance / lane / steps / brake / speed
    hard_brakes: int
    unsafe: bool
    min_speed: float
    entered_slot: int


class LaneChangeModel:
    """Seedable generative freeway model; the world, the planners and the filters all step through it."""

    def __init__(self, settings: ModelSettings | None = None) -> None:
        self.settings = settings or ModelSettings()
        self.pv = self.settings.vector()
        c = self.settings.capacity
        self._rnd = np.empty(P.n_rand(c))
        self._info = np.empty(P.N_INFO)
        self._work = np.empty((3, c))
        self._th = np.empty(8)
        self._mask = np.empty(P.N_ACTIONS, dtype=np.bool_)
        self._acc = np.empty(P.N_ACTIONS)
        self._lat = np.empty(P.N_ACTIONS, dtype=np.int64)

    @property
    def gamma(self) -> float:
        return self.settings.gamma

    def initial_state(self, rng: np.random.Generator) -> State:
        return initial_state(self.settings, rng)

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
        """Step with explicit random numbers (C uniforms, then 10 normals); the oracle tests use this."""
        legal_actions(state.data, self.pv, self._mask, self._acc, self._lat)
        if not 0 <= action < P.N_ACTIONS or not self._mask[action]:
            raise ValueError(f"action {action} is not legal in this state")
        nxt = out or State(np.empty_like(state.data), np.empty_like(state.meta))
        step_core(
            state.data,
            state.meta,
            float(self._acc[action]),
            int(self._lat[action]),
            False,
            rnd,
            self.pv,
            nxt.data,
            nxt.meta,
            self._info,
            self._work,
            self._th,
        )
        info = self._info
        return StepResult(
            nxt,
            float(info[P.I_REWARD]),
            P.TERMINAL_NAMES[int(info[P.I_TERM])],
            int(info[P.I_NHARD]),
            bool(info[P.I_UNSAFE]),
            float(info[P.I_MINV]),
            int(info[P.I_ENTERED]),
        )

    def step(self, state: State, action: int, rng: np.random.Generator, out: State | None = None) -> StepResult:
        """Sample the next state and reward with the generator (fixed draw count per step)."""
        draw_step_randoms(rng, self._rnd, state.capacity)
        return self.step_with(state, action, self._rnd, out)
