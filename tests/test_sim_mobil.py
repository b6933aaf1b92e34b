"""MOBIL and the coordination rule on constructed scenes (SPEC §2), through the compiled step and the oracle."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import kernel_step, make_state, no_entry, theta_with

from lanechange.core import params as P
from lanechange.core.settings import ModelSettings
from lanechange.core.testing import reference as R

SETTINGS = ModelSettings()
PV = no_entry(SETTINGS)
YDOT = SETTINGS.ydot_lc
MID = np.concatenate([np.full(SETTINGS.capacity, 0.5), np.zeros(10)])  # noise at the mode, no entry


def lateral(st, slot):
    """(y', ydot') of `slot` after one compiled step, checked against the oracle."""
    nxt, _ = kernel_step(st, PV, rnd=MID)
    ref, _, _ = R.reference_step(st.data, st.meta, 0.0, 0, False, MID, PV)
    np.testing.assert_allclose(nxt.data, ref, atol=1e-9, rtol=0)
    return float(nxt.y[slot]), float(nxt.ydot[slot])


def incentive_left(st, slot):
    """The oracle's MOBIL incentive of `slot` for the lane to its left (None: not allowed)."""
    world = R.World.from_vector(PV)
    cars = [
        R.Car(i, *(float(st.data[r, i]) for r in (P.X, P.Y, P.V, P.YD)), list(st.data[P.TH0 :, i]))
        for i in np.nonzero(st.present)[0]
    ]
    return R.mobil_side(world, cars, next(c for c in cars if c.slot == slot), +1)


def idm(v, v_lead, gap, th):
    """IDM written out once more for the hand computation below."""
    ss = th[P.S0] + max(0.0, v * th[P.T_GAP] + v * (v - v_lead) / (2 * np.sqrt(th[P.A_MAX] * th[P.B_COMF])))
    return th[P.A_MAX] * (1 - (v / th[P.V0]) ** 4 - (ss / gap) ** 2)


def polite_scene(p=0.5, b_safe=3.0, a_thr=0.1, follower_x=4.0):
    """Car 1 in lane 2 behind a leader 50 m ahead; lane 3 free but for a follower; lane 1 blocked alongside."""
    cars = [
        dict(x=40.0, y=2.0, v=30.0, theta=theta_with(p=p, b_safe=b_safe, a_thr=a_thr)),
        dict(x=94.0, y=2.0, v=30.0, theta=theta_with(a_thr=9.0)),
        dict(x=follower_x, y=3.0, v=30.0, theta=theta_with(a_thr=9.0)),
        dict(x=41.0, y=1.0, v=30.0, theta=theta_with(a_thr=9.0)),
    ]
    return make_state(SETTINGS, cars, ego=dict(y=4.0))


def test_incentive_matches_hand_computation():
    th = theta_with(p=0.5, b_safe=3.0)
    a_c = idm(30.0, 30.0, 94.0 - 40.0 - 4.0, th)  # behind its leader now
    a_c_new = idm(30.0, 30.0, 1000.0, th)  # lane 3 is free ahead
    a_n = idm(30.0, 30.0, 1000.0, th)  # the follower in lane 3, free road now
    a_n_new = idm(30.0, 30.0, 40.0 - 4.0 - 4.0, th)  # the follower behind the changer
    expected = a_c_new - a_c + 0.5 * (a_n_new - a_n)  # no old follower
    assert incentive_left(polite_scene(p=0.5), 1) == pytest.approx(expected, abs=1e-12)


def test_incentive_met_and_not_met_at_the_threshold():
    inc = incentive_left(polite_scene(p=0.0), 1)
    assert inc > 1.0
    assert lateral(polite_scene(p=0.0, a_thr=inc - 0.01), 1) == (2.5, YDOT)
    assert lateral(polite_scene(p=0.0, a_thr=inc + 0.01), 1) == (2.0, 0.0)


def test_slow_leader_makes_a_car_change_towards_the_free_lane():
    st = make_state(SETTINGS, [dict(x=20.0, y=2.0, v=30.0), dict(x=38.0, y=2.0, v=22.0)], ego=dict(y=4.0))
    assert lateral(st, 1) == (2.5, YDOT)  # left and right are both free: ties go left


def test_politeness_changes_the_decision():
    assert lateral(polite_scene(p=0.0), 1) == (2.5, YDOT)
    assert lateral(polite_scene(p=1.0), 1) == (2.0, 0.0)


def test_b_safe_vetoes_the_change():
    assert lateral(polite_scene(p=0.0, b_safe=3.0), 1) == (2.5, YDOT)
    # the follower would have to brake at about 2.9 m/s²: beyond b_safe = 1, so no change however selfish
    assert lateral(polite_scene(p=0.0, b_safe=1.0), 1) == (2.0, 0.0)
    assert incentive_left(polite_scene(p=0.0, b_safe=1.0), 1) is None


def test_gap_below_zero_after_one_step_is_unsafe():
    # the follower 8 m closer closes the gap at once: not allowed even with b_safe huge
    assert incentive_left(polite_scene(p=0.0, b_safe=100.0, follower_x=33.0), 1) is None
    assert lateral(polite_scene(p=0.0, b_safe=100.0, follower_x=33.0), 1) == (2.0, 0.0)


@pytest.mark.parametrize("lane", [1.0, 4.0])
def test_no_lane_change_off_the_road(lane):
    """A slow leader in an edge lane, the only other lane blocked alongside: the car stays, never leaves [1, 4]."""
    inner = 2.0 if lane == 1.0 else 3.0
    ego_lane = 4.0 if lane == 1.0 else 1.0
    cars = [
        dict(x=20.0, y=lane, v=30.0, theta=theta_with(a_thr=0.0, p=0.0)),
        dict(x=36.0, y=lane, v=20.0, theta=theta_with(a_thr=9.0)),
        dict(x=21.0, y=inner, v=30.0, theta=theta_with(a_thr=9.0)),
    ]
    st = make_state(SETTINGS, cars, ego=dict(y=ego_lane))
    assert lateral(st, 1) == (lane, 0.0)


@pytest.mark.parametrize(("y", "ydot", "y_end"), [(2.5, YDOT, 3.0), (2.5, -YDOT, 2.0)])
def test_car_mid_change_continues(y, ydot, y_end):
    """Mid-change the car finishes its change whatever MOBIL would now say (a slow car sits in the target lane)."""
    target_blocker = dict(x=30.0, y=y_end, v=10.0, theta=theta_with(a_thr=9.0))
    st = make_state(
        SETTINGS, [dict(x=20.0, y=y, v=30.0, ydot=ydot), target_blocker], ego=dict(y=4.0 if y_end < 4 else 1.0)
    )
    assert lateral(st, 1) == (y_end, 0.0)


def coordination_scene(with_front=True):
    """Car 1 (lane 1, x = 20) and car 3 (lane 3, x = 22) both want lane 2 behind their slow leaders."""
    cars = [dict(x=20.0, y=1.0, v=30.0), dict(x=36.0, y=1.0, v=22.0, theta=theta_with(a_thr=9.0))]
    if with_front:
        cars += [dict(x=22.0, y=3.0, v=30.0), dict(x=38.0, y=3.0, v=22.0, theta=theta_with(a_thr=9.0))]
    return make_state(SETTINGS, cars, ego=dict(y=4.0))


def test_coordination_cancels_the_rear_of_two_cars_entering_the_same_lane():
    assert lateral(coordination_scene(with_front=False), 1) == (1.5, YDOT)  # alone it changes
    st = coordination_scene()
    assert lateral(st, 3) == (2.5, -YDOT)  # the front car changes
    assert lateral(st, 1) == (1.0, 0.0)  # the rear one yields this step


def test_coordination_applies_to_the_ego():
    """The ego, 2 m behind a car starting into the lane it requests, keeps its lane and its acceleration."""
    cars = [
        dict(x=52.0, y=3.0, v=30.0),
        dict(x=68.0, y=3.0, v=22.0, theta=theta_with(a_thr=9.0)),
        dict(x=53.0, y=4.0, v=30.0, theta=theta_with(a_thr=9.0)),  # blocks lane 4, so car 1 goes right
    ]
    st = make_state(SETTINGS, cars, ego=dict(y=1.0, v=30.0))
    nxt, info = kernel_step(st, PV, ego_acc=1.0, ego_lat=1, rnd=MID)
    assert nxt.y[1] == 2.5
    assert nxt.y[0] == 1.0 and info[P.I_EGO_LAT] == 0.0
    assert nxt.v[0] == pytest.approx(30.0 + 1.0 * SETTINGS.dt)
    ref, _, rinfo = R.reference_step(st.data, st.meta, 1.0, 1, False, MID, PV)
    np.testing.assert_allclose(nxt.data, ref, atol=1e-9, rtol=0)
    assert rinfo[P.I_EGO_LAT] == 0.0
    alone = make_state(SETTINGS, cars[1:], ego=dict(y=1.0, v=30.0))
    nxt, info = kernel_step(alone, PV, ego_acc=1.0, ego_lat=1, rnd=MID)
    assert nxt.y[0] == 1.5 and info[P.I_EGO_LAT] == 1.0
