"""Model settings with the SPEC's defaults; every [T] value of SPEC §1–5 is a named field."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from lanechange.core import params as P

LC_FOLLOW_FACTOR = 1.5
"""SPEC §5: a lane-change start must leave each follower able to stop at 1.5 x the largest IDM a of Θ."""


@dataclass(frozen=True)
class ModelSettings:
    """The freeway world (SPEC §1–5) and the behaviour distribution Θ (SPEC §3)."""

    dt: float = 0.75
    n_max: int = 10
    b_max: float = 8.0
    l_car: float = 4.0
    road_length: float = 1000.0  # L
    max_steps: int = 100
    b_hard: float = 4.0
    v_slow: float = 15.0
    lam: float = 1.0
    terminate_unsafe: bool = False
    sigma_vel: float = 0.5
    rho: float = 0.0
    expansion: float = 1.0
    gamma: float = 0.95
    scene_length: float = 100.0
    ego_x: float = 50.0
    free_gap: float = 1000.0
    n_lanes: int = 4
    target_lane: int = 4
    gamma_lane: float = 0.05  # filter likelihood factor for a wrong lane (SPEC §6)
    gate_x: float = 20.0  # filter likelihood gate on x (SPEC §6)
    warmup_steps: int = 200
    ego_start_speed: float = 31.0
    # 1.5 x the largest IDM a of the nominal Θ (3.0): the follower a lane-change start must leave able to stop
    # (SPEC §5).  The ego's action space is part of the world, so it does not follow the expansion factor (world and
    # planner would prune differently); only Assume normal's single-driver model uses 1.5 x 1.4 = 2.1 (SPEC §7).
    lc_follow_acc: float = LC_FOLLOW_FACTOR * float(P.AGGRESSIVE[P.A_MAX])
    # False: a planning model that never terminates, tree and rollouts running to the depth limit (the original's
    # OutcomeMDP, which the Naive MDP plans with, SPEC §7).  The world always has terminal states.
    terminal_states: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.rho <= 1.0:
            raise ValueError(f"rho must be in [0, 1], got {self.rho}")
        if not self.expansion > 0.0:
            raise ValueError(f"expansion must be > 0, got {self.expansion}")
        if self.n_max < 1:
            raise ValueError(f"n_max must be >= 1, got {self.n_max}")

    @property
    def capacity(self) -> int:
        """Slots in a state: the ego plus N_max others."""
        return self.n_max + 1

    @property
    def ydot_lc(self) -> float:
        """Lane-change rate: one lane in exactly two steps (SPEC §1)."""
        return 1.0 / (2.0 * self.dt)

    def with_(self, **changes: object) -> ModelSettings:
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)

    def theta_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Timid and aggressive ends of each parameter's range after expansion and truncation (SPEC §3)."""
        f = self.expansion
        lo = np.maximum(P.NORMAL_MID + f * (P.TIMID - P.NORMAL_MID), P.LOWER_BOUND)
        hi = np.maximum(P.NORMAL_MID + f * (P.AGGRESSIVE - P.NORMAL_MID), P.LOWER_BOUND)
        return lo, hi

    def vector(self) -> np.ndarray:
        """The flat float64 settings vector the compiled kernels read (layout in core.params)."""
        v = np.zeros(P.N_P)
        lo, hi = self.theta_bounds()
        v[P.P_DT] = self.dt
        v[P.P_NMAX] = self.n_max
        v[P.P_BMAX] = self.b_max
        v[P.P_LCAR] = self.l_car
        v[P.P_YDOT_LC] = self.ydot_lc
        v[P.P_L] = self.road_length
        v[P.P_MAX_STEPS] = self.max_steps
        v[P.P_BHARD] = self.b_hard
        v[P.P_VSLOW] = self.v_slow
        v[P.P_LAM] = self.lam
        v[P.P_TERM_UNSAFE] = 1.0 if self.terminate_unsafe else 0.0
        v[P.P_SIGMA_VEL] = self.sigma_vel
        v[P.P_SQRT_RHO] = np.sqrt(self.rho)
        v[P.P_SQRT_1MRHO] = np.sqrt(1.0 - self.rho)
        v[P.P_ENTRY] = 1.0
        v[P.P_LC_FOLLOW_ACC] = self.lc_follow_acc
        v[P.P_TERMINALS] = 1.0 if self.terminal_states else 0.0
        v[P.P_GAMMA] = self.gamma
        v[P.P_SCENE_LEN] = self.scene_length
        v[P.P_EGO_X] = self.ego_x
        v[P.P_FREE_GAP] = self.free_gap
        v[P.P_TARGET_LANE] = self.target_lane
        v[P.P_N_LANES] = self.n_lanes
        v[P.P_GAMMA_LANE] = self.gamma_lane
        v[P.P_GATE_X] = self.gate_x
        v[P.P_TH_LO : P.P_TH_LO + P.N_THETA] = lo
        v[P.P_TH_HI : P.P_TH_HI + P.N_THETA] = hi
        v[P.P_TH_NORMAL : P.P_TH_NORMAL + P.N_THETA] = P.NORMAL
        return v
