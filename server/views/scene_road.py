"""The road a scene draws: metres across the road from lane indices, solid edges and dashed lane lines (SPEC §1)."""

from __future__ import annotations

import numpy as np

from lanechange.core.settings import ModelSettings
from lanechange.core.topdown import CAR_WIDTH, DASH_LENGTH, DASH_PERIOD, LANE_WIDTH, lane_to_m

__all__ = ["CAR_WIDTH", "DASH_LENGTH", "DASH_PERIOD", "LANE_WIDTH", "ROAD_MARGIN", "lane_to_m", "road_geometry"]

ROAD_MARGIN = 60.0  # the road is drawn this far before and after the 100 m section


def road_geometry(settings: ModelSettings, distance: float) -> tuple[tuple[float, float], np.ndarray, np.ndarray]:
    """Solid road edges and dashed lane lines; dashes are fixed on the ground, so they slide back as the ego drives."""
    x0, x1 = -ROAD_MARGIN, settings.scene_length + ROAD_MARGIN
    y_lo = -LANE_WIDTH / 2
    y_hi = (settings.n_lanes - 0.5) * LANE_WIDTH
    edges = np.array([[[x0, y_lo], [x1, y_lo]], [[x0, y_hi], [x1, y_hi]]])
    # Ground coordinate of section x is x + distance - ego_x; dashes start at ground multiples of DASH_PERIOD.
    offset = -((distance - settings.ego_x) % DASH_PERIOD)
    starts = np.arange(x0 + offset, x1, DASH_PERIOD)
    dashes = []
    for k in range(1, settings.n_lanes):
        yk = (k - 0.5) * LANE_WIDTH
        for s in starts:
            a, b = max(s, x0), min(s + DASH_LENGTH, x1)
            if b > a:
                dashes.append([[a, yk], [b, yk]])
    return (x0, x1), edges, np.array(dashes).reshape(-1, 2, 2)
