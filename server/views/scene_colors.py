"""Colours of the scene (SPEC-independent drawing choices shared by the canvas, viser and rerun views)."""

from __future__ import annotations

import numpy as np

EGO_COLOR = np.array([40, 200, 80], dtype=np.uint8)
EGO_TREE_COLOR = np.array([255, 255, 255], dtype=np.uint8)
UNKNOWN_COLOR = np.array([150, 150, 150], dtype=np.uint8)
TIMID_COLOR = np.array([40, 110, 255], dtype=np.float64)
AGGRESSIVE_COLOR = np.array([235, 40, 40], dtype=np.float64)


def agg_colors(agg: np.ndarray) -> np.ndarray:
    """Blue (timid, 0) to red (aggressive, 1) as uint8 RGB; NaN gives grey."""
    a = np.asarray(agg, dtype=np.float64)
    t = np.clip(np.nan_to_num(a, nan=0.5), 0.0, 1.0)[..., None]
    rgb = (1.0 - t) * TIMID_COLOR + t * AGGRESSIVE_COLOR
    out = np.round(rgb).astype(np.uint8)
    out[~np.isfinite(a)] = UNKNOWN_COLOR
    return out


def value_colors(t: np.ndarray) -> np.ndarray:
    """Red (0) through yellow (0.5) to green (1) as uint8 RGB."""
    t = np.clip(np.nan_to_num(np.asarray(t, dtype=np.float64), nan=0.0), 0.0, 1.0)
    r = np.where(t < 0.5, 230.0, 230.0 * (1.0 - t) * 2.0)
    g = np.where(t < 0.5, 200.0 * t * 2.0, 200.0)
    b = np.full_like(t, 40.0)
    return np.round(np.stack([r, g, b], axis=-1)).astype(np.uint8)
