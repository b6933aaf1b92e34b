"""Print figures of one episode with matplotlib (issue 29 item 4; ``lanechange figure scene|timeseries``): a step's
scene in the look of the paper's Figure 1 and the browser's canvas (static/js/scene_canvas.js), and the episode's
time-series.

The scene draws the same :class:`~lanechange.server.views.scene.Scene` the canvas, viser and rerun draw: tree edges
wider with their visits (``seg_weight``), rollouts faint, the cars by their true aggressiveness, each tracked car's
belief as an interval (mean ± std of its particles' aggressiveness over the car's length, the true value a white
tick), and the root's children as value circles fanned out in front of the ego (a column per acceleration, brake
first, a row per lateral move), the chosen action ringed, with a colour bar. The road is exaggerated across (the
factor is in the title), as the paper's figure is.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import LinearSegmentedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.transforms import offset_copy

from lanechange.core import params as P
from lanechange.server.views.scene import SEG_ROLLOUT_EGO, Scene
from lanechange.server.views.scene_colors import agg_colors
from lanechange.server.views.scene_road import LANE_WIDTH
from lanechange.server.views.scene_tree import WEIGHT_MAX

EGO_X = 50.0  # the ego's place in the section (scene.py)
ROAD_Y = (-LANE_WIDTH / 2, 3.5 * LANE_WIDTH)  # lane 1's centre is 0, four lanes
SCENE_SIZE_IN = (12.0, 4.0)
BG, ROAD, TEXT = "#24262b", "#3a3c42", "#e3e6ea"
EDGE_WIDTHS = (0.4, 0.7, 1.1, 1.7)  # points, by weight quartile (the canvas's widths at print size)
EDGE_ALPHAS = (0.35, 0.55, 0.8, 1.0)
ROLLOUT_ALPHA, ROLLOUT_WIDTH = 0.2, 0.4
VALUE_CMAP = LinearSegmentedColormap.from_list(
    "value", [(0.0, (230 / 255, 0, 40 / 255)), (0.5, (230 / 255, 200 / 255, 40 / 255)), (1.0, (0, 200 / 255, 40 / 255))]
)  # scene_colors.value_colors
FAN_GAP_PT, FAN_STEP_PT, FAN_SIZE = 9.0, 11.0, 40.0  # the value fan, in points (scatter size in points²)
BELIEF_BAR_M = 0.5  # the belief interval's bar height across the road (metres, before the exaggeration)
LABEL_PT = 6
PNG_DPI = 300


def _rgb(c: np.ndarray) -> tuple[float, float, float]:
    return (float(c[0]) / 255, float(c[1]) / 255, float(c[2]) / 255)


def scene_figure(scene: Scene, range_m: float = 260.0, title: str = "") -> Figure:
    """The scene of one step as a figure (see the module docstring); `range_m` metres of road around the ego."""
    fig = Figure(figsize=SCENE_SIZE_IN, facecolor=BG)
    ax = fig.add_axes((0.01, 0.08, 0.9, 0.82))
    ax.set_facecolor(BG)
    x0, x1 = EGO_X - range_m / 2, EGO_X + range_m / 2
    ax.set_xlim(x0, x1)
    ax.set_ylim(*ROAD_Y)
    ax.set_xticks([])
    ax.set_yticks([])
    for side in ax.spines.values():
        side.set_visible(False)
    ax.add_patch(Rectangle((x0, ROAD_Y[0]), range_m, ROAD_Y[1] - ROAD_Y[0], color=ROAD, zorder=0))
    ax.add_patch(Rectangle((x0, ROAD_Y[1] - LANE_WIDTH), range_m, LANE_WIDTH, color=(0.27, 0.55, 0.27, 0.22), zorder=0))
    ax.add_collection(LineCollection(scene.lane_dashes, colors=[(0.9, 0.9, 0.9, 0.55)], linewidths=0.5, zorder=1))
    ax.add_collection(LineCollection(scene.road_edges, colors=["#e6e6e6"], linewidths=1.0, zorder=1))
    # Rollouts faint, then tree edges by weight quartile, heavy on top.
    roll = scene.seg_kind >= SEG_ROLLOUT_EGO
    col = scene.seg_color.astype(np.float64) / 255
    if roll.any():
        rgba = np.column_stack([col[roll], np.full(roll.sum(), ROLLOUT_ALPHA)])
        ax.add_collection(LineCollection(scene.seg_points[roll], colors=rgba, linewidths=ROLLOUT_WIDTH, zorder=2))
    quart = np.minimum(len(EDGE_WIDTHS) - 1, scene.seg_weight.astype(np.int64) * len(EDGE_WIDTHS) // (WEIGHT_MAX + 1))
    for q, (w, a) in enumerate(zip(EDGE_WIDTHS, EDGE_ALPHAS, strict=True)):
        sel = ~roll & (quart == q)
        if sel.any():
            rgba = np.column_stack([col[sel], np.full(sel.sum(), a)])
            ax.add_collection(LineCollection(scene.seg_points[sel], colors=rgba, linewidths=w, zorder=3 + q / 10))
    # Cars, their labels below, the belief interval above.
    belief = _belief_intervals(scene)
    for i in range(scene.n_cars):
        (cx, cy), (length, width) = scene.car_center[i], scene.car_size[i]
        ego = scene.car_slot[i] == 0
        ax.add_patch(
            Rectangle(
                (cx - length / 2, cy - width / 2),
                length,
                width,
                facecolor=_rgb(scene.car_color[i]),
                edgecolor="white" if ego else "black",
                linewidth=0.8 if ego else 0.4,
                zorder=5,
            )
        )
        ax.text(
            cx - length / 2,
            cy - width / 2 - 0.2,
            f"{scene.car_label[i]} {scene.car_speed[i]:.1f}",
            color="#9ff0b4" if ego else TEXT,
            fontsize=LABEL_PT,
            va="top",
            zorder=6,
        )
        if int(scene.car_slot[i]) in belief:
            lo, hi, true = belief[int(scene.car_slot[i])]
            y = cy + width / 2 + 0.3
            left = cx - length / 2
            ax.add_patch(Rectangle((left, y), length, BELIEF_BAR_M, color="#101215", zorder=6))
            ax.add_patch(
                Rectangle(
                    (left + lo * length, y),
                    (hi - lo) * length,
                    BELIEF_BAR_M,
                    color=_rgb(agg_colors(np.array([(lo + hi) / 2]))[0]),
                    zorder=7,
                )
            )
            if np.isfinite(true):
                ax.plot(
                    [left + true * length] * 2, [y - 0.15, y + BELIEF_BAR_M + 0.15], color="white", lw=0.8, zorder=8
                )
    _value_fan(fig, ax, scene)
    sx = ax.get_window_extent().width / range_m
    sy = ax.get_window_extent().height / (ROAD_Y[1] - ROAD_Y[0])
    what = f"step {scene.step} · {scene.n_nodes} tree nodes, {scene.n_rollouts} rollouts"
    if scene.action_name:
        what += f" · chose {scene.action_name}"
    fig.suptitle(
        f"{title + ' · ' if title else ''}{what} · across the road ×{sy / sx:.1f}",
        color=TEXT,
        fontsize=8,
        x=0.01,
        ha="left",
    )
    return fig


def _belief_intervals(scene: Scene) -> dict[int, tuple[float, float, float]]:
    """Per tracked slot: (mean - std, mean + std) of its belief's aggressiveness, clipped to [0, 1], and the truth."""
    ps = scene.particles
    return {
        int(s): (max(0.0, m - sd), min(1.0, m + sd), float(t))
        for s, m, sd, t in zip(ps.car_slot, ps.car_mean, ps.car_std, ps.car_true, strict=True)
        if np.isfinite(m) and np.isfinite(sd)
    }


def _value_fan(fig: Figure, ax: Any, scene: Scene) -> None:
    """The root's children in front of the ego, coloured by value with a colour bar, the chosen action ringed."""
    root = np.nonzero((scene.value_depth == 0) & np.isfinite(scene.value))[0]
    if not len(root) or scene.n_cars == 0 or scene.car_slot[0] != 0:
        return
    vals = scene.value[root]
    norm = Normalize(float(vals.min()), float(vals.max()) if vals.max() > vals.min() else float(vals.min()) + 1e-9)
    ex, ey = scene.car_center[0]
    front = ex + scene.car_size[0][0] / 2
    for i in root:
        a = int(scene.value_action[i])
        col = 0 if a == P.BRAKE else int(P.ACTION_ACC[a]) + 2
        at = offset_copy(
            ax.transData, fig=fig, x=FAN_GAP_PT + col * FAN_STEP_PT, y=P.ACTION_LAT[a] * FAN_STEP_PT, units="points"
        )
        chosen = a == scene.action
        ax.scatter(
            [front],
            [ey],
            s=FAN_SIZE,
            c=[VALUE_CMAP(norm(scene.value[i]))],
            edgecolors="white" if chosen else "black",
            linewidths=1.6 if chosen else 0.5,
            transform=at,
            zorder=10,
            clip_on=False,
        )
    cax = fig.add_axes((0.925, 0.15, 0.012, 0.65))
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=VALUE_CMAP), cax=cax)
    bar.set_label("value of the root's actions (Q); white ring: chosen", color=TEXT, fontsize=6)
    bar.ax.tick_params(colors=TEXT, labelsize=6)


def timeseries_figure(steps: list[dict[str, Any]], title: str = "") -> Figure:
    """The episode's time-series: ego speed, reward, the chosen action's Q and planning time per step, hard brakes
    as vermillion ticks; `steps` are HistoryStepOut-like rows (step, ego_speed, reward, hard_brakes, decision)."""
    from lanechange.jobs.palette import palette

    panels = [
        ("ego speed (m/s)", "ego_speed", "bluish green"),
        ("reward", "reward", "sky blue"),
        ("root value (chosen action's Q)", "q", "reddish purple"),
        ("plan time (ms)", "plan_ms", "orange"),
    ]
    hue = {st["hue"]: st["light"] for st in palette()["planners"].values()}
    fig = Figure(figsize=(6.4, 6.0))
    axes = fig.subplots(len(panels), 1, sharex=True)
    ks = [s["step"] for s in steps]
    for ax, (label, key, colour) in zip(axes, panels, strict=True):
        ys = [_series_value(s, key) for s in steps]
        ax.plot(ks, ys, color=hue[colour], lw=1.2, marker="o" if len(ks) < 60 else None, ms=2.5)
        for s in steps:
            if s["hard_brakes"] > 0:
                ax.axvline(s["step"], color=hue["vermillion"], lw=0.8, alpha=0.7)
        ax.set_ylabel(label, fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("step")
    if title:
        axes[0].set_title(title, fontsize=8)
    fig.tight_layout()
    return fig


def _series_value(step: dict[str, Any], key: str) -> float:
    d = step.get("decision")
    if key == "q":
        return float(d["q"][d["action"]]) if d and d["q"][d["action"]] is not None else float("nan")
    if key == "plan_ms":
        return float(d["plan_ms"]) if d else float("nan")
    if key == "reward" and step.get("action") is None:
        return float("nan")
    return float(step[key])
