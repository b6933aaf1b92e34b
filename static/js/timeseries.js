// The inspector's time-series under the scene (issue 21 item 4), drawn with uPlot from the episode's history
// (GET /api/episodes/{id}/history): ego speed, reward, planning time and root value (the chosen action's Q) per
// step; hard-brake and too-slow markers naming the cars (HistoryStepOut.hard_brake_cars / slow_cars); the step on
// screen marked; a click on the plot travels to that step.
import uPlot from "../vendor/uPlot.esm.js"; // uPlot 1.6.32 (npm pack uplot@1.6.32: dist/uPlot.esm.js)
import { $ } from "./dom.js";

const HEIGHT = 190;
const MIN_WIDTH = 360;
const DEFAULT_WIDTH = 1000; // before the box is laid out
const POINTS_MAX = 60; // a history this long or longer draws its series without point markers
const pointsShown = (history) => history.length < POINTS_MAX;
const STEP_TICKS = [1, 2, 5, 10, 20, 50, 100]; // whole steps only
export const BRAKE_COLOR = "#df6300"; // Okabe-Ito vermillion (static/palette.json tones)
const SLOW_COLOR = "#F0E442"; // Okabe-Ito yellow
const NOW_COLOR = "#ffffff";
export const SERIES = [ // [label, scale, colour, value of a step] (figure_export.js draws them too)
  ["ego speed (m/s)", "mps", "#009E73", (h) => h.ego_speed],
  ["reward", "value", "#56B4E9", (h) => (h.action === null ? null : h.reward)],
  ["root value (chosen action's Q)", "value", "#CC79A7",
    (h) => (h.decision && h.decision.n.some((x) => x > 0) ? h.decision.q[h.decision.action] : null)],
  ["plan time (ms)", "ms", "#E69F00", (h) => (h.decision ? h.decision.plan_ms : null)],
];

export const TimeSeries = {
  u: null,
  history: [],
  view: 0,
  onPick: null, // callback(step)

  // Draw the history: the same history moves only the step marker; a new one (a step more, another episode) is
  // handed to the plot, which is rebuilt only where its shape changes (point markers on or off, a new width).
  show(history, view) {
    this.view = view;
    const box = $("#timeseries");
    if (!history.length) { this.clear(); return; }
    if (this.u && history === this.history) { this.u.redraw(false); this.mark(); return; }
    const width = Math.max(MIN_WIDTH, box.clientWidth || DEFAULT_WIDTH);
    const data = [history.map((h) => h.step), ...SERIES.map(([, , , f]) => history.map(f))];
    if (this.u && pointsShown(history) === pointsShown(this.history) && width === this.u.width) {
      this.history = history;
      this.u.setData(data);
      this.mark();
      return;
    }
    this.history = history;
    if (this.u) this.u.destroy();
    box.innerHTML = "";
    const axis = (scale, label, side) => ({
      scale, label, side, stroke: "#c8ccd2", size: 48, grid: { show: scale === "mps", stroke: "#30343c", width: 1 },
      ticks: { stroke: "#30343c", width: 1 },
    });
    const opts = {
      width,
      height: HEIGHT,
      scales: { x: { time: false } },
      axes: [{ stroke: "#c8ccd2", label: "step", grid: { stroke: "#30343c", width: 1 }, incrs: STEP_TICKS },
        axis("mps", "m/s", 3), axis("value", "reward · Q", 1), axis("ms", "ms", 1)],
      series: [{ label: "step" }, ...SERIES.map(([label, scale, stroke]) => ({
        label, scale, stroke, width: 1.5, spanGaps: false, points: { show: pointsShown(history), size: 4 },
      }))],
      cursor: { drag: { x: false, y: false } },
      hooks: { draw: [(u) => this.markers(u)] },
    };
    this.u = new uPlot(opts, data, box);
    this.u.over.addEventListener("click", () => {
      const k = Math.round(this.u.posToVal(this.u.cursor.left, "x"));
      if (this.onPick && Number.isFinite(k)) this.onPick(Math.max(0, Math.min(this.history.length - 1, k)));
    });
    this.mark();
  },

  clear() {
    if (this.u) this.u.destroy();
    this.u = null;
    this.history = [];
    $("#timeseries").innerHTML = "";
    $("#timeseries").dataset.points = "0";
  },

  mark() {
    const box = $("#timeseries");
    box.dataset.points = String(this.history.length);
    box.dataset.view = String(this.view);
    box.dataset.brakes = String(this.history.filter((h) => h.hard_brake_cars.length).length);
  },

  // Unsafe steps as vertical ticks naming the cars (red: hard brake, amber: too slow); the step on screen as a line.
  markers(u) {
    const g = u.ctx;
    const dpr = uPlot.pxRatio;
    const top = u.bbox.top, bottom = u.bbox.top + u.bbox.height;
    g.save();
    g.font = `${10 * dpr}px sans-serif`;
    for (const h of this.history) {
      const x = u.valToPos(h.step, "x", true);
      const marks = [[h.hard_brake_cars, BRAKE_COLOR, "brake"], [h.slow_cars, SLOW_COLOR, "slow"]];
      let row = 0;
      for (const [cars, color, what] of marks) {
        if (!cars.length) continue;
        g.strokeStyle = g.fillStyle = color;
        g.lineWidth = 1.5 * dpr;
        g.beginPath(); g.moveTo(x, top); g.lineTo(x, top + 10 * dpr); g.stroke();
        const right = x > u.bbox.left + u.bbox.width / 2; // labels open towards the middle, never off the plot
        g.textAlign = right ? "right" : "left";
        g.fillText(`${what} ${cars.join(" ")}`, x + (right ? -3 : 3) * dpr, top + (10 + 11 * row) * dpr);
        row += 1;
      }
    }
    const x = u.valToPos(this.view, "x", true);
    g.strokeStyle = NOW_COLOR;
    g.lineWidth = 1.5 * dpr;
    g.setLineDash([4 * dpr, 3 * dpr]);
    g.beginPath(); g.moveTo(x, top); g.lineTo(x, bottom); g.stroke();
    g.restore();
  },
};
