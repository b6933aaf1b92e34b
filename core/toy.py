"""Two small reference problems in the state-array layout, for checking the solvers against known answers.

- Chain MDP: from A, action 0 pays 0.5 and ends; action 1 pays 0 and moves to B (p = 0.7) or C (0.3); in B action 0
  pays 1.0, in C action 1 pays 0.2, and every action there ends the episode.  Q(A, 1) = 0.95 * 0.76 = 0.722 > 0.5.
- Tiger POMDP (Kaelbling et al.): the tiger is behind the left (0) or right (1) door, hidden in car 1's first
  behaviour parameter; listening (action 0) costs 1 and hears the right side with p = 0.85; opening a door
  (1 left, 2 right) pays +10 without the tiger behind it and -100 with it, and ends the episode.  The heard side is the
  observation, stored in car 1's x row (-1: nothing heard).
"""

from __future__ import annotations

import numpy as np

from core import params as P
from core.jit import kernel

CHAIN_A, CHAIN_B, CHAIN_C, CHAIN_END = 0.0, 1.0, 2.0, 3.0
TIGER_HEAR_P = 0.85


def chain_state(capacity: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The chain MDP's start state A."""
    s = np.zeros((P.NF, capacity))
    s[P.X, 0] = CHAIN_A
    s[P.PRES, 0] = 1.0
    return s, np.zeros(P.N_META)


def tiger_state(capacity: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The tiger problem's start observation (nothing heard yet); the tiger's side is drawn from the belief."""
    s = np.zeros((P.NF, capacity))
    s[P.PRES, 0] = 1.0
    s[P.PRES, 1] = 1.0
    s[P.X, 1] = -1.0
    return s, np.zeros(P.N_META)


@kernel
def chain_legal(s: np.ndarray, mask: np.ndarray) -> None:
    """Actions 0 and 1 in every state."""
    for k in range(P.N_ACTIONS):
        mask[k] = k < 2


@kernel
def tiger_legal(s: np.ndarray, mask: np.ndarray) -> None:
    """Listen, open left, open right."""
    for k in range(P.N_ACTIONS):
        mask[k] = k < 3


@kernel
def chain_step(s: np.ndarray, action: int, rng: np.random.Generator, s2: np.ndarray, info: np.ndarray) -> None:
    """One chain-MDP transition."""
    s2[:, :] = s
    st = s[P.X, 0]
    r = 0.0
    nxt = CHAIN_END
    if st == CHAIN_A:
        if action == 0:
            r = 0.5
        else:
            nxt = CHAIN_B if rng.random() < 0.7 else CHAIN_C
    elif st == CHAIN_B:
        r = 1.0 if action == 0 else 0.0
    elif st == CHAIN_C:
        r = 0.2 if action == 1 else 0.0
    s2[P.X, 0] = nxt
    info[P.I_REWARD] = r
    info[P.I_TERM] = P.TERM_LANE if nxt == CHAIN_END else P.TERM_NONE


@kernel
def tiger_step(s: np.ndarray, action: int, rng: np.random.Generator, s2: np.ndarray, info: np.ndarray) -> None:
    """One tiger transition; the heard side is written to car 1's x row."""
    s2[:, :] = s
    tiger = s[P.TH0, 1]
    if action == 0:
        correct = rng.random() < TIGER_HEAR_P
        s2[P.X, 1] = tiger if correct else 1.0 - tiger
        info[P.I_REWARD] = -1.0
        info[P.I_TERM] = P.TERM_NONE
        return
    opened = 0.0 if action == 1 else 1.0
    s2[P.X, 1] = -1.0
    info[P.I_REWARD] = -100.0 if opened == tiger else 10.0
    info[P.I_TERM] = P.TERM_LANE


@kernel
def tiger_weight(nxt: np.ndarray, obs: np.ndarray, c: int) -> float:
    """Probability of the observation in obs given the tiger's side in nxt."""
    heard = obs[P.X, 1]
    if c != 1 or heard < 0.0:
        return 1.0
    return TIGER_HEAR_P if heard == nxt[P.TH0, 1] else 1.0 - TIGER_HEAR_P
