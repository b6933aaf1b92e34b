"""Behaviour-parameter table of SPEC §2 and the state / settings-vector layouts shared by all kernels."""

from __future__ import annotations

import numpy as np

from lanechange.core.jit import kernel

# Behaviour parameter indices (SPEC §2 table order).
V0, T_GAP, S0, A_MAX, B_COMF, POLITE, B_SAFE, A_THR = range(8)
N_THETA = 8
THETA_NAMES = ("v0", "T", "s0", "a", "b", "p", "b_safe", "a_thr")

TIMID = np.array([27.67, 2.0, 4.0, 0.8, 1.0, 1.0, 1.0, 0.2])
NORMAL_MID = np.array([33.3, 1.5, 2.0, 1.4, 2.0, 0.5, 2.0, 0.1])
AGGRESSIVE = np.array([38.93, 1.0, 0.0, 2.0, 3.0, 0.0, 3.0, 0.0])
# The "normal" driver of SPEC §3: the middle column with v0 = 120 km/h.
NORMAL = NORMAL_MID.copy()
NORMAL[V0] = 120.0 / 3.6
# The original code's normal driver (`agents_behavior` in Multilane.jl's src/test_sets.jl): SPEC §3's normal driver
# with politeness 0.6; the Assume-normal planner's single behaviour (SPEC §7).
ASSUMED_NORMAL = NORMAL.copy()
ASSUMED_NORMAL[POLITE] = 0.6
# Lower truncation bounds under domain expansion (SPEC §3).
LOWER_BOUND = np.array([0.01, 0.0, 0.0, 0.01, 0.01, 0.0, 0.01, 0.0])

# State layout: one float64 array of shape (NF, C); row k is one field over all C = N_max + 1 slots.
# Slot 0 is the ego.  Rows TH0..TH0+7 hold the behaviour matrix (transposed).
X, Y, V, YD, PRES, ID = range(6)
TH0 = 6
NF = TH0 + N_THETA
# Meta vector: travelled distance, time, step count, next id to hand out.
M_DIST, M_TIME, M_STEPS, M_NEXT_ID = range(4)
N_META = 4

# Settings vector P (float64) read by the kernels; built by ModelSettings.vector().
(
    P_DT,
    P_NMAX,
    P_BMAX,
    P_LCAR,
    P_YDOT_LC,
    P_L,
    P_MAX_STEPS,
    P_BHARD,
    P_VSLOW,
    P_LAM,
    P_TERM_UNSAFE,
    P_SIGMA_VEL,
    P_SQRT_RHO,
    P_SQRT_1MRHO,
    P_ENTRY,
    P_LC_FOLLOW_ACC,
    P_GAMMA,
    P_SCENE_LEN,
    P_EGO_X,
    P_FREE_GAP,
    P_TARGET_LANE,
    P_N_LANES,
    P_GAMMA_LANE,
    P_GATE_X,
    P_TERMINALS,
) = range(25)
# Then three blocks of N_THETA values each, one entry per behaviour parameter.
P_TH_LO = P_TERMINALS + 1  # the timid end of each parameter's range
P_TH_HI = P_TH_LO + N_THETA  # the aggressive end
P_TH_NORMAL = P_TH_HI + N_THETA  # the normal driver
N_P = P_TH_NORMAL + N_THETA

# Ego actions (SPEC §5): index N_LAT*i + j with acc in {-1, 0, 1}[i] and lateral in {-1, 0, +1}[j]; 9 is the brake.
N_ACTIONS = 10
N_LAT = 3  # lateral choices per acceleration: right, keep, left
LAT_KEEP = 1  # j of "keep the lane"
BRAKE = 9
COAST_LEFT = N_LAT * 1 + 2  # acceleration 0, move left (towards the target lane): the heuristic's lane change
COAST_KEEP = N_LAT * 1 + LAT_KEEP  # acceleration 0, keep the lane: the heuristic's first choice in the target lane
ACTION_ACC = np.array([-1.0, -1.0, -1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, np.nan])
ACTION_LAT = np.array([-1, 0, 1, -1, 0, 1, -1, 0, 1, 0], dtype=np.int64)
ACTION_NAMES = tuple(
    [
        f"acc{int(a):+d}/{['right', 'keep', 'left'][j + LAT_KEEP]}"
        for a, j in zip(ACTION_ACC[:BRAKE], ACTION_LAT[:BRAKE], strict=True)
    ]
    + ["brake"]
)
N_ACC = BRAKE // N_LAT  # acceleration choices: -1, 0, +1
ORIGINAL_ACTION_ORDER = np.array([N_LAT * i + j for j in range(N_LAT) for i in range(N_ACC)] + [BRAKE], dtype=np.int64)
"""Our action indices in the original's order (Multilane.jl ``NoCrashActionSpace``: ``Iterators.product(accels,
lane_changes)`` varies the acceleration fastest within each lateral group right, keep, left; the brake last):
acc-1/right, acc+0/right, acc+1/right, acc-1/keep, ..., acc+1/left, brake."""
ORIGINAL_RANK = np.argsort(ORIGINAL_ACTION_ORDER)
"""ORIGINAL_RANK[k]: the position of our action k in the original's order (the search's tie-break, SPEC §7)."""

# Terminal codes (SPEC §5).
TERM_NONE, TERM_DISTANCE, TERM_LANE, TERM_STEPS, TERM_BRAKE, TERM_SPEED = range(6)
TERMINAL_NAMES = ("", "distance", "lane", "steps", "brake", "speed")

# Step info vector written by the step kernel.
I_REWARD, I_TERM, I_NHARD, I_UNSAFE, I_SLOW, I_MINV, I_LANE_REACHED, I_EGO_LAT, I_ENTERED = range(9)
N_INFO = 9


# Layout of the standard normals one step draws after its C noise uniforms (the entering car, SPEC §3 and §4).
Z_COMMON = 0
"""The Gaussian copula's common normal w."""
Z_THETA = 1
"""Z_THETA + k: the copula's own normal e_k of behaviour parameter k (N_THETA of them)."""
Z_SPEED = Z_THETA + N_THETA
"""The entering car's speed noise (sigma_vel times it is added to its v0, SPEC §4)."""
N_STEP_NORMALS = Z_SPEED + 1
"""Standard normals one step draws after its C noise uniforms: 9 copula normals and one entry-speed normal."""


@kernel
def n_rand(capacity: int) -> int:
    """Random numbers one step consumes: one noise uniform per slot, 9 copula normals and one speed normal."""
    return capacity + N_STEP_NORMALS
