"""Lane-change timing (SPEC §1, §5): two steps a change, human changes never reverse or pause, the ego may."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import kernel_step, make_state, no_entry

from lanechange.core import params as P
from lanechange.core.model import LaneChangeModel
from lanechange.core.rng import EpisodeStreams
from lanechange.core.settings import ModelSettings
from lanechange.core.testing.reference import reference_heuristic, reference_legal_actions

SETTINGS = ModelSettings()
PV = no_entry(SETTINGS)
YDOT = SETTINGS.ydot_lc
MID = np.concatenate([np.full(SETTINGS.capacity, 0.5), np.zeros(10)])


def test_lane_change_rate_is_one_lane_in_two_steps():
    assert YDOT * SETTINGS.dt == 0.5
    assert ModelSettings(dt=0.5).ydot_lc * 0.5 == 0.5


def test_human_lane_change_takes_exactly_two_steps():
    st = make_state(SETTINGS, [dict(x=20.0, y=2.0, v=30.0), dict(x=38.0, y=2.0, v=22.0)], ego=dict(y=4.0))
    ys = [st.y[1]]
    for _ in range(4):
        st, _ = kernel_step(st, PV, rnd=MID)
        ys.append(float(st.y[1]))
    assert ys[:3] == [2.0, 2.5, 3.0]
    assert st.ydot[1] == 0.0 and ys[3] in (3.0, 3.5)  # a new change may start only from the centre


def test_ego_between_lanes_may_continue_pause_or_go_back():
    """SPEC §5: between lanes the ego's lateral part is its action, half a lane a step, ending on a centre."""
    model = LaneChangeModel(SETTINGS)
    st = make_state(SETTINGS, [], ego=dict(y=1.0, v=30.0))
    mask, acc, lat = model.actions(st)
    assert mask[5] and lat[5] == 1 and not mask[[0, 3, 6]].any()  # right from lane 1 leaves the road
    st, _ = kernel_step(st, PV, ego_acc=0.0, ego_lat=1)
    assert (st.y[0], st.ydot[0]) == (1.5, YDOT)
    mask, acc, lat = model.actions(st)
    # between lanes every lateral part is legal (only the leader check applies); the brake's lateral part is 0
    assert mask.all() and list(lat[:9]) == [-1, 0, 1] * 3 and lat[P.BRAKE] == 0
    paused, info = kernel_step(st, PV, ego_acc=0.0, ego_lat=0)
    assert (paused.y[0], paused.ydot[0]) == (1.5, 0.0) and info[P.I_EGO_LAT] == 0.0
    braked, _ = kernel_step(st, PV, ego_acc=float(acc[P.BRAKE]), ego_lat=int(lat[P.BRAKE]))
    assert braked.y[0] == 1.5  # braking mid-change pauses instead of completing the cut-in
    back, _ = kernel_step(paused, PV, ego_acc=0.0, ego_lat=-1)
    assert (back.y[0], back.ydot[0]) == (1.0, 0.0)  # went back, snapped onto the lane it left
    on, _ = kernel_step(paused, PV, ego_acc=0.0, ego_lat=1)
    assert (on.y[0], on.ydot[0]) == (2.0, 0.0)


def test_ego_between_lanes_keeps_the_leader_check():
    """A slow car ahead in the lane being entered prunes the accelerations it could not stop behind, any lateral."""
    model = LaneChangeModel(SETTINGS)
    st = make_state(SETTINGS, [dict(x=62.0, y=2.0, v=20.0)], ego=dict(y=1.5, v=30.0, ydot=0.0))
    mask, _, lat = model.actions(st)
    ref_mask, _, ref_lat = reference_legal_actions(st.data, PV)
    np.testing.assert_array_equal(mask, ref_mask)
    np.testing.assert_array_equal(lat, ref_lat)
    assert not mask[6:9].any() and mask[P.BRAKE]


def test_heuristic_pauses_between_lanes_when_it_cannot_continue():
    """SPEC §7: mid-change towards the target at acc 0 when legal, else lateral 0 (a pause)."""
    model = LaneChangeModel(SETTINGS)
    free = make_state(SETTINGS, [], ego=dict(y=1.5, v=30.0, ydot=0.0))
    assert model.heuristic(free) == 5 == reference_heuristic(free.data, PV)
    blocked = make_state(SETTINGS, [dict(x=58.0, y=2.0, v=18.0)], ego=dict(y=1.5, v=30.0, ydot=YDOT))
    a = model.heuristic(blocked)
    assert a == reference_heuristic(blocked.data, PV) and a in (1, 4, 7, P.BRAKE)
    _, _, lat = model.actions(blocked)
    assert lat[a] == 0


def test_heuristic_keeps_the_target_lane_at_acc_zero_when_it_may():
    """SPEC §7: in the target lane the first choice is (0, 0) (direction sign(target - y) = 0), taken whenever it
    is legal, even with a car behind (where the sweep would pick +1); when acc 0 is pruned the sweep decides."""
    from lanechange.core.actions import heuristic_pick

    model = LaneChangeModel(SETTINGS)
    free = make_state(SETTINGS, [dict(x=20.0, y=4.0, v=30.0)], ego=dict(y=4.0, v=30.0))
    assert model.heuristic(free) == P.COAST_KEEP == reference_heuristic(free.data, PV)
    assert heuristic_pick(free.data, PV) == (P.COAST_KEEP, 0.0, 0)
    blocked = make_state(SETTINGS, [dict(x=SETTINGS.ego_x + 6.0, y=4.0, v=18.0)], ego=dict(y=4.0, v=30.0))
    mask, acc, lat = model.actions(blocked)
    assert not mask[P.COAST_KEEP]
    a = model.heuristic(blocked)
    assert a == reference_heuristic(blocked.data, PV) and a in (1, P.BRAKE) and lat[a] == 0
    assert heuristic_pick(blocked.data, PV) == (a, acc[a], 0)


@pytest.mark.parametrize("rho", [0.0, 1.0])
def test_every_lane_change_in_episodes_lasts_two_steps(rho):
    """Track every car by id over heuristic episodes: half-lane positions last one step, moves are half lanes."""
    settings = ModelSettings(rho=rho)
    model = LaneChangeModel(settings)
    changes = 0
    for seed in range(12):
        streams = EpisodeStreams.from_seed(seed)
        st = model.initial_state(streams.scene)
        for _ in range(settings.max_steps):
            res = model.step(st, model.heuristic(st), streams.world)
            nxt = res.state
            for i in np.nonzero(st.present & nxt.present)[0]:
                if st.ids[i] != nxt.ids[i]:
                    continue
                y0, y1 = st.y[i], nxt.y[i]
                assert abs(y1 - y0) in (0.0, 0.5) and 1.0 <= y1 <= 4.0
                if y0 != round(y0) and i > 0:  # a human mid-change lands on the centre it was heading for
                    assert y1 == y0 + 0.5 * np.sign(st.ydot[i]) and nxt.ydot[i] == 0.0
                    changes += 1
                elif y0 != round(y0):  # the ego continues, pauses or goes back (SPEC §5)
                    assert y1 in (y0 - 0.5, y0, y0 + 0.5)
                    changes += 1
                elif y1 != y0:
                    assert nxt.ydot[i] == pytest.approx(np.sign(y1 - y0) * YDOT)
            st = nxt
            if res.terminal:
                break
    assert changes > 20  # the episodes did contain lane changes
