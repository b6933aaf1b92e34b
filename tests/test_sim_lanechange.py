"""Lane-change timing (SPEC §1): exactly two steps, never reversing, ending on a lane centre; humans and the ego."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import kernel_step, make_state, no_entry

from core import params as P
from core.model import LaneChangeModel
from core.rng import EpisodeStreams
from core.settings import ModelSettings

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


def test_ego_lane_change_takes_two_steps_and_cannot_reverse():
    model = LaneChangeModel(SETTINGS)
    st = make_state(SETTINGS, [], ego=dict(y=1.0, v=30.0))
    mask, acc, lat = model.actions(st)
    assert mask[5] and lat[5] == 1
    st, _ = kernel_step(st, PV, ego_acc=0.0, ego_lat=1)
    assert (st.y[0], st.ydot[0]) == (1.5, YDOT)
    mask, acc, lat = model.actions(st)
    # mid-change only the accelerations differ: right and keep are gone, the brake continues the change
    assert not mask[[0, 1, 3, 4, 6, 7]].any() and mask[[2, 5, 8, 9]].all()
    assert lat[P.BRAKE] == 1
    # asking the kernel for the opposite direction does not reverse the change
    st, info = kernel_step(st, PV, ego_acc=0.0, ego_lat=-1)
    assert (st.y[0], st.ydot[0]) == (2.0, 0.0) and info[P.I_EGO_LAT] == 1.0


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
                if y0 != round(y0):  # mid-change: must land on the centre it was heading for
                    assert y1 == y0 + 0.5 * np.sign(st.ydot[i]) and nxt.ydot[i] == 0.0
                    changes += 1
                elif y1 != y0:
                    assert nxt.ydot[i] == pytest.approx(np.sign(y1 - y0) * YDOT)
            st = nxt
            if res.terminal:
                break
    assert changes > 20  # the episodes did contain lane changes
