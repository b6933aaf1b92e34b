"""Colours of the scene shared by the canvas, viser and rerun views; the car colours are core.topdown's (the Gymnasium
renderer draws with the same ones)."""

from __future__ import annotations

import numpy as np

from lanechange.core.topdown import AGGRESSIVE_COLOR, EGO_COLOR, TIMID_COLOR, UNKNOWN_COLOR, agg_colors

__all__ = [
    "AGGRESSIVE_COLOR",
    "EGO_COLOR",
    "EGO_TREE_COLOR",
    "TIMID_COLOR",
    "UNKNOWN_COLOR",
    "agg_colors",
    "value_colors",
]

EGO_TREE_COLOR = np.array([255, 255, 255], dtype=np.uint8)


def value_colors(t: np.ndarray) -> np.ndarray:
    """Red (0) through yellow (0.5) to green (1) as uint8 RGB."""
    t = np.clip(np.nan_to_num(np.asarray(t, dtype=np.float64), nan=0.0), 0.0, 1.0)
    r = np.where(t < 0.5, 230.0, 230.0 * (1.0 - t) * 2.0)
    g = np.where(t < 0.5, 200.0 * t * 2.0, 200.0)
    b = np.full_like(t, 40.0)
    return np.round(np.stack([r, g, b], axis=-1)).astype(np.uint8)
