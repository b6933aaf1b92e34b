// The top-down scene canvas, shared by the inspector and the compare page (issue 29 item 1, the paper's Figure 1):
// road, tree and rollout segments in the ego-speed frame, cars with placed labels, each car's belief as a glyph,
// the value circles on top (the root's children fanned out in front of the ego), a caption and a visual key
// (server/views/scene.py describes the arrays). The lanes always fill the height: the scene is exaggerated
// across the road (the factor is written on it) and zooms and pans along the road only.
//
// The drawing uses a small subset of the canvas 2-D API (rects, paths, arcs, text, dashes; no gradients,
// images or alpha state), so an SVG recorder (svg_context.js) can draw the same scene for export.
import { fmt, rgb, aggColor } from "./dom.js";

const SEG_ROLLOUT_EGO = 2; // segment kinds 2 and 3 are rollouts (server/views/scene_tree.py)
const DELTA_ESCAPE = -128; // a segment point delta too large for int8 (server/views/scene.py)
const WEIGHT_MAX = 255; // a tree edge's weight: its visits, the most visited edge of the tree at this (scene_tree.py)

// The scene's segments as typed arrays, from the compact form (base64, `segments`) or the plain lists.
export function segments(s) {
  if (s._seg) return s._seg;
  const seg = s.segments;
  const bytes = (b64) => { // a plain loop: Uint8Array.from with a callback costs ~20x more on a 12000-segment scene
    const str = atob(b64 || "");
    const out = new Uint8Array(str.length);
    for (let i = 0; i < str.length; i++) out[i] = str.charCodeAt(i);
    return out;
  };
  if (seg) {
    // Delta-coded (server/views/scene.py compact_segments): each x and y is the one before plus an int8 delta, or
    // plus the next int16 of `wide` where the delta reads DELTA_ESCAPE; an Int16Array sums with the server's wrap.
    const deltas = new Int8Array(bytes(seg.points).buffer);
    const wide = new Int16Array(bytes(seg.wide).buffer);
    const points = new Int16Array(deltas.length);
    for (let i = 0, w = 0; i < deltas.length; i++) {
      const d = deltas[i] === DELTA_ESCAPE ? wide[w++] : deltas[i];
      points[i] = (i >= 2 ? points[i - 2] : 0) + d;
    }
    s._seg = {
      n: seg.n, scale: seg.scale, points,
      color: bytes(seg.color), kind: new Int8Array(bytes(seg.kind).buffer), weight: bytes(seg.weight),
    };
  } else {
    const n = (s.seg_points || []).length;
    s._seg = {
      n, scale: 1, points: Float32Array.from((s.seg_points || []).flat(2)),
      color: Uint8Array.from((s.seg_color || []).flat()), kind: Int8Array.from(s.seg_kind || []),
      weight: Uint8Array.from(s.seg_weight || []),
    };
  }
  return s._seg;
}

// Layout (CSS px) and geometry (metres).
const VIEW_HEIGHT_FRACTION = 0.4; // the scene takes this share of the window's height ...
const MIN_CAR_PX = 16; // ... and never less than a car box this tall
const CAPTION_PX = 22; // the caption's band above the road
const KEY_PX = 38; // the visual key's band below it
const LANES = 4;
const LANE_M = 4;
const ROAD_BOTTOM_M = -LANE_M / 2; // lane 1's centre is y = 0
const ROAD_TOP_M = ROAD_BOTTOM_M + LANES * LANE_M;
const CAR_WIDTH_M = 2;
const EGO_X_M = 50; // the ego's position in the section (the scene's horizontal centre at zoom 1)
const SECTION_M = [0, 100];
const FONT = "11px sans-serif";
const TEXT_H = 13; // a label's box height
const PAD = 2; // around labels and glyphs
// The root's children, fanned out in front of the ego: one column per acceleration (brake first), one row per
// lateral move (left up), so a circle's place says its action.
const FAN_GAP_PX = 14;
const FAN_STEP_PX = 17;
const FAN_R_PX = 6.5;
const DEEP_R_PX = 4;
const SPREAD_PX = 9; // deeper value circles on one spot fan out on rings this far apart
// The belief glyph beside each car: a histogram of its particles' aggressiveness, the true value as a white tick.
const GLYPH_W = 40;
const GLYPH_H = 14;
const GLYPH_BINS = 8;
const STRIP_MIN_PX = 56; // on demand, a car's particle strip is at least this wide
// Tree edges: width and opacity grow with the visits of the edge (its weight); rollouts are faint.
const EDGE_WIDTHS = [1.0, 1.4, 2.0, 2.8]; // px by weight quartile (≥ 1: a thinner stroke is a hairline, whose overlapping
// segments add up where a stroke's do not)
const EDGE_ALPHAS = [0.15, 0.4, 0.75, 1.0]; // the least visited faint: many of them overlap along a lane's centre
const ROLLOUT_ALPHA = 0.22;
const ROLLOUT_COLOR = [200, 200, 200]; // the key's grey line
const ROLLOUT_WIDTH = 1.0;
const VALUE_STOPS = [[0, [230, 0, 40]], [0.5, [230, 200, 40]], [1, [0, 200, 40]]]; // server/views/scene_colors.py
const COLORBAR_STEPS = 24;
const ACTIONS = { lat: [-1, 0, 1, -1, 0, 1, -1, 0, 1, 0], acc: [-1, -1, -1, 0, 0, 0, 1, 1, 1, null] }; // core/params.py
const DEFAULT_VIEW = { zoom: 1, panX: 0 };
const BG = "#24262b";
const ROAD = "#3a3c42";
const TEXT = "#e3e6ea";
const MUTED = "#aab1bb";
const PLATE = "rgba(16,18,21,0.82)";
const EGO_OUTLINE = "#ffffff";
const CHOSEN = "#ffffff";
const PICKED = "#ffd75e";

// Red (low) → yellow → green (high), as the server's value_colors.
export function valueColor(t) {
  t = Math.min(1, Math.max(0, Number.isFinite(t) ? t : 0.5));
  const k = t < 0.5 ? 0 : 1;
  const [t0, c0] = VALUE_STOPS[k], [t1, c1] = VALUE_STOPS[k + 1];
  const u = (t - t0) / (t1 - t0);
  return c0.map((c, i) => Math.round(c + u * (c1[i] - c)));
}

// The CSS height of the scene in a window `innerHeight` tall: VIEW_HEIGHT_FRACTION of it, and tall enough for
// MIN_CAR_PX car boxes.
export function sceneHeight(innerHeight) {
  const road = (ROAD_TOP_M - ROAD_BOTTOM_M) * MIN_CAR_PX / CAR_WIDTH_M;
  return Math.max(Math.round(innerHeight * VIEW_HEIGHT_FRACTION), road + CAPTION_PX + KEY_PX);
}

const overlap = (a, b) => a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3];

// Draw scene `s` on `canvas`. opts: range (m), view ({zoom, panX}: a zoom factor and the pan in metres along the
// road, scene_zoom.js), showTree, showRollouts, showGlyphs, showParticles, valueDepth (deeper value circles
// down to this depth; the root's children always show), picked (value circle index), nodeCars ([{x, ym, v}]),
// empty (the message without a scene), size ({width, height, dpr}: draw at this size, e.g. for export; default:
// the canvas's width and sceneHeight), g (a 2-D context to draw with instead of the canvas's: the SVG export).
// Returns the segments drawn, the value circles ({x, y, i, color, r}) for picking, the cars' boxes ([x0, y0, x1,
// y1, car index]) for hovering, the labels' and glyphs' boxes ({box, text, car}), the labels left to the hover,
// and the frame (metres to pixels) for zooming.
export function drawScene(canvas, s, opts) {
  const size = opts.size || {};
  const cssW = size.width || canvas.clientWidth || 1100;
  const H = size.height || sceneHeight(window.innerHeight);
  const dpr = size.dpr || window.devicePixelRatio || 1;
  let g = opts.g;
  if (!g) {
    canvas.width = Math.round(cssW * dpr);
    canvas.height = Math.round(H * dpr);
    if (!opts.size) canvas.style.height = H + "px";
    g = canvas.getContext("2d");
  }
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  const view = opts.view || DEFAULT_VIEW;
  const range = opts.range / view.zoom;
  const xmin = EGO_X_M + view.panX - range / 2;
  const sx = cssW / range;
  const roadTop = CAPTION_PX, roadH = H - CAPTION_PX - KEY_PX;
  const sy = roadH / (ROAD_TOP_M - ROAD_BOTTOM_M);
  const exaggeration = sy / sx;
  const frame = { xmin, sx, cssW, H, sy, exaggeration };
  const X = (x) => (x - xmin) * sx;
  const Y = (y) => roadTop + (ROAD_TOP_M - y) * sy;
  g.fillStyle = BG;
  g.fillRect(0, 0, cssW, H);
  drawRoad(g, s, X, Y, cssW, sx, sy);
  const out = { drawn: 0, values: [], hits: [], cars: [], labels: [], hidden: [], frame };
  if (!s) {
    g.fillStyle = MUTED;
    g.font = "14px sans-serif";
    g.fillText(opts.empty || "Create an episode to see the scene.", 20, roadTop + 24);
    drawKey(g, null, cssW, H, exaggeration, opts);
    return out;
  }
  if (opts.showTree || opts.showRollouts) out.drawn = drawTree(g, s, X, Y, sx, sy, opts);
  // Cars: boxes coloured by their true aggressiveness, the ego green with a white outline.
  for (let i = 0; i < s.car_slot.length; i++) {
    const [cx, cy] = s.car_center[i];
    const [l, w] = s.car_size[i];
    const box = [X(cx - l / 2), Y(cy + w / 2), X(cx + l / 2), Y(cy - w / 2), i];
    g.fillStyle = rgb(s.car_color[i]);
    g.fillRect(box[0], box[1], box[2] - box[0], box[3] - box[1]);
    g.strokeStyle = s.car_slot[i] === 0 ? EGO_OUTLINE : "rgba(0,0,0,0.7)";
    g.lineWidth = s.car_slot[i] === 0 ? 1.5 : 1;
    g.strokeRect(box[0], box[1], box[2] - box[0], box[3] - box[1]);
    out.cars.push(box);
  }
  if (opts.showParticles) drawParticles(g, s, X, Y, sx);
  placeGlyphsAndLabels(g, s, out, opts.showGlyphs !== false && !opts.showParticles, cssW, roadTop, roadTop + roadH);
  if (opts.nodeCars) drawNodeCars(g, opts.nodeCars, X, Y, sx, sy);
  // The value circles last: above every line, car and label (issue 29 item 1).
  if (opts.showTree !== false) out.values = drawValues(g, s, X, Y, opts);
  out.hits = out.values.map((v) => [v.x, v.y, v.i]);
  drawCaption(g, s, out.drawn, cssW);
  drawKey(g, out.values, cssW, H, exaggeration, opts);
  canvas.dataset.segments = String(out.drawn);
  canvas.dataset.values = String(out.values.length);
  canvas.dataset.step = String(s.step);
  canvas.dataset.zoom = String(view.zoom);
  canvas.dataset.exaggeration = exaggeration.toFixed(2);
  return out;
}

function drawRoad(g, s, X, Y, cssW, sx, sy) {
  g.fillStyle = ROAD;
  g.fillRect(0, Y(ROAD_TOP_M), cssW, (ROAD_TOP_M - ROAD_BOTTOM_M) * sy);
  g.fillStyle = "rgba(70,140,70,0.22)"; // the target lane (lane 4)
  g.fillRect(0, Y(ROAD_TOP_M), cssW, LANE_M * sy);
  g.strokeStyle = "#e6e6e6";
  g.lineWidth = 2;
  g.beginPath();
  for (const yy of [ROAD_BOTTOM_M, ROAD_TOP_M]) { g.moveTo(0, Y(yy)); g.lineTo(cssW, Y(yy)); }
  g.stroke();
  g.strokeStyle = "rgba(255,255,255,0.14)"; // the section's bounds (0 and 100 m)
  g.lineWidth = 1;
  g.setLineDash([2, 4]);
  g.beginPath();
  for (const xx of SECTION_M) { g.moveTo(X(xx), Y(ROAD_TOP_M)); g.lineTo(X(xx), Y(ROAD_BOTTOM_M)); }
  g.stroke();
  g.setLineDash([]);
  if (!s) return;
  g.strokeStyle = "rgba(230,230,230,0.55)"; // lane lines: thin, so cars and the tree dominate
  g.lineWidth = 1;
  g.beginPath();
  for (const d of s.lane_dashes) { g.moveTo(X(d[0][0]), Y(d[0][1])); g.lineTo(X(d[1][0]), Y(d[1][1])); }
  g.stroke();
  g.fillStyle = "rgba(200,230,200,0.7)";
  g.font = FONT;
  g.fillText("target lane", 6, Y(ROAD_TOP_M) + TEXT_H);
}

// Tree edges batched by colour and weight quartile (wider and more opaque with visits), rollouts faint beneath.
function drawTree(g, s, X, Y, sx, sy, opts) {
  const seg = segments(s);
  let drawn = 0;
  const P = seg.points, k = seg.scale;
  for (const b of treeBatches(s, seg, opts)) {
    g.strokeStyle = rgb(b.color, b.q < 0 ? ROLLOUT_ALPHA : EDGE_ALPHAS[b.q]);
    g.lineWidth = b.q < 0 ? ROLLOUT_WIDTH : EDGE_WIDTHS[b.q];
    g.beginPath();
    for (const i of b.segs) {
      g.moveTo(X(P[4 * i] * k), Y(P[4 * i + 1] * k));
      g.lineTo(X(P[4 * i + 2] * k), Y(P[4 * i + 3] * k));
    }
    const L = b.lines;
    for (let j = 0; j < L.length; j += 3) { g.moveTo(X(L[j]), Y(L[j + 2])); g.lineTo(X(L[j + 1]), Y(L[j + 2])); }
    g.stroke();
    drawn += b.n;
  }
  if (s.tree_from_previous && opts.showTree) { // where the tree was planned (the previous state)
    g.setLineDash([3, 3]);
    g.strokeStyle = "rgba(255,255,255,0.6)";
    g.lineWidth = 1;
    for (const c of s.ghost_center) g.strokeRect(X(c[0] - 2), Y(c[1] + CAR_WIDTH_M / 2), 4 * sx, CAR_WIDTH_M * sy);
    g.setLineDash([]);
  }
  return drawn;
}

// The segments to draw grouped into batches of one colour and weight quartile, in drawing order (rollouts, then
// light edges, heavy on top); kept on the scene per choice of tree and rollouts, as its decoded segments are.
function treeBatches(s, seg, opts) {
  const memo = (s._batches = s._batches || {});
  const which = `${!!opts.showTree}/${!!opts.showRollouts}`;
  if (memo[which]) return memo[which];
  const batches = new Map();
  for (let i = 0; i < seg.n; i++) {
    const rollout = seg.kind[i] >= SEG_ROLLOUT_EGO;
    if (rollout ? !opts.showRollouts : !opts.showTree) continue;
    const q = rollout ? -1 : Math.min(EDGE_WIDTHS.length - 1, Math.floor((seg.weight[i] || 0) / (WEIGHT_MAX + 1) * EDGE_WIDTHS.length));
    // Every rollout in one batch of one colour: one stroke, so the many that run along a lane's centre do not add
    // up to a bright line that reads as a lane marking (a stroke covers each pixel once).
    const color = rollout ? ROLLOUT_COLOR : [seg.color[3 * i], seg.color[3 * i + 1], seg.color[3 * i + 2]];
    const key = `${q}:${color}`;
    let b = batches.get(key);
    if (!b) { b = { color, q, segs: [] }; batches.set(key, b); }
    b.segs.push(i);
  }
  for (const b of batches.values()) Object.assign(b, mergeAlongLanes(seg, b.segs));
  memo[which] = [...batches.values()].sort((a, b) => a.q - b.q);
  return memo[which];
}

// A batch's segments that run along the road at one lateral position (most of them: cars keep their lane) merged
// into their union, one line per stretch, so a pixel that many of them cross is drawn once and a lane's centre
// does not build up a bright line that reads as a lane marking (the canvas blends every segment of a thin stroke on
// its own). Returns the other segments' indices, the merged lines ([x0, x1, y] in metres) and the count drawn.
function mergeAlongLanes(seg, idx) {
  const P = seg.points, k = seg.scale;
  const rows = new Map(); // lateral position -> [x0, x1] intervals
  const segs = [];
  for (const i of idx) {
    if (P[4 * i + 1] !== P[4 * i + 3]) { segs.push(i); continue; }
    const a = P[4 * i] * k, z = P[4 * i + 2] * k;
    const row = rows.get(P[4 * i + 1]) || [];
    row.push(a < z ? [a, z] : [z, a]);
    rows.set(P[4 * i + 1], row);
  }
  const lines = [];
  for (const [y, row] of rows) {
    row.sort((u, v) => u[0] - v[0]);
    let [lo, hi] = row[0];
    for (const [a, z] of row.slice(1)) {
      if (a <= hi) { hi = Math.max(hi, z); continue; }
      lines.push(lo, hi, y * k);
      [lo, hi] = [a, z];
    }
    lines.push(lo, hi, y * k);
  }
  return { segs, lines, n: idx.length };
}

// Each tracked car's belief as a histogram of its particles' aggressiveness over the car (timid left,
// aggressive right), the true value a white tick; then each car's label (id and speed) below the car, or beside
// it. A glyph or label that would overlap one already placed (or leave the road) is not drawn: hovering the car
// shows it (out.hidden lists the cars whose label is left to the hover).
function placeGlyphsAndLabels(g, s, out, showGlyphs, cssW, top, bottom) {
  const placed = [];
  const free = (box) => box[0] >= 0 && box[2] <= cssW && box[1] >= top && box[3] <= bottom &&
    !placed.some((p) => overlap(p, box)) && !out.cars.some((c) => overlap(c, box));
  const order = out.cars.map((c) => c[4]).sort((a, b) => // the ego first, then by distance from it
    Math.abs(s.car_center[a][0] - s.car_center[0][0]) - Math.abs(s.car_center[b][0] - s.car_center[0][0]));
  const ps = s.particles || {};
  if (showGlyphs && ps.slot && ps.slot.length) {
    const bySlot = new Map();
    ps.slot.forEach((slot, j) => {
      if (!bySlot.has(slot)) bySlot.set(slot, new Array(GLYPH_BINS).fill(0));
      bySlot.get(slot)[Math.min(GLYPH_BINS - 1, Math.floor(ps.agg[j] * GLYPH_BINS))] += ps.weight ? ps.weight[j] : 1;
    });
    const truth = new Map((ps.car_slot || []).map((slot, k) => [slot, ps.car_true[k]]));
    for (const i of order) {
      const hist = bySlot.get(s.car_slot[i]);
      if (!hist) continue;
      const [x0, y0, x1] = out.cars[i];
      const cx = (x0 + x1) / 2;
      const spots = [cx - GLYPH_W / 2, x0 - GLYPH_W - PAD, x1 + PAD].map((gx) => [gx, y0 - GLYPH_H - PAD, gx + GLYPH_W, y0 - PAD]);
      const box = spots.find(free);
      if (!box) continue;
      placed.push(box);
      drawGlyph(g, box, hist, truth.get(s.car_slot[i]));
      out.labels.push({ box, text: "belief", car: s.car_id[i] });
    }
  }
  g.font = FONT;
  for (const i of order) {
    const text = `${s.car_label[i]} ${fmt(s.car_speed[i], 1)}`;
    const w = g.measureText(text).width + 2 * PAD;
    const [x0, , x1, y1] = out.cars[i];
    const cy = (out.cars[i][1] + y1) / 2;
    const spots = [
      [x0, y1 + PAD], [(x0 + x1) / 2 - w / 2, y1 + PAD], [x1 - w, y1 + PAD], // below the car
      [x1 + PAD, cy - TEXT_H / 2], [x0 - w - PAD, cy - TEXT_H / 2], // beside it
    ].map(([bx, by]) => [bx, by, bx + w, by + TEXT_H]);
    const box = spots.find(free);
    if (!box) { out.hidden.push(s.car_id[i]); continue; }
    placed.push(box);
    g.fillStyle = PLATE;
    g.fillRect(box[0], box[1], box[2] - box[0], TEXT_H);
    g.fillStyle = s.car_slot[i] === 0 ? "#9ff0b4" : TEXT;
    g.fillText(text, box[0] + PAD, box[3] - 3);
    out.labels.push({ box, text, car: s.car_id[i] });
  }
}

function drawGlyph(g, box, hist, truth) {
  const [x0, y0] = box;
  g.fillStyle = PLATE;
  g.fillRect(x0, y0, GLYPH_W, GLYPH_H);
  const top = Math.max(...hist, 1e-9);
  const bw = GLYPH_W / GLYPH_BINS;
  hist.forEach((h, k) => {
    const bh = (GLYPH_H - 2) * h / top;
    g.fillStyle = rgb(aggColor((k + 0.5) / GLYPH_BINS));
    g.fillRect(x0 + k * bw + 0.5, y0 + GLYPH_H - 1 - bh, bw - 1, bh);
  });
  if (truth !== null && truth !== undefined && Number.isFinite(truth)) {
    const tx = x0 + truth * GLYPH_W;
    g.strokeStyle = "#ffffff";
    g.lineWidth = 2;
    g.beginPath(); g.moveTo(tx, y0 - 1); g.lineTo(tx, y0 + GLYPH_H + 1); g.stroke();
  }
}

// Belief particles along each car (on demand), the true value as a white tick.
function drawParticles(g, s, X, Y, sx) {
  const ps = s.particles || {};
  const slotOf = new Map((s.car_slot || []).map((slot, i) => [slot, i]));
  const strip = (slot, agg, py) => {
    const i = slotOf.get(slot);
    if (i === undefined) return null;
    const width = Math.max(s.car_size[i][0] * sx, STRIP_MIN_PX);
    return [X(s.car_center[i][0]) + (agg - 0.5) * width, Y(py)];
  };
  for (let i = 0; i < s.part_points2.length; i++) {
    const at = ps.slot ? strip(ps.slot[i], ps.agg[i], s.part_points2[i][1]) : null;
    const [x, y] = at || [X(s.part_points2[i][0]), Y(s.part_points2[i][1])];
    g.fillStyle = rgb(ps.agg ? aggColor(ps.agg[i]) : s.part_color[i], 0.85);
    g.fillRect(x - 2, y - 2, 4, 4);
  }
  g.strokeStyle = "#ffffff";
  g.lineWidth = 1.5;
  s.true_points2.forEach(([tx, ty], k) => {
    const truth = ps.car_true ? ps.car_true[k] : null;
    const at = truth !== null && truth !== undefined ? strip(ps.car_slot[k], truth, ty) : null;
    const [x, y] = at || [X(tx), Y(ty)];
    g.beginPath(); g.moveTo(x, y - 6); g.lineTo(x, y + 6); g.stroke();
  });
}

function drawNodeCars(g, cars, X, Y, sx, sy) {
  g.setLineDash([4, 3]);
  g.strokeStyle = PICKED;
  g.fillStyle = PICKED;
  g.lineWidth = 1.5;
  g.font = FONT;
  for (const c of cars) {
    const l = 4, w = CAR_WIDTH_M;
    g.strokeRect(X(c.x - l / 2), Y(c.ym + w / 2), l * sx, w * sy);
    g.fillText(`${fmt(c.v, 1)}`, X(c.x + l / 2) + 3, Y(c.ym) + 4);
  }
  g.setLineDash([]);
}

// The value circles: the root's children fanned out in front of the ego (always), deeper action nodes down to
// opts.valueDepth at their place in the tree (fanned out on rings where they fall on one spot). One colour scale
// over the circles drawn (the key's colour bar shows its range); the chosen action ringed white, the picked one
// yellow. Returns [{x, y, i, color, r}].
function drawValues(g, s, X, Y, opts) {
  const n = (s.value_points || []).length;
  const maxDepth = opts.valueDepth ?? 0;
  const shown = [];
  for (let i = 0; i < n; i++) if (s.value_depth[i] <= maxDepth && s.value[i] !== null) shown.push(i);
  if (!shown.length) return [];
  const vals = shown.map((i) => s.value[i]);
  const lo = Math.min(...vals), hi = Math.max(...vals);
  const t = (v) => (hi > lo ? (v - lo) / (hi - lo) : 0.5);
  const marks = [];
  // Deeper nodes first (beneath the fan).
  const deep = shown.filter((i) => s.value_depth[i] > 0);
  const spots = new Map();
  for (const i of deep) {
    const x = X(s.value_points[i][0]), y = Y(s.value_points[i][1]);
    const key = `${Math.round(x / SPREAD_PX)},${Math.round(y / SPREAD_PX)}`;
    if (!spots.has(key)) spots.set(key, []);
    spots.get(key).push([x, y, i]);
  }
  for (const group of spots.values()) {
    group.sort((a, b) => s.value_depth[a[2]] - s.value_depth[b[2]]);
    const [x0, y0] = group[0];
    marks.push({ x: x0, y: y0, i: group[0][2], r: DEEP_R_PX });
    for (let k = 1, ring = 1; k < group.length; ring++) {
      const slots = 6 * ring;
      for (let j = 0; j < slots && k < group.length; j++, k++) {
        const a = (2 * Math.PI * j) / slots;
        marks.push({ x: x0 + ring * SPREAD_PX * Math.cos(a), y: y0 + ring * SPREAD_PX * Math.sin(a), i: group[k][2], r: DEEP_R_PX });
      }
    }
  }
  // The root's children in front of the ego (car index 0): column by acceleration (brake first), row by lateral.
  const root = shown.filter((i) => s.value_depth[i] === 0);
  if (root.length && s.car_slot[0] === 0) {
    const [ex, ey] = s.car_center[0];
    const x0 = X(ex + s.car_size[0][0] / 2) + FAN_GAP_PX, y0 = Y(ey);
    const cols = [];
    for (const i of root) {
      const a = s.value_action[i];
      const col = ACTIONS.acc[a] === null ? 0 : ACTIONS.acc[a] + 2;
      cols.push(col);
      marks.push({ x: x0 + col * FAN_STEP_PX, y: y0 - ACTIONS.lat[a] * FAN_STEP_PX, i, r: FAN_R_PX, root: true });
    }
    const fan = marks.filter((m) => m.root);
    const xs = fan.map((m) => m.x), ys = fan.map((m) => m.y), m = FAN_R_PX + 3;
    g.fillStyle = PLATE; // a plate under the fan so it reads over the tree's lines
    g.fillRect(Math.min(...xs) - m, Math.min(...ys) - m, Math.max(...xs) - Math.min(...xs) + 2 * m, Math.max(...ys) - Math.min(...ys) + 2 * m);
    g.strokeStyle = "rgba(255,255,255,0.5)";
    g.lineWidth = 1;
    g.beginPath(); g.moveTo(x0 - FAN_GAP_PX, y0); g.lineTo(Math.min(...xs) - m, y0); g.stroke();
  }
  for (const mk of marks) {
    mk.color = valueColor(t(s.value[mk.i]));
    const chosen = mk.root && s.value_action[mk.i] === s.action;
    if (chosen || opts.picked === mk.i) {
      g.beginPath(); g.arc(mk.x, mk.y, mk.r + 3, 0, 2 * Math.PI);
      g.strokeStyle = opts.picked === mk.i ? PICKED : CHOSEN; g.lineWidth = 2; g.stroke();
    }
    g.beginPath();
    g.arc(mk.x, mk.y, mk.r, 0, 2 * Math.PI);
    g.fillStyle = rgb(mk.color);
    g.fill();
    g.strokeStyle = "rgba(0,0,0,0.8)";
    g.lineWidth = 1;
    g.stroke();
  }
  marks.lo = lo;
  marks.hi = hi;
  return marks;
}

function drawCaption(g, s, drawn, cssW) {
  g.fillStyle = "#c8ccd2";
  g.font = "12px sans-serif";
  const dropped = s.segments_dropped ? ` (${s.segments_dropped} more not drawn: the cap)` : "";
  const what = s.n_nodes
    ? `tree of the decision at step ${s.tree_from_previous ? s.step - 1 : s.step}: ${s.n_nodes} nodes, ` +
      `${s.n_rollouts} rollouts, ${drawn} segments${dropped}` + (s.action_name ? ` · chose ${s.action_name}` : "")
    : (s.has_tree === false && s.step > 0 ? "tree not kept for this step (only the latest are)"
      : "no tree (the heuristic does not search, or no step yet)");
  let text = `step ${s.step} · t = ${fmt(s.time, 2)} s · ${fmt(s.distance, 0)} m · ${what}`;
  while (g.measureText(text).width > cssW - 16 && text.length > 10) text = text.slice(0, -2);
  g.fillText(text, 8, 15);
}

// The visual key below the road: swatches and colour bars, the value scale's range and the exaggeration.
function drawKey(g, values, cssW, H, exaggeration, opts) {
  const y = H - KEY_PX + 6, row = 16;
  g.font = FONT;
  let x = 8;
  const label = (text, yy = y + 10) => { // a text that does not fit what is left of the row is left out
    const w = g.measureText(text).width;
    if (x + w > cssW - 4) return;
    g.fillStyle = MUTED; g.fillText(text, x, yy); x += w + 14;
  };
  const bar = (color, w = 60) => {
    for (let k = 0; k < COLORBAR_STEPS; k++) {
      g.fillStyle = rgb(color(k / (COLORBAR_STEPS - 1)));
      g.fillRect(x + (k * w) / COLORBAR_STEPS, y + 1, w / COLORBAR_STEPS + 0.5, 10);
    }
    x += w + 4;
  };
  g.fillStyle = "rgb(40,200,80)"; g.fillRect(x, y + 1, 18, 10);
  g.strokeStyle = EGO_OUTLINE; g.lineWidth = 1; g.strokeRect(x, y + 1, 18, 10); x += 22;
  label("ego");
  label("timid"); x -= 10; bar(aggColor); label("aggressive (true, cars)");
  g.strokeStyle = "#ffffff"; g.lineWidth = 2.8; g.beginPath(); g.moveTo(x, y + 6); g.lineTo(x + 22, y + 6); g.stroke();
  x += 26;
  label("tree (width: visits)");
  g.strokeStyle = rgb([255, 255, 255], ROLLOUT_ALPHA * 2); g.lineWidth = ROLLOUT_WIDTH;
  g.beginPath(); g.moveTo(x, y + 6); g.lineTo(x + 22, y + 6); g.stroke(); x += 26;
  label("rollouts");
  const has = values && values.length;
  label(has ? `value ${fmt(values.lo, 2)}` : "value low"); x -= 10; bar(valueColor); label(has ? fmt(values.hi, 2) : "high");
  g.beginPath(); g.arc(x + 6, y + 6, 5, 0, 2 * Math.PI); g.strokeStyle = CHOSEN; g.lineWidth = 2; g.stroke(); x += 16;
  label("chosen");
  // Second row: the belief glyph, the exaggeration, the controls.
  x = 8;
  const y2 = y + row;
  if (opts.showGlyphs !== false && !opts.showParticles) {
    drawGlyph(g, [x, y2, x + GLYPH_W, y2 + GLYPH_H], [1, 2, 4, 3, 2, 1, 0, 0], 0.3);
    x += GLYPH_W + 6;
    label("belief: the particles' aggressiveness, timid → aggressive; tick: true value", y2 + 10);
  }
  label(`across the road ×${fmt(exaggeration, 1)} (lanes ${LANE_M} m)`, y2 + 10);
  label("wheel: zoom · drag: pan (along the road) · hover a car · click a circle", y2 + 10);
}
