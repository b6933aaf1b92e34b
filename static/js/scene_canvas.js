// The top-down scene canvas, shared by the inspector and the compare page: road, tree and rollout segments in the
// ego-speed frame, value circles, cars with labels, belief particles (server/views/scene.py describes the arrays).
import { fmt, rgb } from "./dom.js";

const SEG_ROLLOUT_EGO = 2; // segment kinds 2 and 3 are rollouts (server/views/scene_tree.py)

// The scene's segments as typed arrays, from the compact form (base64, `segments`) or the plain lists.
export function segments(s) {
  if (s._seg) return s._seg;
  const seg = s.segments;
  const bytes = (b64) => Uint8Array.from(atob(b64), (ch) => ch.charCodeAt(0));
  if (seg) {
    s._seg = {
      n: seg.n, scale: seg.scale, points: new Int16Array(bytes(seg.points).buffer),
      color: bytes(seg.color), kind: new Int8Array(bytes(seg.kind).buffer),
    };
  } else {
    const n = (s.seg_points || []).length;
    s._seg = {
      n, scale: 1, points: Float32Array.from((s.seg_points || []).flat(2)),
      color: Uint8Array.from((s.seg_color || []).flat()), kind: Int8Array.from(s.seg_kind || []),
    };
  }
  return s._seg;
}

const SY = 9; // px per metre across the road at zoom 1 (lanes are 4 m)
const ROAD_MID_M = 6; // metres across the road of its middle (lane 1's centre is 0, the edges -2 and 14)
const EGO_X_M = 50; // the ego's position in the section (the scene's horizontal centre at zoom 1)
const SPREAD_PX = 7;
const STRIP_MIN_PX = 56; // a car's particle strip is at least this wide // value circles on one spot fan out on rings this far apart
const DEFAULT_VIEW = { zoom: 1, panX: 0, panY: 0 };

// Draw scene `s` on `canvas`. opts: range (m), view ({zoom, panX, panY}: a zoom factor and the pan in metres,
// scene_zoom.js), showTree, showRollouts, showParticles, valueDepth (value circles down to this depth, 0: the
// root's children), picked (value circle index), nodeCars ([{x, ym, v}]), empty (the message without a scene).
// Returns the segments drawn, the value circles' pixel positions ([x, y, index]) for picking, the cars' boxes
// ([x0, y0, x1, y1, slot index]) for hovering, and the frame (metres to pixels) for zooming.
export function drawScene(canvas, s, opts) {
  const cssW = canvas.clientWidth || 1100;
  const dpr = window.devicePixelRatio || 1;
  const view = opts.view || DEFAULT_VIEW;
  const sy = SY * view.zoom;
  const H = 16 * SY + 70;
  canvas.width = Math.round(cssW * dpr);
  canvas.height = Math.round(H * dpr);
  canvas.style.height = H + "px";
  const g = canvas.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.fillStyle = "#24262b";
  g.fillRect(0, 0, cssW, H);
  const range = opts.range / view.zoom;
  const xmin = EGO_X_M + view.panX - range / 2;
  const sx = cssW / range;
  const yMid = H - 30 - ROAD_MID_M * SY; // the road's middle in px at zoom 1
  const y0 = ROAD_MID_M + view.panY; // metres across the road at yMid
  const frame = { xmin, sx, yMid, y0, sy, cssW, H };
  const X = (x) => (x - xmin) * sx;
  const Y = (y) => yMid - (y - y0) * sy;
  // Road.
  const lanes = 4;
  g.fillStyle = "#3a3c42";
  g.fillRect(0, Y(lanes * 4 - 2), cssW, lanes * 4 * sy);
  g.fillStyle = "rgba(70,140,70,0.25)";
  g.fillRect(0, Y(14), cssW, 4 * sy);
  g.fillStyle = "#9aa1ab";
  g.font = "11px sans-serif";
  g.fillText("target lane", 6, Y(12) - 8);
  g.strokeStyle = "#e6e6e6";
  g.lineWidth = 2;
  for (const yy of [-2, 14]) {
    g.beginPath(); g.moveTo(0, Y(yy)); g.lineTo(cssW, Y(yy)); g.stroke();
  }
  // Section bounds (0 and 100 m).
  g.strokeStyle = "rgba(255,255,255,0.12)";
  g.lineWidth = 1;
  g.setLineDash([2, 4]);
  for (const xx of [0, 100]) { g.beginPath(); g.moveTo(X(xx), Y(14)); g.lineTo(X(xx), Y(-2)); g.stroke(); }
  g.setLineDash([]);
  if (!s) {
    g.fillStyle = "#9aa1ab";
    g.font = "14px sans-serif";
    g.fillText(opts.empty || "Create an episode to see the scene.", 20, 30);
    return { drawn: 0, hits: [], cars: [], frame };
  }
  g.strokeStyle = "#e6e6e6";
  g.lineWidth = 1.5;
  g.beginPath();
  for (const d of s.lane_dashes) { g.moveTo(X(d[0][0]), Y(d[0][1])); g.lineTo(X(d[1][0]), Y(d[1][1])); }
  g.stroke();
  // Tree and rollouts (batched by colour).
  const showTree = opts.showTree, showRoll = opts.showRollouts;
  let drawn = 0;
  if (showTree || showRoll) {
    // The two toggles are independent: "tree" draws the tree's lines and value circles, "rollouts" the rollouts.
    const seg = segments(s);
    const batches = new Map();
    for (let i = 0; i < seg.n; i++) {
      const rollout = seg.kind[i] >= SEG_ROLLOUT_EGO;
      if (rollout ? !showRoll : !showTree) continue;
      const c = [seg.color[3 * i], seg.color[3 * i + 1], seg.color[3 * i + 2]];
      const key = (rollout ? "r" : "t") + c.join(",");
      let b = batches.get(key);
      if (!b) { b = { color: c, rollout, segs: [] }; batches.set(key, b); }
      b.segs.push(i);
    }
    for (const pass of [true, false]) {
      for (const b of batches.values()) {
        if (b.rollout !== pass) continue;
        g.strokeStyle = rgb(b.color, b.rollout ? 0.35 : 0.95);
        g.lineWidth = b.rollout ? 1 : 1.6;
        g.beginPath();
        const P = seg.points, k = seg.scale;
        for (const i of b.segs) {
          g.moveTo(X(P[4 * i] * k), Y(P[4 * i + 1] * k));
          g.lineTo(X(P[4 * i + 2] * k), Y(P[4 * i + 3] * k));
        }
        g.stroke();
        drawn += b.segs.length;
      }
    }
    // Where the tree was planned (the previous state).
    if (s.tree_from_previous) {
      g.setLineDash([3, 3]);
      g.strokeStyle = "rgba(255,255,255,0.6)";
      g.lineWidth = 1;
      for (const c of s.ghost_center) g.strokeRect(X(c[0] - 2), Y(c[1] + 1), 4 * sx, 2 * sy);
      g.setLineDash([]);
    }
  }
  // Value circles at ego action nodes, under the cars so they never cover a car or its label.
  const hits = showTree ? valueSpots(s, X, Y, opts.valueDepth ?? 0) : [];
  for (const [hx, hy, i] of hits) {
    {
      if (opts.picked === i) {
        g.beginPath(); g.arc(hx, hy, 7, 0, 2 * Math.PI); g.strokeStyle = "#ffffff"; g.lineWidth = 2; g.stroke();
      }
      g.beginPath();
      g.arc(hx, hy, 3.5, 0, 2 * Math.PI);
      g.fillStyle = rgb(s.value_color[i]);
      g.fill();
      g.strokeStyle = "rgba(0,0,0,0.7)";
      g.lineWidth = 1;
      g.stroke();
    }
  }
  // Cars, each labelled on a dark plate so the text reads over lane marks and tree lines.
  g.font = "11px sans-serif";
  const cars = [];
  for (let i = 0; i < s.car_slot.length; i++) {
    const [cx, cy] = s.car_center[i];
    const [l, w] = s.car_size[i];
    g.fillStyle = rgb(s.car_color[i]);
    g.fillRect(X(cx - l / 2), Y(cy + w / 2), l * sx, w * sy);
    g.strokeStyle = "rgba(0,0,0,0.6)";
    g.lineWidth = 1;
    g.strokeRect(X(cx - l / 2), Y(cy + w / 2), l * sx, w * sy);
    cars.push([X(cx - l / 2), Y(cy + w / 2), X(cx + l / 2), Y(cy - w / 2), i]);
  }
  // Labels below the car, speeds in a second line, so neither overlaps the car labels of the next lane.
  for (let i = 0; i < s.car_slot.length; i++) {
    const [cx, cy] = s.car_center[i];
    const [l, w] = s.car_size[i];
    const text = `${s.car_label[i]} ${fmt(s.car_speed[i], 1)}`;
    const tx = X(cx - l / 2), ty = Y(cy - w / 2) + 12;
    g.fillStyle = "rgba(16,18,21,0.85)";
    g.fillRect(tx - 2, ty - 10, g.measureText(text).width + 4, 13);
    g.fillStyle = "#f4f4f4";
    g.fillText(text, tx, ty);
  }
  // Belief particles along each car, the true value as a white tick; the full belief of a car shows on hover
  // (inspector.js).
  if (opts.showParticles) {
    // The strip spans the car's length, or STRIP_MIN_PX when the car is drawn shorter (the default 260 m range
    // draws a 4 m car 17 px long: too short to tell particles apart).
    const ps = s.particles || {};
    const slotOf = new Map((s.car_slot || []).map((slot, i) => [slot, i]));
    const strip = (slot, agg, py) => {
      const i = slotOf.get(slot);
      if (i === undefined) return null;
      const [cx] = s.car_center[i];
      const width = Math.max(s.car_size[i][0] * sx, STRIP_MIN_PX);
      return [X(cx) + (agg - 0.5) * width, Y(py)];
    };
    for (let i = 0; i < s.part_points2.length; i++) {
      const at = ps.slot ? strip(ps.slot[i], ps.agg[i], s.part_points2[i][1]) : null;
      const [x, y] = at || [X(s.part_points2[i][0]), Y(s.part_points2[i][1])];
      g.fillStyle = rgb(s.part_color[i], 0.85);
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
  // Caption: two lines when one does not fit the canvas (e.g. at 800 px).
  g.fillStyle = "#c8ccd2";
  g.font = "12px sans-serif";
  const dropped = s.segments_dropped ? ` (${s.segments_dropped} more not drawn: the cap)` : "";
  const what = s.n_nodes
    ? `tree of the decision at step ${s.tree_from_previous ? s.step - 1 : s.step}: ${s.n_nodes} nodes, ` +
      `${s.n_rollouts} rollouts drawn, ${drawn} segments${dropped}`
    : (s.has_tree === false && s.step > 0 ? "tree not kept for this step (only the latest are)"
      : "no tree (the heuristic does not search, or no step yet)");
  const where = `step ${s.step} · t = ${fmt(s.time, 2)} s · distance ${fmt(s.distance, 0)} m`;
  if (g.measureText(`${where} · ${what}`).width < cssW - 16) g.fillText(`${where} · ${what}`, 8, 16);
  else { g.fillText(where, 8, 14); g.fillText(what, 8, 28); }
  // The cars at a tree node the user picked: dashed outlines with their speeds.
  if (opts.nodeCars) {
    g.setLineDash([4, 3]);
    g.strokeStyle = "#ffd75e";
    g.fillStyle = "#ffd75e";
    g.lineWidth = 1.5;
    for (const c of opts.nodeCars) {
      const l = 4, w = 2;
      g.strokeRect(X(c.x - l / 2), Y(c.ym + w / 2), l * sx, w * sy);
      g.fillText(`${fmt(c.v, 1)}`, X(c.x + l / 2) + 3, Y(c.ym) + 4); // beside it: clear of the car labels below
    }
    g.setLineDash([]);
  }
  canvas.dataset.segments = String(drawn);
  canvas.dataset.values = String(hits.length);
  canvas.dataset.step = String(s.step);
  canvas.dataset.zoom = String(view.zoom);
  return { drawn, hits, cars, frame };
}

// The value circles down to `maxDepth` as [x, y, index] in px: circles that fall on one spot (the same action
// from the same ego position, at several depths) fan out on rings around it, deeper nodes on outer rings, so
// each can be seen and picked (issue 21 item 5).
function valueSpots(s, X, Y, maxDepth) {
  const spots = new Map();
  for (let i = 0; i < s.value_points.length; i++) {
    if (s.value_depth[i] > maxDepth) continue;
    const [vx, vy] = s.value_points[i];
    const x = X(vx), y = Y(vy);
    const key = `${Math.round(x / SPREAD_PX)},${Math.round(y / SPREAD_PX)}`;
    if (!spots.has(key)) spots.set(key, []);
    spots.get(key).push([x, y, i]);
  }
  const out = [];
  for (const group of spots.values()) {
    group.sort((a, b) => s.value_depth[a[2]] - s.value_depth[b[2]]);
    const [x0, y0] = group[0];
    out.push(group[0]);
    let k = 1;
    for (let ring = 1; k < group.length; ring++) {
      const slots = 6 * ring;
      for (let j = 0; j < slots && k < group.length; j++, k++) {
        const a = (2 * Math.PI * j) / slots;
        out.push([x0 + ring * SPREAD_PX * Math.cos(a), y0 + ring * SPREAD_PX * Math.sin(a), group[k][2]]);
      }
    }
  }
  return out;
}
