// Figures to export from the inspector (issue 29 item 4): the scene as shown (tree, values, beliefs, key) and the
// time-series panel, each as SVG (svg_context.js records the same drawing) or PNG at print resolution.
import { drawScene } from "./scene_canvas.js";
import { SvgContext } from "./svg_context.js";
import { BRAKE_COLOR, SERIES } from "./timeseries.js";

const PRINT_SCALE = 4; // PNG pixels per CSS pixel: a 1200 px wide scene is 4800 px, 300 dpi over 16 in
const TS_SIZE = { width: 900, height: 520 }; // the time-series figure, CSS px
const TS_PANELS = SERIES.map(([title, , colour, value]) => [title, value, colour]); // the time-series' own
const TS_PAD = 0.1; // each panel spans its values and this fraction of their range either side

function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 0);
}

// Draw with `draw(g, width, height)` into an SVG or a PNG of that CSS size; returns the Blob.
async function render(fmt, width, height, draw) {
  if (fmt === "svg") {
    const g = new SvgContext(width, height);
    draw(g, width, height, 1, document.createElement("canvas"));
    return new Blob([g.toString()], { type: "image/svg+xml" });
  }
  const canvas = document.createElement("canvas");
  canvas.width = width * PRINT_SCALE;
  canvas.height = height * PRINT_SCALE;
  draw(null, width, height, PRINT_SCALE, canvas);
  return new Promise((done) => canvas.toBlob(done, "image/png"));
}

// The scene on screen (same options, zoom and size) as `fmt` ("svg" or "png"); returns the Blob (and downloads it
// unless `save` is false).
export async function exportScene(screen, scene, opts, fmt, name, save = true) {
  const width = screen.clientWidth, height = screen.clientHeight;
  const blob = await render(fmt, width, height, (g, w, h, dpr, canvas) => {
    const ctx = g || canvas.getContext("2d");
    drawScene(canvas, scene, { ...opts, g: ctx, size: { width: w, height: h, dpr } });
  });
  if (save) download(blob, `${name}.${fmt}`);
  return blob;
}

// The time-series of the steps taken: one panel per series over the step, hard brakes as ticks, the step on
// screen dashed.
export async function exportTimeSeries(history, view, fmt, name, save = true) {
  const blob = await render(fmt, TS_SIZE.width, TS_SIZE.height, (g, w, h, dpr, canvas) => {
    const ctx = g || canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    drawTimeSeries(ctx, history, view, w, h);
  });
  if (save) download(blob, `${name}.${fmt}`);
  return blob;
}

function drawTimeSeries(g, history, view, W, H) {
  const left = 64, right = 16, top = 20, gap = 30, bottom = 34;
  const ph = (H - top - bottom - gap * (TS_PANELS.length - 1)) / TS_PANELS.length;
  g.fillStyle = "#ffffff";
  g.fillRect(0, 0, W, H);
  const n = Math.max(1, history.length - 1);
  const X = (k) => left + (W - left - right) * (k / n);
  g.font = "11px sans-serif";
  TS_PANELS.forEach(([title, f, color], p) => {
    const y0 = top + p * (ph + gap);
    const vals = history.map(f);
    const ok = vals.filter((v) => v !== null && Number.isFinite(v));
    const span = Math.max(...ok) - Math.min(...ok);
    const pad = ok.length ? span * TS_PAD || 1 : 1; // a flat series: a whole unit either side
    const lo = ok.length ? Math.min(...ok) - pad : 0, hi = ok.length ? Math.max(...ok) + pad : 1;
    const Y = (v) => y0 + ph - (ph * (v - lo)) / (hi - lo);
    g.strokeStyle = "#c8c8c8"; g.lineWidth = 1; g.setLineDash([]);
    g.strokeRect(left, y0, W - left - right, ph);
    g.fillStyle = "#333333";
    g.fillText(title, left, y0 - 5);
    g.fillText(hi.toPrecision(3), 4, y0 + 10);
    g.fillText(lo.toPrecision(3), 4, y0 + ph);
    g.strokeStyle = BRAKE_COLOR; g.lineWidth = 1.5;
    g.beginPath();
    history.forEach((h, k) => { if (h.hard_brakes > 0) { g.moveTo(X(k), y0); g.lineTo(X(k), y0 + 8); } });
    g.stroke();
    g.strokeStyle = color; g.lineWidth = 1.6;
    g.beginPath();
    let pen = false;
    vals.forEach((v, k) => {
      if (v === null || !Number.isFinite(v)) { pen = false; return; }
      if (pen) g.lineTo(X(k), Y(v)); else g.moveTo(X(k), Y(v));
      pen = true;
    });
    g.stroke();
    g.strokeStyle = "#555555"; g.lineWidth = 1; g.setLineDash([4, 3]);
    g.beginPath(); g.moveTo(X(view), y0); g.lineTo(X(view), y0 + ph); g.stroke();
    g.setLineDash([]);
  });
  g.fillStyle = "#333333";
  for (const k of [0, Math.round(n / 2), n]) g.fillText(String(k), X(k) - 4, H - bottom + 16);
  g.fillText("step", W / 2 - 12, H - 6);
}
