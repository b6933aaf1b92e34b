"""The scene description shared by the viser view, the rerun recordings and the browser canvas."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lanechange.core import params as P
from lanechange.core.episode import Episode, EpisodeConfig
from lanechange.core.planners.tree import KIND_ACTION, KIND_STATE
from lanechange.server.views.scene import (
    EGO_COLOR,
    EGO_TREE_COLOR,
    LANE_WIDTH,
    SEG_ROLLOUT_EGO,
    SEG_ROLLOUT_OTHER,
    SEG_TREE_EGO,
    SEG_TREE_OTHER,
    agg_colors,
    build_scene,
    final_scene,
    step_with_scene,
    tree_root_speed,
    value_colors,
)

ITER = 50


@pytest.fixture(scope="module")
def stepped():
    """A POMCPOW episode (tree, rollouts, belief) after two steps, with the scene of the second."""
    ep = Episode(EpisodeConfig(planner="pomcpow", seed=3, iterations=ITER, collect_tree=True, collect_rollouts=True))
    step_with_scene(ep)
    pre = ep.state.copy()
    rec, scene = step_with_scene(ep)
    return ep, pre, rec, scene


def test_cars_colours_and_geometry(stepped):
    ep, pre, _, scene = stepped
    present = np.nonzero(pre.present)[0]
    assert list(scene.car_slot) == list(present)
    assert scene.car_label[0] == "ego"
    assert tuple(scene.car_color[0]) == tuple(EGO_COLOR)
    np.testing.assert_allclose(scene.car_center[:, 0], pre.x[present])
    np.testing.assert_allclose(scene.car_center[:, 1], (pre.y[present] - 1) * LANE_WIDTH)
    # Blue (timid) to red (aggressive).
    lo, hi = agg_colors(np.array([0.0, 1.0]))
    assert lo[2] > lo[0] and hi[0] > hi[2]
    assert tuple(agg_colors(np.array([np.nan]))[0]) == (150, 150, 150)
    r, g = value_colors(np.array([0.0, 1.0]))
    assert r[0] > r[1] and g[1] > g[0]
    # The road: two edges and dashed lines on the three lane boundaries.
    assert scene.road_edges.shape == (2, 2, 2)
    assert set(np.round(scene.lane_dashes[:, 0, 1], 6)) == {2.0, 6.0, 10.0}


def test_tree_segments_in_the_ego_speed_frame(stepped):
    ep, pre, _, scene = stepped
    tree = ep.last_decision.tree
    assert scene.n_nodes == len(tree["kind"])
    assert len(scene.seg_points) > 0
    kinds = set(scene.seg_kind.tolist())
    assert {SEG_TREE_EGO, SEG_TREE_OTHER, SEG_ROLLOUT_EGO, SEG_ROLLOUT_OTHER} <= kinds
    # Ego lines are white; the root speed is recovered exactly from the tree.
    ego = np.isin(scene.seg_kind, (SEG_TREE_EGO, SEG_ROLLOUT_EGO))
    assert (scene.seg_color[ego] == EGO_TREE_COLOR).all()
    v_e = tree_root_speed(tree)
    assert v_e == pytest.approx(pre.v[0], abs=1e-9)
    # Every ego tree edge ends at x + (dist - dist_root) - v_e (time - time_root) of some state node.
    s = np.nonzero((tree["kind"] == KIND_STATE) & (tree["parent"] >= 0))[0]
    xf = tree["x"][s, 0] + (tree["dist"][s] - tree["dist"][0]) - v_e * (tree["time"][s] - tree["time"][0])
    ends = scene.seg_points[scene.seg_kind == SEG_TREE_EGO][:, 1, 0]
    assert len(ends) == len(s)
    np.testing.assert_allclose(np.sort(ends), np.sort(xf), atol=1e-9)
    # Root segments start at the cars of the state the decision was made in.
    starts = scene.seg_points[scene.seg_kind == SEG_TREE_EGO][:, 0]
    assert np.isclose(starts[:, 0], pre.x[0]).any()
    assert not scene.tree_from_previous


def test_value_circles_at_visited_action_nodes(stepped):
    ep, _, _, scene = stepped
    tree = ep.last_decision.tree
    visited = np.nonzero((tree["kind"] == KIND_ACTION) & (tree["visits"] > 0))[0]
    assert len(scene.value_points) == len(visited)
    assert set(scene.value_action.tolist()) <= set(range(P.N_ACTIONS))
    assert np.isfinite(scene.value_points).all()
    # The best value is the greenest.
    best = int(np.argmax(scene.value))
    assert scene.value_color[best][1] == scene.value_color[:, 1].max()


def test_particles_per_car_with_true_value(stepped):
    ep, pre, _, scene = stepped
    ps = scene.particles
    others = pre.others()
    assert len(ps.car_slot) == len(others) > 0
    assert set(ps.slot.tolist()) == set(ps.car_slot.tolist())
    assert ((ps.agg >= 0) & (ps.agg <= 1)).all()
    assert scene.part_points3.shape == (len(ps), 3)
    assert scene.true_points3.shape == (len(others), 3)
    # Columns stand above their cars.
    for c, (x, y, _) in zip(ps.car_slot, scene.true_points3, strict=True):
        assert x == pytest.approx(pre.x[c]) and y == pytest.approx((pre.y[c] - 1) * LANE_WIDTH)


def test_scene_after_the_step_marks_where_the_tree_was_planned(stepped):
    ep, pre, _, _ = stepped
    after = build_scene(ep.state, ep.last_decision, ep.belief, ep.world.settings)
    assert after.tree_from_previous
    np.testing.assert_allclose(after.ghost_center[0], [pre.x[0], (pre.y[0] - 1) * LANE_WIDTH])
    # The tree is still drawn from the root speed, not the current one.
    again = build_scene(pre, ep.last_decision, None, ep.world.settings)
    np.testing.assert_allclose(after.seg_points, again.seg_points)


def test_segment_cap_and_json():
    ep = Episode(EpisodeConfig(planner="omniscient", seed=1, iterations=ITER, collect_tree=True, collect_rollouts=True))
    _, full = step_with_scene(ep, max_segments=10**9)
    ep2 = Episode(
        EpisodeConfig(planner="omniscient", seed=1, iterations=ITER, collect_tree=True, collect_rollouts=True)
    )
    _, capped = step_with_scene(ep2, max_segments=len(full.seg_points) // 3)
    assert len(capped.seg_points) <= len(full.seg_points) // 3 + 1
    assert capped.n_rollouts < full.n_rollouts
    data = json.loads(json.dumps(full.to_json()))
    assert len(data["seg_points"]) == len(full.seg_points)
    assert data["particles"]["slot"] == []  # the omniscient planner keeps no belief


def test_scene_without_a_decision():
    ep = Episode(EpisodeConfig(planner="heuristic", seed=0))
    s = final_scene(ep)
    assert s.n_cars >= 1 and len(s.seg_points) == 0 and len(s.value_points) == 0 and s.action == -1
    _, s1 = step_with_scene(ep)
    assert s1.step == 0 and s1.action >= 0 and s1.n_nodes == 0
