"""Readable pure-Python reference of the world step (SPEC §1–5): the oracle the compiled kernels are tested against.

Written from the SPEC, not from the kernels: plain Python floats, one small `Car` record per present car, and one
function per SPEC rule.  It takes exactly the inputs of `core.step.step_core` (state array, meta vector, the ego's
acceleration and lateral request, the warm-up flag, the step's random vector and the settings vector) and returns
fresh `(s2, meta2, info)` arrays in the `core.params` layouts, so the two can be compared field by field.

Conventions shared with the kernels (representation, not behaviour): slot 0 is the ego; a new car takes the lowest
free slot; a car that leaves keeps its (moved) fields with the presence flag cleared; slot `i`'s noise uniform is
`rnd[i]`; `rnd[C:C+9]` are the copula normals `w, e_1..e_8` and `rnd[C+9]` the entry-speed normal.  Two cars at the
same `x` are ordered by slot (lower slot counts as ahead) so "nearest ahead" is always defined.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from lanechange.core import params as P

LEFT = 1
RIGHT = -1
KEEP = 0


@dataclass
class Car:
    """One present car: physical state q = (x, y, v, ydot) and behaviour theta (SPEC §1, §2)."""

    slot: int
    x: float
    y: float
    v: float
    ydot: float
    theta: list[float] = field(default_factory=list)

    @property
    def v0(self) -> float:
        return self.theta[P.V0]

    @property
    def t_gap(self) -> float:
        return self.theta[P.T_GAP]

    @property
    def s0(self) -> float:
        return self.theta[P.S0]

    @property
    def a(self) -> float:
        return self.theta[P.A_MAX]

    @property
    def b(self) -> float:
        return self.theta[P.B_COMF]

    @property
    def p(self) -> float:
        return self.theta[P.POLITE]

    @property
    def b_safe(self) -> float:
        return self.theta[P.B_SAFE]

    @property
    def a_thr(self) -> float:
        return self.theta[P.A_THR]


@dataclass(frozen=True)
class World:
    """The constants of SPEC §1–5 read back from the kernels' settings vector."""

    dt: float
    n_max: int
    b_max: float
    l_car: float
    ydot_lc: float
    road_length: float
    max_steps: int
    b_hard: float
    v_slow: float
    lam: float
    terminate_unsafe: bool
    terminal_states: bool
    lc_follow_acc: float
    sigma_vel: float
    sqrt_rho: float
    sqrt_1mrho: float
    entry: bool
    scene_length: float
    ego_x: float
    free_gap: float
    n_lanes: int
    target_lane: int
    theta_lo: tuple[float, ...]
    theta_hi: tuple[float, ...]

    @classmethod
    def from_vector(cls, pv: np.ndarray) -> World:
        """Decode the settings vector (layout in core.params; values of SPEC §1–5)."""
        f = [float(x) for x in pv]
        return cls(
            dt=f[P.P_DT],
            n_max=int(f[P.P_NMAX]),
            b_max=f[P.P_BMAX],
            l_car=f[P.P_LCAR],
            ydot_lc=f[P.P_YDOT_LC],
            road_length=f[P.P_L],
            max_steps=int(f[P.P_MAX_STEPS]),
            b_hard=f[P.P_BHARD],
            v_slow=f[P.P_VSLOW],
            lam=f[P.P_LAM],
            terminate_unsafe=f[P.P_TERM_UNSAFE] > 0.5,
            terminal_states=f[P.P_TERMINALS] > 0.5,
            lc_follow_acc=f[P.P_LC_FOLLOW_ACC],
            sigma_vel=f[P.P_SIGMA_VEL],
            sqrt_rho=f[P.P_SQRT_RHO],
            sqrt_1mrho=f[P.P_SQRT_1MRHO],
            entry=f[P.P_ENTRY] > 0.5,
            scene_length=f[P.P_SCENE_LEN],
            ego_x=f[P.P_EGO_X],
            free_gap=f[P.P_FREE_GAP],
            n_lanes=int(f[P.P_N_LANES]),
            target_lane=int(f[P.P_TARGET_LANE]),
            theta_lo=tuple(f[P.P_TH_LO : P.P_TH_LO + 8]),
            theta_hi=tuple(f[P.P_TH_HI : P.P_TH_HI + 8]),
        )


# ----------------------------------------------------------------------------------------------------- lanes (§2)


def at_lane_centre(y: float) -> bool:
    """y is a lane centre, an integer (SPEC §1; lane changes move in exact half lanes, a tiny tolerance suffices)."""
    return abs(y - round(y)) < 1e-9


def occupies(car: Car, lane: float) -> bool:
    """A car occupies a lane whose centre is less than one lane away: its own, or both while mid-change (SPEC §2)."""
    return abs(car.y - lane) < 1.0


def share_lane(a: Car, b: Car) -> bool:
    """SPEC §2: |y_i - y_j| < 1, or the ceiling of one's y equals the floor of the other's."""
    return abs(a.y - b.y) < 1.0 or math.ceil(a.y) == math.floor(b.y) or math.ceil(b.y) == math.floor(a.y)


def is_ahead(j: Car, i: Car) -> bool:
    """j is ahead of i (SPEC §2 neighbours; equal x: the lower slot is ahead)."""
    return j.x > i.x or (j.x == i.x and j.slot < i.slot)


def nearest_ahead(cars: list[Car], car: Car, admit: Callable[[Car], bool]) -> Car | None:
    """The nearest car ahead of `car` among the cars `admit` accepts (SPEC §2 leader)."""
    best = None
    for other in cars:
        if other is car or not admit(other) or not is_ahead(other, car):
            continue
        if best is None or is_ahead(best, other):
            best = other
    return best


def nearest_behind(cars: list[Car], car: Car, admit: Callable[[Car], bool]) -> Car | None:
    """The nearest car behind `car` among the cars `admit` accepts (SPEC §2 follower)."""
    best = None
    for other in cars:
        if other is car or not admit(other) or not is_ahead(car, other):
            continue
        if best is None or is_ahead(other, best):
            best = other
    return best


def own_leader(cars: list[Car], car: Car) -> Car | None:
    """Nearest car ahead that shares a lane with `car`: its leader for IDM (SPEC §2)."""
    return nearest_ahead(cars, car, lambda o: share_lane(o, car))


def own_follower(cars: list[Car], car: Car) -> Car | None:
    """Nearest car behind that shares a lane with `car`: MOBIL's old follower (SPEC §2)."""
    return nearest_behind(cars, car, lambda o: share_lane(o, car))


def leader_in(cars: list[Car], car: Car, lane: float) -> Car | None:
    """Nearest car ahead of `car` occupying `lane`: MOBIL's new leader (SPEC §2)."""
    return nearest_ahead(cars, car, lambda o: occupies(o, lane))


def follower_in(cars: list[Car], car: Car, lane: float) -> Car | None:
    """Nearest car behind `car` occupying `lane`: MOBIL's new follower (SPEC §2)."""
    return nearest_behind(cars, car, lambda o: occupies(o, lane))


# ------------------------------------------------------------------------------------------------------ IDM (§2)


def desired_gap(v: float, dv: float, s0: float, t_gap: float, a: float, b: float) -> float:
    """IDM desired gap s* = s0 + max(0, v T + v dv / (2 sqrt(a b))) (SPEC §2)."""
    return s0 + max(0.0, v * t_gap + v * dv / (2.0 * math.sqrt(a * b)))


def idm(v: float, v_leader: float, gap: float, v0: float, t_gap: float, s0: float, a: float, b: float) -> float:
    """acc_idm = a (1 - (v/v0)^4 - (s*/s)^2) (SPEC §2); a gap at or below 0 counts as 1e-6 m (no division by 0)."""
    s_des = desired_gap(v, v - v_leader, s0, t_gap, a, b)
    s = max(gap, 1e-6)
    return a * (1.0 - (v / v0) ** 4 - (s_des / s) ** 2)


def idm_car(world: World, car: Car, leader: Car | None) -> float:
    """IDM acceleration of `car` behind `leader`, its own parameters; no leader: s = 1000 m, dv = 0 (SPEC §2)."""
    if leader is None:
        gap, v_leader = world.free_gap, car.v
    else:
        gap, v_leader = leader.x - car.x - world.l_car, leader.v
    return idm(car.v, v_leader, gap, car.v0, car.t_gap, car.s0, car.a, car.b)


def max_safe_acc(g: float, v: float, v_lead: float, dt: float, b_max: float) -> float:
    """Largest acceleration after which the follower can still stop behind a leader braking at b_max (SPEC §2)."""
    arg = 8.0 * g * b_max + b_max**2 * dt**2 - 4.0 * b_max * dt * v + 4.0 * v_lead**2
    if arg < 0.0:
        return -b_max
    return -(b_max * dt + 2.0 * v - math.sqrt(arg)) / (2.0 * dt)


def triangular_quantile(u: float, lo: float, mode: float, hi: float) -> float:
    """The u-quantile of the triangular distribution on [lo, hi] with the given mode (SPEC §2 noise)."""
    cut = (mode - lo) / (hi - lo)
    if u < cut:
        return lo + math.sqrt(u * (hi - lo) * (mode - lo))
    return hi - math.sqrt((1.0 - u) * (hi - lo) * (hi - mode))


def human_acceleration(world: World, cars: list[Car], car: Car, u: float) -> float:
    """Mean acc = min(acc_idm, max_safe_acc), triangular noise that cannot crash, clipped at -b_max (SPEC §2)."""
    leader = own_leader(cars, car)
    if leader is None:
        gap, v_leader = world.free_gap, car.v
    else:
        gap, v_leader = leader.x - car.x - world.l_car, leader.v
    acc_idm = idm(car.v, v_leader, gap, car.v0, car.t_gap, car.s0, car.a, car.b)
    safe = max_safe_acc(gap, car.v, v_leader, world.dt, world.b_max)
    acc = min(acc_idm, safe)
    # limits acc + min(-1e-5, max(-a/2, -b_max - acc)) and acc + min(a/2, max(max_safe - acc, 1e-5)), drawn as an
    # offset from acc so that the triangle keeps its width when acc is huge (then the clip gives -b_max)
    lower = min(-1e-5, max(-car.a / 2.0, -world.b_max - acc))
    upper = min(car.a / 2.0, max(safe - acc, 1e-5))
    return max(acc + triangular_quantile(u, lower, 0.0, upper), -world.b_max)


# ---------------------------------------------------------------------------------------------------- MOBIL (§2)


def mobil_side(world: World, cars: list[Car], c: Car, d: int) -> float | None:
    """MOBIL incentive of car c for moving to side d (+1 left, -1 right); None when not allowed (SPEC §2)."""
    lane = c.y + d
    if lane < 1 or lane > world.n_lanes:
        return None  # target lane off the road
    dt, l_car = world.dt, world.l_car
    new_leader = leader_in(cars, c, lane)
    new_follower = follower_in(cars, c, lane)
    if new_leader is not None:
        gap = new_leader.x - c.x - l_car
        if gap < 0.0 or gap + (new_leader.v - c.v) * dt < 0.0:
            return None
        if max_safe_acc(gap, c.v, new_leader.v, dt, world.b_max) < -world.b_max:
            return None  # the changer could not stop behind its new leader
    a_n = a_n_new = 0.0
    if new_follower is not None:
        gap = c.x - new_follower.x - l_car
        if gap < 0.0 or gap + (c.v - new_follower.v) * dt < 0.0:
            return None
        a_n = idm_car(world, new_follower, new_leader)  # as if c were absent
        a_n_new = idm_car(world, new_follower, c)  # c cuts in front
        if a_n_new < -c.b_safe:
            return None  # the safety criterion
    a_c = idm_car(world, c, own_leader(cars, c))
    a_c_new = idm_car(world, c, new_leader)
    old_follower = own_follower(cars, c)
    a_o = a_o_new = 0.0
    if old_follower is not None:
        a_o = idm_car(world, old_follower, c)
        a_o_new = idm_car(world, old_follower, own_leader(cars, c))
    return a_c_new - a_c + c.p * (a_n_new - a_n + a_o_new - a_o)


def mobil_decision(world: World, cars: list[Car], c: Car) -> int:
    """+1 left, -1 right or 0 for a human car at a lane centre (SPEC §2 MOBIL)."""
    near = [o for o in cars if o is not c and any(occupies(o, c.y + k) for k in (-1, 0, 1))]
    if not near:
        return KEEP  # no neighbours at all
    best_d, best_incentive = KEEP, -math.inf
    for d in (LEFT, RIGHT):  # left first: ties go left
        incentive = mobil_side(world, cars, c, d)
        if incentive is not None and incentive > best_incentive:
            best_d, best_incentive = d, incentive
    if best_d != KEEP and best_incentive > c.a_thr:
        return best_d
    return KEEP


def coordinate(world: World, starters: list[Car], acc: dict[int, float], direction: dict[int, int]) -> None:
    """Cancel the rear car of each consecutive front-to-back pair of starters in conflict (SPEC §2 Coordination)."""
    order = sorted(starters, key=lambda c: (-c.x, c.slot))
    dt = world.dt
    for front, rear in zip(order, order[1:], strict=False):
        if abs(front.y - rear.y) > 2.0:
            continue
        xf = front.x + front.v * dt + acc[front.slot] * dt**2 / 2.0
        xr = rear.x + rear.v * dt + acc[rear.slot] * dt**2 / 2.0
        vf = max(front.v + acc[front.slot] * dt, 0.0)
        vr = max(rear.v + acc[rear.slot] * dt, 0.0)
        close_now = front.x - rear.x <= world.l_car
        close_after = xf - xr <= world.l_car
        no_safe_acc = max_safe_acc(xf - xr - world.l_car, vr, vf, dt, world.b_max) < -world.b_max
        if close_now or close_after or no_safe_acc:
            direction[rear.slot] = KEEP


# ---------------------------------------------------------------------------------------------- behaviour Θ (§3)


def std_normal_cdf(z: float) -> float:
    """Φ(z), the standard normal CDF (SPEC §3 copula)."""
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


def theta_from_normals(world: World, z: list[float]) -> list[float]:
    """Θ from 9 normals (w, e_1..e_8): ρ = 0 independent, ρ = 1 one aggressiveness, else the copula (SPEC §3)."""
    if world.sqrt_rho == 0.0:
        u = [std_normal_cdf(z[1 + k]) for k in range(8)]
    elif world.sqrt_1mrho == 0.0:
        u = [std_normal_cdf(z[0])] * 8
    else:
        u = [std_normal_cdf(world.sqrt_rho * z[0] + world.sqrt_1mrho * z[1 + k]) for k in range(8)]
    return [lo + uk * (hi - lo) for lo, hi, uk in zip(world.theta_lo, world.theta_hi, u, strict=True)]


# ---------------------------------------------------------------------------------------------------- entry (§4)


def entry_clearance(world: World, cars: list[Car], lane: int, back: bool, v_new: float, theta: list[float]) -> float:
    """Clearance for the new car in `lane` at the back (x = 0) or front (x = 100); inf for an empty lane (SPEC §4)."""
    in_lane = [c for c in cars if occupies(c, lane)]
    if not in_lane:
        return math.inf
    if back:
        c = min(in_lane, key=lambda o: (o.x, -o.slot))  # nearest the back
        need = desired_gap(v_new, v_new - c.v, theta[P.S0], theta[P.T_GAP], theta[P.A_MAX], theta[P.B_COMF])
        return c.x - world.l_car - need
    c = max(in_lane, key=lambda o: (o.x, -o.slot))  # nearest the front
    need = desired_gap(c.v, c.v - v_new, c.s0, c.t_gap, c.a, c.b)
    return world.scene_length - (c.x + world.l_car) - need


def new_car(world: World, cars: list[Car], ego_v: float, z: list[float], slot: int) -> Car | None:
    """The car generated this step (SPEC §4), placed in the lane with the largest positive clearance, or None."""
    theta = theta_from_normals(world, z[:9])
    v_new = max(theta[P.V0] + world.sigma_vel * z[9], 0.0)
    back = v_new > ego_v
    best_lane, best = 0, -math.inf
    for lane in range(1, world.n_lanes + 1):  # ties: the lowest lane index
        c = entry_clearance(world, cars, lane, back, v_new, theta)
        if c > best:
            best_lane, best = lane, c
    if not best > 0.0:
        return None
    return Car(slot, 0.0 if back else world.scene_length, float(best_lane), v_new, 0.0, theta)


# ------------------------------------------------------------------------------------------------ the step (§1-5)


def reference_step(
    s: np.ndarray,
    meta: np.ndarray,
    ego_acc: float,
    ego_lat: int,
    ego_idm: bool,
    rnd: np.ndarray,
    pv: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One world step (SPEC §1–5) with the inputs of core.step.step_core; returns (s2, meta2, info)."""
    world = World.from_vector(pv)
    C = s.shape[1]
    dt = world.dt
    cars = [
        Car(
            i,
            float(s[P.X, i]),
            float(s[P.Y, i]),
            float(s[P.V, i]),
            float(s[P.YD, i]),
            [float(t) for t in s[P.TH0 :, i]],
        )
        for i in range(C)
        if s[P.PRES, i] > 0.5
    ]
    ego = cars[0]
    assert ego.slot == 0, "slot 0 must hold the ego"

    # Accelerations: humans (and the ego in the warm-up) follow IDM + cap + noise; the ego otherwise its action.
    acc = {}
    for car in cars:
        if car is ego and not ego_idm:
            acc[car.slot] = max(float(ego_acc), -world.b_max)  # nothing decelerates harder than b_max
        else:
            acc[car.slot] = human_acceleration(world, cars, car, float(rnd[car.slot]))

    # Lateral decisions on the current state: the ego's is its action (between lanes too: continue, pause or go
    # back), mid-change humans continue, humans at a centre ask MOBIL.
    direction = {}
    for car in cars:
        if car is ego:
            direction[car.slot] = KEEP if ego_idm else int(ego_lat)
        elif not at_lane_centre(car.y):
            direction[car.slot] = LEFT if car.ydot > 0.0 else RIGHT
        else:
            direction[car.slot] = mobil_decision(world, cars, car)
    starters = [c for c in cars if at_lane_centre(c.y) and direction[c.slot] != KEEP]
    coordinate(world, starters, acc, direction)

    # Kinematics: constant acceleration; lateral moves at ydot_lc towards the next centre in their direction,
    # snapped on reaching it (humans never reverse; the ego's direction is its action).
    s2 = np.array(s, dtype=float, copy=True)
    moved = {}
    for car in cars:
        a = acc[car.slot]
        x_new = car.x + car.v * dt + a * dt * dt / 2.0
        v_new = max(car.v + a * dt, 0.0)
        d = direction[car.slot]
        if d == KEEP:
            y_new, ydot_new = car.y, 0.0
        else:
            ydot = d * world.ydot_lc
            next_centre = car.y + d if at_lane_centre(car.y) else (math.ceil(car.y) if d > 0 else math.floor(car.y))
            next_centre = min(max(next_centre, 1), world.n_lanes)
            y_new, ydot_new = car.y + ydot * dt, ydot
            reached = y_new >= next_centre - 1e-6 if d > 0 else y_new <= next_centre + 1e-6
            if reached:
                y_new, ydot_new = float(next_centre), 0.0
        moved[car.slot] = (x_new, y_new, v_new, ydot_new)

    # The section moves with the ego: the ego stays at ego_x, everybody else shifts by -dx_e; leavers exit.
    dx_e = moved[0][0] - ego.x
    for car in cars:
        x_new, y_new, v_new, ydot_new = moved[car.slot]
        i = car.slot
        s2[P.X, i] = world.ego_x if car is ego else x_new - dx_e
        s2[P.Y, i] = y_new
        s2[P.V, i] = v_new
        s2[P.YD, i] = ydot_new
        if car is not ego and not (0.0 <= s2[P.X, i] < world.scene_length):
            s2[P.PRES, i] = 0.0
    meta2 = np.array(meta, dtype=float, copy=True)
    meta2[P.M_DIST] = float(meta[P.M_DIST]) + dx_e
    meta2[P.M_TIME] = float(meta[P.M_TIME]) + dt
    meta2[P.M_STEPS] = float(meta[P.M_STEPS]) + 1.0

    # Hard brakes: cars present before and after whose speed fell faster than b_hard.
    stayed = [c for c in cars if s2[P.PRES, c.slot] > 0.5]
    n_hard = sum(1 for c in stayed if (s2[P.V, c.slot] - c.v) / dt < -world.b_hard)

    # Entry: one new car when fewer than N_max others remain.
    entered = -1
    if world.entry:
        remaining = [
            Car(i, float(s2[P.X, i]), float(s2[P.Y, i]), float(s2[P.V, i]), 0.0, [float(t) for t in s2[P.TH0 :, i]])
            for i in range(C)
            if s2[P.PRES, i] > 0.5
        ]
        free = [i for i in range(1, C) if s2[P.PRES, i] < 0.5]
        if len(remaining) - 1 < world.n_max and free:
            z = [float(t) for t in rnd[C : C + 10]]
            car = new_car(world, remaining, float(s2[P.V, 0]), z, free[0])
            if car is not None:
                i = car.slot
                s2[P.X, i], s2[P.Y, i], s2[P.V, i], s2[P.YD, i] = car.x, car.y, car.v, 0.0
                s2[P.PRES, i] = 1.0
                s2[P.ID, i] = meta2[P.M_NEXT_ID]
                meta2[P.M_NEXT_ID] += 1.0
                s2[P.TH0 :, i] = car.theta
                entered = i

    # Too slow, reward (SPEC §5) and termination: distance first, then lane, then the optional unsafe ends, the
    # step cap; a model without terminal states (the Naive MDP's, SPEC §7) never ends.
    min_v = min(float(s2[P.V, i]) for i in range(C) if s2[P.PRES, i] > 0.5)
    slow = min_v < world.v_slow
    unsafe = n_hard > 0 or slow
    reached = s2[P.Y, 0] == world.target_lane and s[P.Y, 0] < world.target_lane
    reward = (1.0 if reached else 0.0) - (world.lam if unsafe else 0.0)
    if not world.terminal_states:
        term = P.TERM_NONE
    elif meta2[P.M_DIST] > world.road_length:
        term = P.TERM_DISTANCE
    elif s2[P.Y, 0] == world.target_lane:
        term = P.TERM_LANE
    elif world.terminate_unsafe and n_hard > 0:
        term = P.TERM_BRAKE
    elif world.terminate_unsafe and slow:
        term = P.TERM_SPEED
    elif meta2[P.M_STEPS] >= world.max_steps:
        term = P.TERM_STEPS
    else:
        term = P.TERM_NONE
    info = np.zeros(P.N_INFO)
    info[P.I_REWARD] = reward
    info[P.I_TERM] = term
    info[P.I_NHARD] = n_hard
    info[P.I_UNSAFE] = 1.0 if unsafe else 0.0
    info[P.I_SLOW] = 1.0 if slow else 0.0
    info[P.I_MINV] = min_v
    info[P.I_LANE_REACHED] = 1.0 if reached else 0.0
    info[P.I_EGO_LAT] = direction[0]
    info[P.I_ENTERED] = entered
    return s2, meta2, info


# ------------------------------------------------------------------------------------------- ego actions (§5, §7)


def reference_legal_actions(s: np.ndarray, pv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(legal mask, acceleration, effective lateral direction) of the 10 ego actions with SPEC §5 pruning."""
    world = World.from_vector(pv)
    cars = [
        Car(i, float(s[P.X, i]), float(s[P.Y, i]), float(s[P.V, i]), float(s[P.YD, i]), [])
        for i in range(s.shape[1])
        if s[P.PRES, i] > 0.5
    ]
    ego, others = cars[0], cars[1:]
    between = not at_lane_centre(ego.y)

    def safe_in(lane: float) -> float:
        ahead = [o for o in others if occupies(o, lane) and o.x >= ego.x]
        if not ahead:
            return math.inf
        lead = min(ahead, key=lambda o: o.x)
        return max_safe_acc(lead.x - ego.x - world.l_car, ego.v, lead.v, world.dt, world.b_max)

    now_lanes = {math.floor(ego.y), math.ceil(ego.y)}
    safe_now = min(safe_in(lane) for lane in now_lanes)
    mask = np.zeros(P.N_ACTIONS, dtype=bool)
    acc = np.zeros(P.N_ACTIONS)
    lat = np.zeros(P.N_ACTIONS, dtype=np.int64)
    for idx in range(9):
        a, d = float(P.ACTION_ACC[idx]), int(P.ACTION_LAT[idx])
        acc[idx], lat[idx] = a, d
        if between or d == KEEP:  # between lanes: continue, pause or go back, only the leader check applies
            mask[idx] = a < safe_now
        else:
            entered = ego.y + d
            if not 1 <= entered <= world.n_lanes:
                continue
            if a >= min(safe_now, safe_in(entered)):
                continue
            blocked = False
            for o in others:
                if o.x < ego.x + world.l_car and (occupies(o, ego.y) or occupies(o, entered)):
                    gap = ego.x - o.x - world.l_car
                    if gap <= 0.0 or max_safe_acc(gap, o.v, ego.v, world.dt, world.b_max) < world.lc_follow_acc:
                        blocked = True
            mask[idx] = not blocked
    acc[P.BRAKE] = min(safe_now, -world.b_hard / 2.0)
    lat[P.BRAKE] = KEEP  # the paper's brake (min{a_max, -b_hard/2}, 0): between lanes it pauses
    mask[P.BRAKE] = True
    return mask, acc, lat


def reference_heuristic(s: np.ndarray, pv: np.ndarray) -> int:
    """The heuristic rollout policy of SPEC §7 on top of reference_legal_actions."""
    mask, _, _ = reference_legal_actions(s, pv)
    y, x_e = float(s[P.Y, 0]), float(s[P.X, 0])
    # (acc 0, sign(target - y)): a start at a centre, a continuation between lanes, (0, 0) in the target lane
    towards_target = 3 * 1 + (LEFT + 1) if y < pv[P.P_TARGET_LANE] else 3 * 1 + (KEEP + 1)
    if mask[towards_target]:
        return towards_target
    lanes = {math.floor(y), math.ceil(y)}
    ahead, behind = math.inf, math.inf
    for i in range(1, s.shape[1]):
        if s[P.PRES, i] < 0.5 or not any(abs(s[P.Y, i] - lane) < 1.0 for lane in lanes):
            continue
        dx = float(s[P.X, i]) - x_e
        if dx >= 0.0:
            ahead = min(ahead, dx)
        else:
            behind = min(behind, -dx)
    if ahead == math.inf and behind == math.inf:
        wanted = 0.0
    else:
        wanted = -1.0 if ahead <= behind else 1.0
    col = KEEP + 1  # lateral part 0: between lanes the ego pauses
    # "capped at max_safe_acc": the largest legal acceleration not above the wanted one, else the brake.
    for a in (1.0, 0.0, -1.0):
        idx = 3 * (int(a) + 1) + col
        if a <= wanted and mask[idx]:
            return idx
    return P.BRAKE
