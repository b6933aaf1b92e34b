// Interactive result plots of a job's results page (issue 21 item 2), drawn in the browser with uPlot (vendored in
// static/vendor/, see README "Views") from the cells' statistics (GET /api/jobs/{id}/cells): the paper's figures
// (jobs/plots.py) as views, one legend entry per series (job × planner, × ρ_plan where it differs from ρ), λ labels
// on the points, standard-error bars (the Hoeffding radius on the safe-and-successful fraction, as in the paper),
// hover shows the cell, a click opens its episodes, several jobs on one plot and the paper's reference curves
// (GET /api/plots/reference) as a toggle. The server's SVG / PNG renderings stay as downloads.
import uPlot from "../vendor/uPlot.esm.js"; // uPlot 1.6.32 (npm pack uplot@1.6.32: dist/uPlot.esm.js)
import { $, fmt } from "./dom.js";
import { api } from "./api.js";
import { PALETTE, PLOT_BACKGROUND, plannerColor } from "./palette.js";

// The paper's figures as views: x and y cell fields with their error fields, which cells belong (Pareto fronts:
// ρ_plan = ρ_sim and f = 1, at one ρ), and whether the points carry λ labels (λ runs along a Pareto curve).
const VIEWS = {
  pareto_unsafe: {
    title: "Pareto front: success vs unsafe fraction", x: "unsafe_fraction", xerr: "unsafe_fraction_se",
    y: "success_fraction", yerr: "success_fraction_se", xlabel: "Fraction of episodes with a safety violation",
    ylabel: "Fraction successful", perRho: true, lamLabels: true,
  },
  pareto_brakes: {
    title: "Pareto front: success vs hard brakes/km", x: "hard_brakes_per_km", xerr: "hard_brakes_per_km_se",
    y: "success_fraction", yerr: "success_fraction_se", xlabel: "Hard brakes per km (mean of per-episode rates)",
    ylabel: "Fraction successful", perRho: true, lamLabels: true, reference: true,
  },
  correlation: {
    title: "Correlation study", x: "rho_sim", xerr: null, y: "safe_success_fraction", yerr: "hoeffding_68",
    xlabel: "Correlation (ρ)", ylabel: "Fraction safe and successful (68 % Hoeffding bars)", perRho: false,
  },
  domain: {
    title: "Domain robustness", x: "expansion", xerr: null, y: "safe_success_fraction", yerr: "hoeffding_68",
    xlabel: "Parameter domain expansion factor f", ylabel: "Fraction safe and successful (68 % Hoeffding bars)",
    perRho: false,
  },
};
const HOVER_PX = 12; // a point this close to the cursor is the hovered one
const AXIS_PAD = 0.08; // each axis spans its points and error bars plus this fraction of their extent on each side
const PLOT_HEIGHT = 440;
const PLOT_MAX_WIDTH = 920;
const LABEL_MERGE_PX = 6; // λ labels of points closer than this (CSS px) are one label ("λ 1, 4")
const LABEL_GAP_PX = 6; // a label sits this far from its point
const LABEL_FONT_PX = 11;
const FIELD_COLUMNS = [ // the tooltip's metrics: [field, name, error field]
  ["success_fraction", "success", "success_fraction_se"], ["unsafe_fraction", "unsafe", "unsafe_fraction_se"],
  ["hard_brakes_per_km", "hard brakes/km", "hard_brakes_per_km_se"],
  ["safe_success_fraction", "safe & successful", "safe_success_fraction_se"],
];

const distinct = (xs) => [...new Set(xs)];
const num = (v) => (v === null || v === undefined ? NaN : Number(v));

// The view that fits a job's grid first, as jobs.plots.figures_for_job picks its figures.
export function defaultView(cells) {
  if (distinct(cells.map((c) => c.lam)).length >= 2) return "pareto_unsafe";
  if (distinct(cells.map((c) => c.rho_sim)).length >= 2) return "correlation";
  if (distinct(cells.map((c) => c.expansion)).length >= 2) return "domain";
  return "pareto_unsafe";
}

// [lo, hi] spanning `vals` (each [v, err]) with AXIS_PAD on both sides, so no point or bar sits on the edge. Every
// field plotted is a fraction, a rate or a parameter ≥ 0: an axis whose points all sit at one value v ≥ 0 (e.g. no
// unsafe episode at all, every x = 0) spans [0, max(2 v, 1)] (padded the same) rather than a sliver around v
// (issue 29 item 2).
export function fitRange(vals) {
  let lo = Math.min(...vals.map(([v, e]) => v - (e || 0)));
  let hi = Math.max(...vals.map(([v, e]) => v + (e || 0)));
  if (!Number.isFinite(lo) || !Number.isFinite(hi)) return [0, 1];
  if (hi === lo) [lo, hi] = lo >= 0 ? [0, Math.max(2 * hi, 1)] : [lo - 1, hi + 1];
  const span = hi - lo;
  return [lo - span * AXIS_PAD, hi + span * AXIS_PAD];
}

// The path of a marker of matplotlib shape `shape` (the palette's: o s D ^ v * x p P) of radius r at (x, y), so a
// planner reads by its shape as well as its hue.
function markerPath(g, shape, x, y, r) {
  g.beginPath();
  const poly = (n, rot, inner = null) => {
    const k = inner === null ? n : 2 * n;
    for (let i = 0; i < k; i++) {
      const a = rot + (2 * Math.PI * i) / k;
      const rr = inner !== null && i % 2 ? inner : r;
      const px = x + rr * Math.sin(a), py = y - rr * Math.cos(a);
      if (i) g.lineTo(px, py); else g.moveTo(px, py);
    }
    g.closePath();
  };
  if (shape === "s") g.rect(x - r * 0.85, y - r * 0.85, 1.7 * r, 1.7 * r);
  else if (shape === "D") poly(4, 0);
  else if (shape === "^") poly(3, 0);
  else if (shape === "v") poly(3, Math.PI);
  else if (shape === "p") poly(5, 0);
  else if (shape === "*") poly(5, 0, r * 0.45);
  else if (shape === "x" || shape === "P") poly(4, shape === "x" ? Math.PI / 4 : 0, r * 0.4);
  else g.arc(x, y, r, 0, 2 * Math.PI);
}

export const ResultPlot = {
  job: null,
  jobs: {}, // job id -> its cells
  reference: null,
  series: [], // [{label, color, planner, job, dash, hollow, alpha, reference, points: [{x, y, xe, ye, lam, cell, ref}]}]
  hover: null,
  onPick: null, // callback(job, cell)

  init() {
    for (const id of ["plot-view", "plot-rho", "plot-reference"]) $("#" + id).addEventListener("change", () => this.draw());
    $("#plot-jobs").addEventListener("change", () => this.loadOthers());
    window.addEventListener("resize", () => {
      const width = $("#plot-box").clientWidth;
      if (this.job !== null && !$("#page-job").hidden && width !== this.width) this.draw();
    });
    window.__plot = this; // the browser tests read the points' positions
  },

  start(job) {
    this.job = job;
    this.jobs = {};
    this.viewSet = false;
    this.cellsKey = "";
    $("#plot-jobs").value = "";
    $("#plot-box").innerHTML = '<p class="muted">The plot appears when episodes are stored.</p>';
  },

  // New cells of the page's job: draw (the first time, in the view its grid fits).
  async setCells(cells) {
    const key = JSON.stringify(cells);
    if (key === this.cellsKey) return; // unchanged (the poll and the event stream both report): keep the plot
    this.cellsKey = key;
    this.jobs[this.job] = cells;
    if (!this.viewSet && cells.length) { $("#plot-view").value = defaultView(cells); this.viewSet = true; }
    if (!this.reference) this.reference = await api("GET", "/api/plots/reference").catch(() => null);
    this.draw();
  },

  // The other jobs named in "also plot jobs" (ids, comma-separated), fetched and drawn with this one.
  async loadOthers() {
    const ids = distinct($("#plot-jobs").value.split(/[\s,;]+/).filter(Boolean));
    const err = $("#plot-error");
    err.textContent = "";
    for (const k of Object.keys(this.jobs)) if (Number(k) !== this.job && !ids.includes(k)) delete this.jobs[k];
    for (const id of ids) {
      if (!/^\d+$/.test(id)) { err.textContent = `also plot jobs: "${id}" is not a job id`; continue; }
      if (Number(id) === this.job || this.jobs[id]) continue;
      try { this.jobs[id] = (await api("GET", `/api/jobs/${id}/cells`)).cells; } catch (e) {
        err.textContent = `job ${id}: ${e.message}`;
      }
    }
    this.draw();
  },

  // A planner's colour (the one palette, static/palette.json) and its display name (the server's figure styles).
  style(planner) {
    const st = this.reference && this.reference.styles[planner];
    return { color: plannerColor(planner), label: st ? st.label : planner };
  },

  // The series of the current view: per job and planner (and ρ_plan where the planner plans with another ρ).
  build() {
    const view = VIEWS[$("#plot-view").value];
    const all = Object.values(this.jobs).flat();
    const rhos = distinct(all.map((c) => c.rho_sim)).sort((a, b) => a - b);
    const rhoSel = $("#plot-rho");
    const keep = rhoSel.value;
    rhoSel.innerHTML = rhos.map((r) => `<option value="${r}">ρ = ${r}</option>`).join("");
    if (rhos.map(String).includes(keep)) rhoSel.value = keep;
    rhoSel.disabled = !view.perRho;
    const rho = Number(rhoSel.value);
    const series = [];
    const jobIds = Object.keys(this.jobs).map(Number).sort((a, b) => (a === this.job ? -1 : b === this.job ? 1 : a - b));
    const several = jobIds.length > 1;
    jobIds.forEach((job, j) => {
      let cells = this.jobs[job];
      if (view.perRho) cells = cells.filter((c) => c.rho_sim === rho && c.rho_plan === c.rho_sim && c.expansion === 1);
      const groups = new Map();
      for (const c of cells) {
        const key = c.planner + (c.rho_plan !== c.rho_sim && !view.perRho ? ` (ρ_plan = ${c.rho_plan})` : "");
        if (!groups.has(key)) groups.set(key, { planner: c.planner, suffix: key.slice(c.planner.length), cells: [] });
        groups.get(key).cells.push(c);
      }
      for (const g of groups.values()) {
        const st = this.style(g.planner);
        const order = view.lamLabels ? "lam" : view.x;
        const pts = g.cells.slice().sort((a, b) => a[order] - b[order]).map((c) => ({
          x: num(c[view.x]), y: num(c[view.y]), xe: view.xerr ? num(c[view.xerr]) : 0, ye: num(c[view.yerr]),
          lam: c.lam, cell: c.cell, job, stats: c,
        })).filter((p) => Number.isFinite(p.x) && Number.isFinite(p.y));
        series.push({
          label: (several ? `job ${job} · ` : "") + st.label + g.suffix, color: st.color, job, planner: g.planner,
          dash: j > 0 ? PALETTE.other_job.dash : null, hollow: j > 0, points: pts,
        });
      }
    });
    const refBox = $("#plot-reference");
    refBox.disabled = !(view.reference && this.reference && rho === this.reference.rho);
    if (!refBox.disabled && refBox.checked) {
      for (const s of this.reference.series) {
        series.push({
          label: `${PALETTE.paper.label_prefix}${s.label} (${this.reference.episodes_per_point} ep./point)`,
          color: this.style(s.planner).color, planner: s.planner, dash: PALETTE.paper.dash, hollow: true,
          alpha: PALETTE.paper.alpha, reference: true,
          points: s.points.map((p) => ({
            x: p[view.x], y: p[view.y], xe: p[view.xerr], ye: p[view.yerr], lam: p.lam, cell: null, ref: s.label,
          })),
        });
      }
    }
    return { view, series };
  },

  draw() {
    if (this.job === null || !this.jobs[this.job]) return;
    const { view, series } = this.build();
    this.series = series;
    const box = $("#plot-box");
    box.innerHTML = "";
    this.width = box.clientWidth;
    if (this.u) { this.u.destroy(); this.u = null; }
    const pts = series.flatMap((s) => s.points);
    box.dataset.points = String(pts.filter((p) => p.cell !== null).length);
    box.dataset.series = String(series.length);
    if (!pts.length) { box.innerHTML = '<p class="muted">no cells for this view yet</p>'; return; }
    const xr = fitRange(pts.map((p) => [p.x, p.xe]));
    const yr = fitRange(pts.map((p) => [p.y, p.ye]));
    const axis = (label) => ({
      label, stroke: "#c8ccd2", grid: { stroke: "#30343c", width: 1 }, ticks: { stroke: "#30343c", width: 1 },
    });
    const self = this;
    const opts = {
      mode: 2,
      title: view.title,
      width: Math.min(PLOT_MAX_WIDTH, Math.max(360, box.clientWidth || PLOT_MAX_WIDTH)),
      height: PLOT_HEIGHT,
      scales: { x: { time: false, auto: false, range: () => xr }, y: { auto: false, range: () => yr } },
      axes: [axis(view.xlabel), axis(view.ylabel)],
      legend: { live: false, markers: { dash: (u, i) => (i > 0 && series[i - 1].dash ? "dashed" : "solid") } },
      cursor: { drag: { x: false, y: false, setScale: false }, points: { show: false } },
      // The legend's marker shows each series' style: a filled swatch for ours, a hollow dashed one for the
      // paper's curves and other jobs' (uPlot draws the marker from stroke, fill and legend.markers.dash).
      series: [{}, ...series.map((s, i) => ({
        label: s.label, stroke: s.color, fill: s.hollow ? PLOT_BACKGROUND : s.color, dash: s.dash || undefined,
        width: 2, points: { show: false },
        facets: [{ scale: "x", auto: false }, { scale: "y", auto: false }],
        paths: (u, si) => { self.drawSeries(u, series[i], view, u.series[si].show); return null; },
      }))],
      hooks: { setCursor: [(u) => this.onCursor(u)], draw: [(u) => this.drawLabels(u, view)] },
    };
    const data = [null, ...series.map((s) => [s.points.map((p) => p.x), s.points.map((p) => p.y)])];
    this.u = new uPlot(opts, data, box);
    const tip = document.createElement("div");
    tip.className = "plot-tip";
    tip.hidden = true;
    this.u.over.appendChild(tip);
    this.tip = tip;
    this.u.over.addEventListener("click", () => this.click());
  },

  // One series: a line through its points, error bars with caps, markers and λ labels, in canvas pixels.
  drawSeries(u, s, view, shown) {
    if (!shown) return;
    const g = u.ctx;
    const dpr = uPlot.pxRatio;
    const X = (v) => u.valToPos(v, "x", true), Y = (v) => u.valToPos(v, "y", true);
    g.save();
    g.globalAlpha = s.alpha ?? 1;
    g.strokeStyle = s.color;
    g.fillStyle = s.color;
    g.lineWidth = 1.4 * dpr;
    g.setLineDash(s.dash ? s.dash.map((d) => d * dpr) : []);
    g.beginPath();
    s.points.forEach((p, k) => (k ? g.lineTo(X(p.x), Y(p.y)) : g.moveTo(X(p.x), Y(p.y))));
    g.stroke();
    g.setLineDash([]);
    g.lineWidth = 1 * dpr;
    const cap = 3 * dpr;
    for (const p of s.points) {
      const x = X(p.x), y = Y(p.y);
      g.beginPath();
      if (p.xe > 0) {
        g.moveTo(X(p.x - p.xe), y); g.lineTo(X(p.x + p.xe), y);
        g.moveTo(X(p.x - p.xe), y - cap); g.lineTo(X(p.x - p.xe), y + cap);
        g.moveTo(X(p.x + p.xe), y - cap); g.lineTo(X(p.x + p.xe), y + cap);
      }
      if (p.ye > 0) {
        g.moveTo(x, Y(p.y - p.ye)); g.lineTo(x, Y(p.y + p.ye));
        g.moveTo(x - cap, Y(p.y - p.ye)); g.lineTo(x + cap, Y(p.y - p.ye));
        g.moveTo(x - cap, Y(p.y + p.ye)); g.lineTo(x + cap, Y(p.y + p.ye));
      }
      g.stroke();
      markerPath(g, (PALETTE.planners[s.planner] || PALETTE.other).marker, x, y, (this.isHover(p) ? 6 : 4) * dpr);
      if (s.hollow) { g.fillStyle = PLOT_BACKGROUND; g.fill(); g.lineWidth = 1.6 * dpr; g.stroke(); g.fillStyle = s.color; } else g.fill();
    }
    g.restore();
  },

  // The λ labels of the shown series (not the paper's: they say their λ on hover), after every series is drawn:
  // points at one place share one label ("λ 1, 4"), and each label takes the first of four spots around its point
  // that overlaps no label placed before it, else none (the tooltip still names it). this.labelBoxes: the boxes
  // drawn, in CSS px inside the plot area (the browser tests check that none overlap).
  drawLabels(u, view) {
    this.labelBoxes = [];
    if (!view.lamLabels) return;
    const groups = [];
    this.series.forEach((s, i) => {
      if (s.reference || !u.series[i + 1].show) return;
      for (const p of s.points) {
        const x = u.valToPos(p.x, "x"), y = u.valToPos(p.y, "y");
        const near = groups.find((gr) => Math.hypot(gr.x - x, gr.y - y) < LABEL_MERGE_PX);
        if (near) { if (!near.lams.includes(p.lam)) near.lams.push(p.lam); } else groups.push({ x, y, lams: [p.lam] });
      }
    });
    const g = u.ctx;
    const dpr = uPlot.pxRatio;
    g.save();
    g.font = `${LABEL_FONT_PX * dpr}px sans-serif`;
    g.fillStyle = "#e3e6ea";
    g.textBaseline = "alphabetic";
    const W = u.bbox.width / dpr, H = u.bbox.height / dpr;
    const placed = [];
    const overlaps = (b) => placed.some((o) => b[0] < o[2] && o[0] < b[2] && b[1] < o[3] && o[1] < b[3]);
    for (const gr of groups) {
      const text = `λ ${gr.lams.sort((a, b) => a - b).join(", ")}`;
      const w = g.measureText(text).width / dpr, h = LABEL_FONT_PX;
      const spots = [[LABEL_GAP_PX, -LABEL_GAP_PX - h], [LABEL_GAP_PX, LABEL_GAP_PX],
        [-LABEL_GAP_PX - w, -LABEL_GAP_PX - h], [-LABEL_GAP_PX - w, LABEL_GAP_PX]];
      for (const [dx, dy] of spots) {
        const box = [gr.x + dx, gr.y + dy, gr.x + dx + w, gr.y + dy + h];
        if (box[0] < 0 || box[1] < 0 || box[2] > W || box[3] > H || overlaps(box)) continue;
        placed.push(box);
        g.fillText(text, u.bbox.left + box[0] * dpr, u.bbox.top + box[3] * dpr - 2 * dpr);
        break;
      }
    }
    g.restore();
    this.labelBoxes = placed;
  },

  isHover(p) { return this.hover && this.hover.point === p; },

  // The points' positions in CSS pixels inside the plot area (the tests hover and click them).
  pixels() {
    if (!this.u) return [];
    return this.series.flatMap((s, i) => (this.u.series[i + 1].show ? s.points : []).map((p) => ({
      job: p.job, cell: p.cell, left: this.u.valToPos(p.x, "x"), top: this.u.valToPos(p.y, "y"),
    })));
  },

  onCursor(u) {
    const { left, top } = u.cursor;
    let best = null, bestD = HOVER_PX ** 2;
    this.series.forEach((s, i) => {
      if (!u.series[i + 1].show) return;
      for (const p of s.points) {
        const d = (u.valToPos(p.x, "x") - left) ** 2 + (u.valToPos(p.y, "y") - top) ** 2;
        if (d <= bestD) { best = { point: p, series: s }; bestD = d; }
      }
    });
    const changed = (best && best.point) !== (this.hover && this.hover.point);
    this.hover = best;
    if (changed) u.redraw(false);
    const tip = this.tip;
    if (!best || left < 0) { tip.hidden = true; tip.dataset.cell = ""; return; }
    tip.hidden = false;
    tip.innerHTML = this.describe(best.series, best.point);
    tip.dataset.cell = best.point.cell === null ? "" : String(best.point.cell);
    const flip = left > u.over.clientWidth / 2;
    tip.style.left = flip ? "" : `${left + 14}px`;
    tip.style.right = flip ? `${u.over.clientWidth - left + 14}px` : "";
    tip.style.top = `${Math.max(0, top - 10)}px`;
  },

  // The hovered cell: planner, λ, ρ, ρ_plan, f, n, each metric ± its standard error (Hoeffding radius).
  describe(s, p) {
    if (p.cell === null) {
      return `<b>${s.label}</b><br>λ ${p.lam} · ρ ${this.reference.rho}<br>success ${fmt(p.y, 3)} ± ${fmt(p.ye, 3)}` +
        `<br>hard brakes/km ${fmt(p.x, 3)} ± ${fmt(p.xe, 3)}`;
    }
    const c = p.stats;
    const rows = FIELD_COLUMNS.map(([k, name, se]) => `${name} ${fmt(c[k], 3)} ± ${fmt(c[se], 3)}`);
    rows.push(`Hoeffding 68 % radius ${fmt(c.hoeffding_68, 3)}`);
    return `<b>${s.label}</b> · job ${p.job} · cell ${c.cell}<br>λ ${c.lam} · ρ ${c.rho_sim} · ρ_plan ${c.rho_plan} · ` +
      `f ${c.expansion} · n ${c.n}<br>${rows.join("<br>")}<br><span class="muted">click: its episodes</span>`;
  },

  click() {
    const h = this.hover;
    if (!h || h.point.cell === null) return;
    if (h.point.job === this.job) { if (this.onPick) this.onPick(h.point.cell); }
    else location.hash = `#/jobs/${h.point.job}`;
  },
};
