"""Kinematics, the moving section and exits, hard brakes, reward and termination of one step (SPEC §1, §5)."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import kernel_step, make_state, no_entry, theta_with

from lanechange.core import params as P
from lanechange.core.model import LaneChangeModel
from lanechange.core.settings import ModelSettings
from lanechange.core.testing.reference import reference_step

SETTINGS = ModelSettings()
DT = SETTINGS.dt
MID = np.concatenate([np.full(SETTINGS.capacity, 0.5), np.zeros(10)])


def test_constant_acceleration_kinematics_and_the_moving_section():
    pv = no_entry(SETTINGS)
    st = make_state(SETTINGS, [dict(x=20.0, y=3.0, v=25.0)], ego=dict(y=1.0, v=30.0))
    st.meta[P.M_DIST] = 100.0
    nxt, info = kernel_step(st, pv, ego_acc=1.0, rnd=MID)
    dx_e = 30.0 * DT + 0.5 * 1.0 * DT**2
    assert nxt.x[0] == 50.0 and nxt.v[0] == pytest.approx(30.0 + DT)
    assert nxt.distance == pytest.approx(100.0 + dx_e) and nxt.time == pytest.approx(DT) and nxt.steps == 1
    a1 = (nxt.v[1] - 25.0) / DT  # the human's applied acceleration
    assert nxt.x[1] == pytest.approx(20.0 + 25.0 * DT + 0.5 * a1 * DT**2 - dx_e, abs=1e-12)


def test_speed_never_below_zero_and_braking_clipped_at_b_max():
    pv = no_entry(SETTINGS)
    st = make_state(SETTINGS, [], ego=dict(v=3.0))
    nxt, _ = kernel_step(st, pv, ego_acc=-20.0, rnd=MID)
    assert nxt.v[0] == 0.0
    assert nxt.distance == pytest.approx(3.0 * DT - 0.5 * 8.0 * DT**2)  # clipped at -b_max, x by the formula


def test_cars_leave_at_both_ends():
    pv = no_entry(SETTINGS)
    cars = [dict(x=1.0, y=2.0, v=10.0), dict(x=99.0, y=3.0, v=40.0), dict(x=70.0, y=4.0, v=30.0)]
    st = make_state(SETTINGS, cars, ego=dict(v=30.0))
    nxt, _ = kernel_step(st, pv, rnd=MID)
    assert list(nxt.present[:4]) == [True, False, False, True]


def test_hard_brakes_counted_for_cars_in_both_states_and_reward():
    settings = ModelSettings(lam=2.5)
    pv = no_entry(settings)
    # car 1 is 9 m behind a slow car: its cap forces a hard brake; the ego brakes hard too
    cars = [dict(x=30.0, y=2.0, v=30.0), dict(x=43.0, y=2.0, v=15.0, theta=theta_with(a_thr=9.0))]
    st = make_state(settings, cars, ego=dict(y=4.0, v=30.0))
    nxt, info = kernel_step(st, pv, ego_acc=-6.0, rnd=MID)
    assert info[P.I_NHARD] == 2 and info[P.I_UNSAFE] == 1.0
    assert info[P.I_REWARD] == -2.5  # once per transition, not per car
    assert info[P.I_MINV] == pytest.approx(min(nxt.v[:3]))


def test_too_slow_is_unsafe():
    pv = no_entry(SETTINGS)
    st = make_state(SETTINGS, [dict(x=80.0, y=3.0, v=12.0)], ego=dict(v=30.0))
    _, info = kernel_step(st, pv, rnd=MID)
    assert info[P.I_SLOW] == 1.0 and info[P.I_UNSAFE] == 1.0 and info[P.I_REWARD] == -1.0


def test_reaching_the_target_lane_rewards_and_terminates():
    pv = no_entry(SETTINGS)
    st = make_state(SETTINGS, [], ego=dict(y=3.5, v=30.0, ydot=SETTINGS.ydot_lc))
    nxt, info = kernel_step(st, pv, ego_lat=1, rnd=MID)
    assert nxt.y[0] == 4.0 and info[P.I_REWARD] == 1.0 and info[P.I_TERM] == P.TERM_LANE
    assert info[P.I_LANE_REACHED] == 1.0


def test_distance_is_checked_before_the_lane():
    pv = no_entry(SETTINGS)
    st = make_state(SETTINGS, [], ego=dict(y=3.5, v=30.0, ydot=SETTINGS.ydot_lc))
    st.meta[P.M_DIST] = 990.0
    _, info = kernel_step(st, pv, ego_lat=1, rnd=MID)
    assert info[P.I_TERM] == P.TERM_DISTANCE and info[P.I_REWARD] == 1.0  # reached, yet a failure
    _, meta2, ref = reference_step(st.data, st.meta, 0.0, 1, False, MID, pv)
    assert ref[P.I_TERM] == P.TERM_DISTANCE and ref[P.I_REWARD] == 1.0


def test_lane_wins_over_a_hard_brake_in_the_lambda0_studies():
    """SPEC §5: distance, lane, then brake / speed; the +1 for entering the lane and the `lane` label agree."""
    strict = no_entry(ModelSettings(terminate_unsafe=True, lam=0.0))
    st = make_state(SETTINGS, [], ego=dict(y=3.5, v=30.0, ydot=SETTINGS.ydot_lc))
    for info in (
        kernel_step(st, strict, ego_acc=-6.0, ego_lat=1, rnd=MID)[1],
        reference_step(st.data, st.meta, -6.0, 1, False, MID, strict)[2],
    ):
        assert info[P.I_NHARD] == 1 and info[P.I_TERM] == P.TERM_LANE and info[P.I_REWARD] == 1.0
    slow = make_state(SETTINGS, [dict(x=90.0, y=2.0, v=12.0)], ego=dict(y=3.5, v=30.0, ydot=SETTINGS.ydot_lc))
    for info in (
        kernel_step(slow, strict, ego_lat=1, rnd=MID)[1],
        reference_step(slow.data, slow.meta, 0.0, 1, False, MID, strict)[2],
    ):
        assert info[P.I_SLOW] == 1.0 and info[P.I_TERM] == P.TERM_LANE
    # Not reaching the lane, the hard brake ends the λ = 0 episode.
    for info in (
        kernel_step(st, strict, ego_acc=-6.0, ego_lat=0, rnd=MID)[1],
        reference_step(st.data, st.meta, -6.0, 0, False, MID, strict)[2],
    ):
        assert info[P.I_TERM] == P.TERM_BRAKE


def test_a_model_without_terminal_states_never_ends():
    """The Naive MDP's planning model (SPEC §7): no distance, lane, brake or step-cap terminal; rewards accrue."""
    pv = no_entry(ModelSettings(terminal_states=False, terminate_unsafe=True, lam=0.0))
    st = make_state(SETTINGS, [], ego=dict(y=3.5, v=30.0, ydot=SETTINGS.ydot_lc))
    st.meta[P.M_DIST] = 990.0
    st.meta[P.M_STEPS] = 99
    for info in (
        kernel_step(st, pv, ego_acc=-6.0, ego_lat=1, rnd=MID)[1],
        reference_step(st.data, st.meta, -6.0, 1, False, MID, pv)[2],
    ):
        assert info[P.I_TERM] == P.TERM_NONE and info[P.I_REWARD] == 1.0 and info[P.I_NHARD] == 1


def test_step_cap_and_optional_unsafe_terminations():
    pv = no_entry(SETTINGS)
    st = make_state(SETTINGS, [], ego=dict(v=30.0))
    st.meta[P.M_STEPS] = 99
    assert kernel_step(st, pv, rnd=MID)[1][P.I_TERM] == P.TERM_STEPS
    strict = no_entry(ModelSettings(terminate_unsafe=True))
    st = make_state(SETTINGS, [dict(x=80.0, y=3.0, v=12.0)], ego=dict(v=30.0))
    assert kernel_step(st, pv, rnd=MID)[1][P.I_TERM] == P.TERM_NONE
    assert kernel_step(st, strict, rnd=MID)[1][P.I_TERM] == P.TERM_SPEED
    st = make_state(SETTINGS, [], ego=dict(v=30.0))
    assert kernel_step(st, strict, ego_acc=-6.0, rnd=MID)[1][P.I_TERM] == P.TERM_BRAKE


def test_model_step_result_and_observation():
    model = LaneChangeModel(SETTINGS)
    st = make_state(SETTINGS, [dict(x=80.0, y=3.0, v=28.0)], ego=dict(v=30.0))
    with pytest.raises(ValueError, match="not legal"):
        model.step(st, 3, np.random.default_rng(0))  # right from lane 1 leaves the road
    res = model.step(st, 4, np.random.default_rng(0))
    assert res.terminal == "" and res.reward == 0.0 and res.hard_brakes == 0 and not res.unsafe
    obs = res.state.observation()
    assert np.isnan(obs.theta[1:]).all() and not np.isnan(obs.theta[0]).any()
    np.testing.assert_array_equal(obs.data[: P.TH0], res.state.data[: P.TH0])


def test_model_refuses_a_state_of_another_capacity():
    small = LaneChangeModel(ModelSettings(n_max=3))
    st = make_state(SETTINGS, [], ego=dict(v=30.0))
    with pytest.raises(ValueError, match="capacity"):
        small.step(st, 4, np.random.default_rng(0))
