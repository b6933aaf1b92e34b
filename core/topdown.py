"""A pure top-down picture of a state (the Gymnasium environment's ``rgb_array`` render, SPEC §1 geometry).

The colours and the geometry are those of the views' scene description (``server/views/scene.py``: ego green,
other cars blue (timid) to red (aggressive) by their true aggressiveness, lanes 4 m wide, cars 4 m × 2 m, dashed lane
lines fixed on the ground), restated here because ``core`` must not import ``server``; ``tests/test_gym_env.py``
checks that both agree.  Drawing is plain numpy (filled axis-aligned rectangles), a few hundred µs a frame.
"""

from __future__ import annotations

import numpy as np

from lanechange.core.copula import aggressiveness
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State

LANE_WIDTH = 4.0  # metres, drawing only (SPEC §1)
CAR_WIDTH = 2.0
DASH_LENGTH = 3.0
DASH_PERIOD = 12.0
EGO_COLOR = np.array([40, 200, 80], dtype=np.uint8)
TIMID_COLOR = np.array([40, 110, 255], dtype=np.float64)
AGGRESSIVE_COLOR = np.array([235, 40, 40], dtype=np.float64)
UNKNOWN_COLOR = np.array([150, 150, 150], dtype=np.uint8)
ROAD_COLOR = np.array([60, 60, 64], dtype=np.uint8)
VERGE_COLOR = np.array([30, 90, 40], dtype=np.uint8)
LINE_COLOR = np.array([235, 235, 235], dtype=np.uint8)
TARGET_COLOR = np.array([70, 70, 90], dtype=np.uint8)  # the target lane's surface, a shade lighter

PIXELS_PER_M = 6
MARGIN_M = 4.0  # road drawn this far beyond the 100 m section, and verge beside the outer lanes
LINE_PX = 1


def agg_colors(agg: np.ndarray) -> np.ndarray:
    """Blue (timid, 0) to red (aggressive, 1) as uint8 RGB; NaN gives grey (the views' colour map)."""
    a = np.asarray(agg, dtype=np.float64)
    t = np.clip(np.nan_to_num(a, nan=0.5), 0.0, 1.0)[..., None]
    out = np.round((1.0 - t) * TIMID_COLOR + t * AGGRESSIVE_COLOR).astype(np.uint8)
    out[~np.isfinite(a)] = UNKNOWN_COLOR
    return out


def lane_to_m(lane: np.ndarray | float) -> np.ndarray:
    """Lateral position in metres of a (fractional) lane index: lane 1 at 0 m, lane 4 at 12 m."""
    return (np.asarray(lane, dtype=np.float64) - 1.0) * LANE_WIDTH


def car_boxes(state: State, settings: ModelSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The present cars as (centres (N, 2) in metres, sizes (N, 2), colours (N, 3) uint8); row 0 is the ego.

    A car's colour is its true aggressiveness (NaN behaviour, as in an observation, draws grey).
    """
    idx = np.nonzero(state.present)[0]
    agg = aggressiveness(state.theta[idx], settings)
    colors = agg_colors(agg)
    colors[idx == 0] = EGO_COLOR
    centers = np.column_stack([state.x[idx], lane_to_m(state.y[idx])])
    sizes = np.tile([settings.l_car, CAR_WIDTH], (len(idx), 1)).astype(np.float64)
    return centers, sizes, colors


def frame_shape(settings: ModelSettings) -> tuple[int, int, int]:
    """(height, width, 3) of a rendered frame: the section plus margins, the lanes plus verges."""
    width = int(round((settings.scene_length + 2 * MARGIN_M) * PIXELS_PER_M))
    height = int(round((settings.n_lanes * LANE_WIDTH + 2 * MARGIN_M) * PIXELS_PER_M))
    return height, width, 3


def render_rgb(state: State, settings: ModelSettings) -> np.ndarray:
    """The state drawn top-down as an (H, W, 3) uint8 image; x to the right, the target lane (4) at the top."""
    h, w, _ = frame_shape(settings)
    img = np.empty((h, w, 3), dtype=np.uint8)
    img[:] = VERGE_COLOR

    def px_x(x: np.ndarray | float) -> np.ndarray:
        return np.round((np.asarray(x, dtype=np.float64) + MARGIN_M) * PIXELS_PER_M).astype(np.int64)

    def px_y(y_m: np.ndarray | float) -> np.ndarray:  # metres across the road -> row (lane 4 at the top)
        top = (settings.n_lanes - 0.5) * LANE_WIDTH + MARGIN_M
        return np.round((top - np.asarray(y_m, dtype=np.float64)) * PIXELS_PER_M).astype(np.int64)

    def fill(x0: float, x1: float, y0: float, y1: float, color: np.ndarray) -> None:
        c0, c1 = np.clip(px_x([x0, x1]), 0, w)
        r0, r1 = np.clip(px_y([y1, y0]), 0, h)
        img[r0:r1, c0:c1] = color

    x_lo, x_hi = -MARGIN_M, settings.scene_length + MARGIN_M
    y_lo, y_hi = -LANE_WIDTH / 2, (settings.n_lanes - 0.5) * LANE_WIDTH
    fill(x_lo, x_hi, y_lo, y_hi, ROAD_COLOR)
    t = float(lane_to_m(settings.target_lane))
    fill(x_lo, x_hi, t - LANE_WIDTH / 2, t + LANE_WIDTH / 2, TARGET_COLOR)
    line = LINE_PX / PIXELS_PER_M
    for y_edge in (y_lo, y_hi):
        fill(x_lo, x_hi, y_edge - line, y_edge + line, LINE_COLOR)
    # Dashes fixed on the ground (ground x = section x + distance - ego_x), so they slide back as the ego drives.
    offset = -((state.distance - settings.ego_x) % DASH_PERIOD)
    for k in range(1, settings.n_lanes):
        yk = (k - 0.5) * LANE_WIDTH
        for s in np.arange(x_lo + offset, x_hi, DASH_PERIOD):
            fill(max(s, x_lo), min(s + DASH_LENGTH, x_hi), yk - line, yk + line, LINE_COLOR)
    centers, sizes, colors = car_boxes(state, settings)
    for (cx, cy), (lx, wy), col in zip(centers, sizes, colors, strict=True):
        fill(cx - lx / 2, cx + lx / 2, cy - wy / 2, cy + wy / 2, col)
    return img
