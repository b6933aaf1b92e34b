// lanechange browser UI: plain JavaScript, no build step, no external assets.
// Pages (hash routes): #/inspector, #/jobs, #/jobs/<id>.  Everything goes through the HTTP API of server/.
"use strict";

const $ = (sel, root = document) => root.querySelector(sel);
const $$ = (sel, root = document) => Array.from(root.querySelectorAll(sel));
const fmt = (v, d = 2) => (v === null || v === undefined || Number.isNaN(v) ? "–" : Number(v).toFixed(d));

// ------------------------------------------------------------------------------------------------ API helpers
class ApiError extends Error {
  constructor(status, body) {
    super((body && body.detail) || `HTTP ${status}`);
    this.status = status;
    this.body = body || {};
    this.errors = (body && body.errors) || [];
  }
}

async function api(method, path, body) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const res = await fetch(path, opts);
  const text = await res.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = { detail: text }; }
  if (!res.ok) throw new ApiError(res.status, data);
  return data;
}

function clearErrors(form) {
  $$("[data-error-for]", form).forEach((el) => { el.textContent = ""; });
  $$(".invalid", form).forEach((el) => el.classList.remove("invalid"));
}

// Show the API's messages next to the fields they name; anything else under the form.
function showErrors(form, err) {
  clearErrors(form);
  const items = err.errors && err.errors.length ? err.errors : [{ field: "body", message: err.message }];
  for (const item of items) {
    let field = item.field || "body";
    let slot = $(`[data-error-for="${CSS.escape(field)}"]`, form);
    // "lams.2" or "settings.iterations.x": fall back to the longest known prefix.
    while (!slot && field.includes(".")) {
      field = field.slice(0, field.lastIndexOf("."));
      slot = $(`[data-error-for="${CSS.escape(field)}"]`, form);
    }
    if (!slot) slot = $('[data-error-for="body"]', form);
    slot.textContent = (slot.textContent ? slot.textContent + "; " : "") + item.message;
    const input = $(`[data-field="${CSS.escape(field)}"]`, form);
    if (input) input.classList.add("invalid");
  }
}

function numOrNull(v) {
  if (v === "" || v === null || v === undefined) return null;
  const x = Number(v);
  return Number.isFinite(x) ? x : v;
}

// ------------------------------------------------------------------------------------------------ colours
const rgb = (c, a = 1) => (a >= 1 ? `rgb(${c[0]},${c[1]},${c[2]})` : `rgba(${c[0]},${c[1]},${c[2]},${a})`);
function aggColor(t) {
  if (t === null || t === undefined || Number.isNaN(t)) return [150, 150, 150];
  t = Math.min(1, Math.max(0, t));
  return [40 + t * (235 - 40), 110 + t * (40 - 110), 255 + t * (40 - 255)].map(Math.round);
}

// ------------------------------------------------------------------------------------------------ router
const pages = { inspector: $("#page-inspector"), jobs: $("#page-jobs"), job: $("#page-job") };
let currentPage = null;

function route() {
  const h = location.hash || "#/inspector";
  const m = h.match(/^#\/jobs\/(\d+)/);
  let name = "inspector";
  if (m) name = "job";
  else if (h.startsWith("#/jobs")) name = "jobs";
  for (const [k, el] of Object.entries(pages)) el.hidden = k !== name;
  $$("[data-nav]").forEach((a) => a.classList.toggle("active", a.dataset.nav === (name === "job" ? "jobs" : name)));
  if (currentPage === "jobs" && name !== "jobs") Jobs.stop();
  if (currentPage === "job" && name !== "job") JobPage.stop();
  currentPage = name;
  if (name === "jobs") Jobs.start();
  if (name === "job") JobPage.start(Number(m[1]));
  if (name === "inspector") Inspector.draw();
}
window.addEventListener("hashchange", route);

// ------------------------------------------------------------------------------------------------ inspector
const Inspector = {
  id: null,
  episode: null,
  scene: null,
  decision: null,
  belief: null,
  lastStep: null,
  playing: false,
  busy: false,

  init() {
    $("#episode-form").addEventListener("submit", (e) => { e.preventDefault(); this.create(); });
    $("#step-btn").addEventListener("click", () => this.step(1));
    $("#step10-btn").addEventListener("click", () => this.step(10));
    $("#play-btn").addEventListener("click", () => this.togglePlay());
    for (const id of ["range", "show-rollouts", "show-tree", "show-particles"]) {
      $("#" + id).addEventListener("change", () => this.draw());
    }
    window.addEventListener("resize", () => this.draw());
    this.draw();
  },

  setControls() {
    const live = this.id !== null && this.episode && !this.episode.done;
    $("#step-btn").disabled = !live || this.busy || this.playing;
    $("#step10-btn").disabled = !live || this.busy || this.playing;
    $("#play-btn").disabled = !live;
    $("#play-btn").textContent = this.playing ? "Pause" : "Play";
  },

  async create() {
    const form = $("#episode-form");
    clearErrors(form);
    const f = form.elements;
    const body = {
      planner: f.planner.value,
      lam: numOrNull(f.lam.value),
      rho: numOrNull(f.rho.value),
      seed: numOrNull(f.seed.value),
      settings: {
        iterations: numOrNull(f.iterations.value),
        collect_tree: true,
        collect_rollouts: f.rollouts.checked,
      },
    };
    this.playing = false;
    $("#create-episode").disabled = true;
    try {
      const ep = await api("POST", "/api/episodes", body);
      this.id = ep.id;
      this.episode = ep;
      this.lastStep = null;
      this.decision = null;
      $("#episode-id").textContent = `episode ${ep.id}`;
      const rrd = `/api/episodes/${ep.id}/recording.rrd`;
      $("#rrd-link").href = rrd;
      $("#rrd-link").hidden = false;
      $("#rerun-link").href = "/rerun/?url=" + encodeURIComponent(location.origin + rrd);
      $("#rerun-link").hidden = false;
      $("#inspector-error").textContent = "";
      await this.refresh();
    } catch (err) {
      if (err instanceof ApiError) showErrors(form, err);
      else $('[data-error-for="body"]', form).textContent = String(err);
    } finally {
      $("#create-episode").disabled = false;
      this.setControls();
    }
  },

  async step(n) {
    if (this.busy || this.id === null) return;
    this.busy = true;
    this.setControls();
    try {
      const out = await api("POST", `/api/episodes/${this.id}/step`, { n });
      if (out.steps.length) this.lastStep = out.steps[out.steps.length - 1];
      this.episode.done = out.done;
      this.episode.terminal = out.terminal;
      this.episode.record = out.record;
      this.episode.steps = out.record.steps;
      if (this.lastStep) this.episode.state = this.lastStep.state;
      await this.refresh();
      $("#inspector-error").textContent = "";
    } catch (err) {
      this.playing = false;
      $("#inspector-error").textContent = err.message;
    } finally {
      this.busy = false;
      if (this.episode && this.episode.done) this.playing = false;
      this.setControls();
    }
  },

  togglePlay() {
    this.playing = !this.playing;
    this.setControls();
    if (this.playing) this.playLoop();
  },

  async playLoop() {
    while (this.playing && this.episode && !this.episode.done) {
      const t0 = performance.now();
      await this.step(1);
      const wait = Number($("#speed").value) - (performance.now() - t0);
      if (wait > 0) await new Promise((r) => setTimeout(r, wait));
    }
    this.playing = false;
    this.setControls();
  },

  async refresh() {
    const id = this.id;
    const [scene, decision, belief] = await Promise.all([
      api("GET", `/api/episodes/${id}/scene?max_segments=12000`),
      api("GET", `/api/episodes/${id}/decision?max_nodes=1`),
      api("GET", `/api/episodes/${id}/belief?bins=20`),
    ]);
    if (id !== this.id) return;
    this.scene = scene;
    this.decision = decision;
    this.belief = belief;
    this.draw();
    this.drawMetrics();
    this.drawBeliefs();
  },

  // ---- scene canvas ----
  draw() {
    const canvas = $("#scene");
    if (!canvas || pages.inspector.hidden) return;
    const cssW = canvas.clientWidth || 1100;
    const dpr = window.devicePixelRatio || 1;
    const sy = 9; // px per metre across the road (lanes are 4 m)
    const H = 16 * sy + 70;
    canvas.width = Math.round(cssW * dpr);
    canvas.height = Math.round(H * dpr);
    canvas.style.height = H + "px";
    const g = canvas.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#24262b";
    g.fillRect(0, 0, cssW, H);
    const s = this.scene;
    const range = Number($("#range").value);
    const xmin = 50 - range / 2;
    const sx = cssW / range;
    const yBase = H - 30; // y = 0 (lane 1 centre) in px
    const X = (x) => (x - xmin) * sx;
    const Y = (y) => yBase - y * sy;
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
      g.fillText("Create an episode to see the scene.", 20, 30);
      return;
    }
    g.strokeStyle = "#e6e6e6";
    g.lineWidth = 1.5;
    g.beginPath();
    for (const d of s.lane_dashes) { g.moveTo(X(d[0][0]), Y(d[0][1])); g.lineTo(X(d[1][0]), Y(d[1][1])); }
    g.stroke();
    // Tree and rollouts (batched by colour).
    const showTree = $("#show-tree").checked;
    const showRoll = $("#show-rollouts").checked;
    let drawn = 0;
    if (showTree) {
      const batches = new Map();
      for (let i = 0; i < s.seg_points.length; i++) {
        const kind = s.seg_kind[i];
        const rollout = kind >= 2;
        if (rollout && !showRoll) continue;
        const key = (rollout ? "r" : "t") + s.seg_color[i].join(",");
        let b = batches.get(key);
        if (!b) { b = { color: s.seg_color[i], rollout, segs: [] }; batches.set(key, b); }
        b.segs.push(s.seg_points[i]);
      }
      for (const pass of [true, false]) {
        for (const b of batches.values()) {
          if (b.rollout !== pass) continue;
          g.strokeStyle = rgb(b.color, b.rollout ? 0.35 : 0.95);
          g.lineWidth = b.rollout ? 1 : 1.6;
          g.beginPath();
          for (const p of b.segs) { g.moveTo(X(p[0][0]), Y(p[0][1])); g.lineTo(X(p[1][0]), Y(p[1][1])); }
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
    // Cars.
    g.font = "11px sans-serif";
    for (let i = 0; i < s.car_slot.length; i++) {
      const [cx, cy] = s.car_center[i];
      const [l, w] = s.car_size[i];
      g.fillStyle = rgb(s.car_color[i]);
      g.fillRect(X(cx - l / 2), Y(cy + w / 2), l * sx, w * sy);
      g.strokeStyle = "rgba(0,0,0,0.6)";
      g.lineWidth = 1;
      g.strokeRect(X(cx - l / 2), Y(cy + w / 2), l * sx, w * sy);
      g.fillStyle = "#f0f0f0";
      g.fillText(`${s.car_label[i]} ${fmt(s.car_speed[i], 1)}`, X(cx - l / 2), Y(cy - w / 2) + 12);
    }
    // Value circles at ego action nodes.
    if (showTree) {
      for (let i = 0; i < s.value_points.length; i++) {
        const [vx, vy] = s.value_points[i];
        g.beginPath();
        g.arc(X(vx), Y(vy), 4, 0, 2 * Math.PI);
        g.fillStyle = rgb(s.value_color[i]);
        g.fill();
        g.strokeStyle = "rgba(0,0,0,0.7)";
        g.stroke();
      }
    }
    // Belief particles along each car, the true value as a white tick.
    if ($("#show-particles").checked) {
      for (let i = 0; i < s.part_points2.length; i++) {
        const [px, py] = s.part_points2[i];
        g.fillStyle = rgb(s.part_color[i], 0.8);
        g.fillRect(X(px) - 1, Y(py) - 1, 2, 2);
      }
      g.strokeStyle = "#ffffff";
      g.lineWidth = 1.5;
      for (const [tx, ty] of s.true_points2) {
        g.beginPath(); g.moveTo(X(tx), Y(ty) - 4); g.lineTo(X(tx), Y(ty) + 4); g.stroke();
      }
    }
    // Caption.
    g.fillStyle = "#c8ccd2";
    g.font = "12px sans-serif";
    const what = s.n_nodes
      ? `tree of the decision at step ${s.tree_from_previous ? s.step - 1 : s.step}: ${s.n_nodes} nodes, ` +
        `${s.n_rollouts} rollouts drawn, ${drawn} segments`
      : "no tree (the heuristic does not search, or no step yet)";
    g.fillText(`step ${s.step} · t = ${fmt(s.time, 2)} s · distance ${fmt(s.distance, 0)} m · ${what}`, 8, 16);
    canvas.dataset.segments = String(drawn);
    canvas.dataset.values = String(showTree ? s.value_points.length : 0);
    canvas.dataset.step = String(s.step);
  },

  drawMetrics() {
    const ep = this.episode;
    const r = ep.record || {};
    const st = this.lastStep;
    const d = this.decision && this.decision.decision;
    const ego = (ep.state && ep.state.cars || []).find((c) => c.ego) || {};
    const rows = [
      ["planner", ep.config ? ep.config.planner : r.planner],
      ["step", ep.steps],
      ["distance", `${fmt(r.distance, 1)} m`],
      ["ego speed", `${fmt(ego.v, 2)} m/s`],
      ["ego lane", fmt(ego.y, 2)],
      ["last action", st ? st.action_name : "–"],
      ["last reward", st ? fmt(st.reward, 2) : "–"],
      ["plan time", d ? `${fmt(d.plan_ms, 1)} ms (${d.iterations} it, ${d.n_nodes} nodes)` : "–"],
      ["mean plan time", `${fmt(r.mean_plan_ms, 1)} ms`],
      ["hard brakes", r.hard_brakes],
      ["unsafe so far", r.unsafe ? "yes" : "no"],
      ["min speed", `${fmt(r.min_speed, 2)} m/s`],
      ["terminal", ep.done ? `${ep.terminal} (${r.success ? "success" : "failure"})` : "running"],
    ];
    $("#metrics").innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td>${v ?? "–"}</td></tr>`).join("");
    $("#metrics").dataset.steps = String(ep.steps);
    const q = $("#qtable");
    if (!d) { q.innerHTML = '<tr><td class="muted">no decision yet</td></tr>'; return; }
    const names = this.decision.action_names;
    const vals = d.q.filter((v) => v !== null);
    const lo = Math.min(...vals, 0);
    const hi = Math.max(...vals, 1e-9);
    let html = "<tr><th>action</th><th>Q</th><th>visits</th><th></th></tr>";
    d.q.forEach((v, a) => {
      if (v === null && !d.n[a]) return;
      const w = v === null ? 0 : Math.round(60 * (v - lo) / (hi - lo || 1));
      html += `<tr class="${a === d.action ? "chosen" : ""}"><td>${names[a]}</td><td>${fmt(v, 3)}</td>` +
        `<td>${d.n[a]}</td><td><span class="qbar" style="width:${w}px"></span></td></tr>`;
    });
    q.innerHTML = html;
  },

  drawBeliefs() {
    const b = this.belief;
    const box = $("#beliefs");
    box.innerHTML = "";
    $("#belief-kind").textContent = b.kind === "none" ? "(this planner keeps no belief: true values only)" : `(${b.kind} filter)`;
    for (const car of b.cars) {
      const div = document.createElement("div");
      div.className = "belief";
      const col = aggColor(car.true_aggressiveness);
      const mean = car.mean_aggressiveness;
      div.innerHTML = `<div class="title"><span class="swatch" style="background:${rgb(col)}"></span>` +
        `car #${car.id} · true ${fmt(car.true_aggressiveness, 2)}` +
        (mean !== null && mean !== undefined ? ` · mean ${fmt(mean, 2)} ± ${fmt(car.std_aggressiveness, 2)}` : "") +
        "</div>";
      const cv = document.createElement("canvas");
      cv.width = 420; cv.height = 180;
      div.appendChild(cv);
      box.appendChild(div);
      const g = cv.getContext("2d");
      g.scale(2, 2);
      const W = 210, Hh = 90, pad = 12;
      const X = (u) => pad + u * (W - 2 * pad);
      g.strokeStyle = "#444"; g.beginPath(); g.moveTo(pad, Hh - 14); g.lineTo(W - pad, Hh - 14); g.stroke();
      g.fillStyle = "#8d96a3"; g.font = "9px sans-serif";
      g.fillText("timid 0", pad - 4, Hh - 3); g.fillText("1 aggressive", W - pad - 50, Hh - 3);
      if (car.histogram) {
        const wts = car.histogram.weights, edges = car.histogram.edges;
        const top = Math.max(...wts, 1e-9);
        for (let k = 0; k < wts.length; k++) {
          const h = (Hh - 24) * wts[k] / top;
          const mid = (edges[k] + edges[k + 1]) / 2;
          g.fillStyle = rgb(aggColor(mid), 0.9);
          g.fillRect(X(edges[k]) + 0.5, Hh - 14 - h, X(edges[k + 1]) - X(edges[k]) - 1, h);
        }
        if (mean !== null && mean !== undefined) {
          g.setLineDash([3, 2]); g.strokeStyle = "#d0d0d0";
          g.beginPath(); g.moveTo(X(mean), 6); g.lineTo(X(mean), Hh - 14); g.stroke(); g.setLineDash([]);
        }
      }
      g.strokeStyle = "#ffffff"; g.lineWidth = 2;
      g.beginPath(); g.moveTo(X(car.true_aggressiveness), 4); g.lineTo(X(car.true_aggressiveness), Hh - 14); g.stroke();
    }
    if (!b.cars.length) box.innerHTML = '<p class="muted">no other cars in the scene</p>';
  },
};

// ------------------------------------------------------------------------------------------------ jobs list
const PRESETS = {
  custom: { planners: "heuristic", lams: "1, 2", rhos: "0", plan_rhos: "", expansions: "1", episodes: 20 },
  pareto: {
    planners: "omniscient, assume-normal, naive-mdp, mean-state-mdp, qmdp, pomcpow",
    lams: "0.5, 1, 2, 4, 8", rhos: "0, 1, 0.75", plan_rhos: "", expansions: "1", episodes: 50,
  },
  correlation: {
    planners: "qmdp, pomcpow, mean-state-mdp, assume-normal, omniscient",
    lams: "0", rhos: "0, 0.2, 0.4, 0.6, 0.8, 1", plan_rhos: "", expansions: "1", episodes: 50,
  },
  "correlation-robustness": {
    planners: "pomcpow, qmdp", lams: "0", rhos: "0, 0.2, 0.4, 0.6, 0.8, 1", plan_rhos: "0, 1", expansions: "1",
    episodes: 50,
  },
  "domain-robustness": {
    planners: "omniscient, assume-normal, naive-mdp, mean-state-mdp, qmdp, pomcpow", lams: "0", rhos: "0.75",
    plan_rhos: "", expansions: "0.2, 0.4, 0.6, 0.8, 1, 1.2, 1.4, 1.6, 1.8, 2", episodes: 50,
  },
};

function parseList(text, numeric) {
  const t = String(text || "").trim();
  if (!t) return null;
  if (!numeric && t === "all") return "all";
  return t.split(/[\s,;]+/).filter(Boolean).map((x) => (numeric ? numOrNull(x) : x));
}

function fmtEta(s) {
  if (s === null || s === undefined) return "–";
  if (s < 90) return `${Math.round(s)} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}

const Jobs = {
  timer: null,

  init() {
    const form = $("#job-form");
    form.elements.study.addEventListener("change", () => this.applyPreset());
    form.addEventListener("input", () => this.estimate());
    form.addEventListener("submit", (e) => { e.preventDefault(); this.submit(); });
    this.applyPreset();
  },

  applyPreset() {
    const f = $("#job-form").elements;
    const p = PRESETS[f.study.value] || PRESETS.custom;
    for (const k of ["planners", "lams", "rhos", "plan_rhos", "expansions", "episodes"]) f[k].value = p[k];
    this.estimate();
  },

  body() {
    const f = $("#job-form").elements;
    const body = {
      study: f.study.value,
      planners: parseList(f.planners.value, false),
      lams: parseList(f.lams.value, true),
      rhos: parseList(f.rhos.value, true),
      plan_rhos: parseList(f.plan_rhos.value, true),
      expansions: parseList(f.expansions.value, true),
      episodes: numOrNull(f.episodes.value),
      iterations: numOrNull(f.iterations.value),
      seed: numOrNull(f.seed.value),
    };
    for (const k of Object.keys(body)) if (body[k] === null) delete body[k];
    return body;
  },

  estimate() {
    const b = this.body();
    const n = (v) => (Array.isArray(v) ? v.length : v === "all" ? 6 : 1);
    const cells = n(b.planners) * n(b.lams) * n(b.rhos) * n(b.plan_rhos) * n(b.expansions);
    $("#job-estimate").textContent = `${cells} cells × ${b.episodes ?? "?"} episodes = ` +
      `${cells * (Number(b.episodes) || 0)} episodes`;
  },

  async submit() {
    const form = $("#job-form");
    clearErrors(form);
    $("#submit-job").disabled = true;
    try {
      const job = await api("POST", "/api/jobs", this.body());
      location.hash = `#/jobs/${job.id}`;
    } catch (err) {
      if (err instanceof ApiError) showErrors(form, err);
      else $('[data-error-for="body"]', form).textContent = String(err);
    } finally {
      $("#submit-job").disabled = false;
    }
  },

  start() { this.refresh(); this.stop(); this.timer = setInterval(() => this.refresh(), 1500); },
  stop() { if (this.timer) clearInterval(this.timer); this.timer = null; },

  async refresh() {
    try {
      const out = await api("GET", "/api/jobs?limit=50");
      const rows = out.jobs.map((j) => {
        const pct = Math.round(100 * j.progress);
        return `<tr data-job="${j.id}"><td><a href="#/jobs/${j.id}">${j.id}</a></td><td>${j.study}</td>` +
          `<td class="status-${j.status}">${j.status}</td>` +
          `<td><span class="mini-progress"><div style="width:${pct}%"></div></span>${j.done}/${j.total}` +
          (j.failed ? ` (${j.failed} failed)` : "") + `</td><td>${j.cells}</td><td>${fmtEta(j.eta_s)}</td>` +
          `<td><a href="#/jobs/${j.id}">results</a></td></tr>`;
      });
      $("#jobs-table tbody").innerHTML = rows.join("") ||
        '<tr><td colspan="7" class="muted">no jobs yet</td></tr>';
      $("#jobs-error").textContent = "";
    } catch (err) {
      $("#jobs-error").textContent = err.message;
    }
  },
};

// ------------------------------------------------------------------------------------------------ job results
const CELL_COLUMNS = [
  ["cell", 0], ["planner", null], ["lam", 2], ["rho_sim", 2], ["rho_plan", 2], ["expansion", 2], ["n", 0],
  ["errors", 0], ["success_fraction", 3], ["success_fraction_se", 3], ["unsafe_fraction", 3],
  ["unsafe_fraction_se", 3], ["hard_brakes_per_km", 3], ["hard_brakes_per_km_se", 3], ["hard_brakes_per_km_total", 3],
  ["hard_brakes_per_km_total_se", 3], ["safe_success_fraction", 3],
  ["safe_success_fraction_se", 3], ["hoeffding_68", 3], ["mean_steps", 1], ["mean_plan_ms", 1], ["max_plan_ms", 1],
];
const CELL_SKIP = ["job_id", "study"];
// Header tooltips (the header text is the cells.csv column name).
const CELL_TITLES = {
  hard_brakes_per_km: "hard brakes/km (mean of episodes)",
  hard_brakes_per_km_se: "standard error of hard brakes/km (mean of episodes)",
  hard_brakes_per_km_total: "hard brakes/km (total ratio)",
  hard_brakes_per_km_total_se: "standard error of hard brakes/km (total ratio, delta method)",
};

const JobPage = {
  id: null,
  source: null,
  timer: null,
  lastDone: -1,

  start(id) {
    this.stop();
    this.id = id;
    this.lastDone = -1;
    $("#job-title").textContent = `Job ${id}`;
    $("#job-cells-csv").href = `/api/jobs/${id}/cells?format=csv`;
    $("#job-episodes-csv").href = `/api/jobs/${id}/episodes?format=csv`;
    $("#job-error").textContent = "";
    $("#plots").innerHTML = '<p class="muted">Plots appear when episodes are stored.</p>';
    $("#cells-table").innerHTML = "";
    $("#job-cancel").onclick = () => this.cancel();
    api("GET", `/api/jobs/${id}`).then((j) => this.show(j)).catch((e) => { $("#job-error").textContent = e.message; });
    if (window.EventSource) {
      this.source = new EventSource(`/api/jobs/${id}/events`);
      const on = (ev) => { try { this.show(JSON.parse(ev.data)); } catch (e) { /* keep-alive */ } };
      this.source.addEventListener("progress", on);
      this.source.addEventListener("done", (ev) => { on(ev); this.source.close(); });
      this.source.addEventListener("error", () => { /* the poll below keeps going */ });
    }
    this.timer = setInterval(() => {
      api("GET", `/api/jobs/${this.id}`).then((j) => this.show(j)).catch(() => {});
    }, 3000);
  },

  stop() {
    if (this.source) this.source.close();
    if (this.timer) clearInterval(this.timer);
    this.source = null;
    this.timer = null;
  },

  async cancel() {
    try { this.show(await api("DELETE", `/api/jobs/${this.id}`)); } catch (e) { $("#job-error").textContent = e.message; }
  },

  show(j) {
    if (!j || j.id !== this.id) return;
    $("#job-bar").style.width = `${Math.round(100 * j.progress)}%`;
    const st = $("#job-status");
    st.innerHTML = `<span class="status-${j.status}">${j.status}</span> · ${j.done}/${j.total} episodes` +
      (j.failed ? `, ${j.failed} failed` : "") + ` · ${j.cells} cells · study ${j.study}` +
      (j.status === "running" ? ` · ETA ${fmtEta(j.eta_s)}` : "") + (j.error ? ` · ${j.error}` : "");
    st.dataset.status = j.status;
    $("#job-cancel").hidden = !["queued", "running"].includes(j.status);
    const finished = ["done", "failed", "cancelled"].includes(j.status);
    if (j.done !== this.lastDone && (finished || j.done - this.lastDone >= Math.max(1, j.total / 20))) {
      this.lastDone = j.done;
      this.loadResults(finished);
    }
    if (finished) this.stop();
  },

  async loadResults(finished) {
    const id = this.id;
    try {
      const cells = await api("GET", `/api/jobs/${id}/cells`);
      this.drawCells(cells.cells);
    } catch (e) {
      $("#job-error").textContent = e.message;
    }
    try {
      const out = await api("GET", `/api/jobs/${id}/plots`);
      const plots = Array.isArray(out) ? out : out.plots || [];
      const stamp = finished ? "" : `?t=${Date.now()}`;
      $("#plots").innerHTML = plots.map((p) => {
        const name = typeof p === "string" ? p : p.name;
        const url = (p && (p.svg || p.url)) || `/api/jobs/${id}/plots/${encodeURIComponent(name)}.svg`;
        const title = (p && p.title) || name;
        return `<figure data-plot="${name}"><a href="${url}" target="_blank" rel="noopener">` +
          `<img src="${url}${stamp}" alt="${title}"></a><figcaption>${title}</figcaption></figure>`;
      }).join("") || '<p class="muted">no plots for this grid yet</p>';
    } catch (e) {
      if (e.status !== 404) $("#plots").innerHTML = `<p class="form-error">${e.message}</p>`;
    }
  },

  drawCells(cells) {
    if (!cells.length) { $("#cells-table").innerHTML = '<tr><td class="muted">no episodes stored yet</td></tr>'; return; }
    const keys = Object.keys(cells[0]);
    const cols = CELL_COLUMNS.filter(([k]) => keys.includes(k));
    for (const k of keys) {
      if (!cols.find(([c]) => c === k) && !CELL_SKIP.includes(k) && typeof cells[0][k] !== "object") cols.push([k, 3]);
    }
    let html = "<tr>" + cols.map(([k]) => (CELL_TITLES[k] ? `<th title="${CELL_TITLES[k]}">${k}</th>` : `<th>${k}</th>`)).join("") + "</tr>";
    for (const c of cells) {
      html += "<tr>" + cols.map(([k, d]) => {
        const v = c[k];
        return `<td>${typeof v === "number" && d !== null ? fmt(v, d) : v ?? "–"}</td>`;
      }).join("") + "</tr>";
    }
    $("#cells-table").innerHTML = html;
  },
};

// ------------------------------------------------------------------------------------------------ start-up
async function init() {
  Inspector.init();
  Jobs.init();
  try {
    const p = await api("GET", "/api/planners");
    const sel = $("#episode-form").elements.planner;
    sel.innerHTML = p.planners.map((x) => `<option value="${x.name}" title="${x.description}">${x.name}</option>`).join("");
    const pick = p.planners.find((x) => x.name === "pomcpow") || p.planners[0];
    if (pick) sel.value = pick.name;
  } catch (e) {
    $("#inspector-error").textContent = `cannot list planners: ${e.message}`;
  }
  api("GET", "/health").then((h) => {
    $("#health").textContent = `v${h.version} · ${h.live_episodes} live episodes` + (h.jobs_runner ? " · job runner on" : "");
  }).catch(() => {});
  api("GET", "/api/views").then((v) => {
    if (v.viser_url) { $("#viser-link").href = v.viser_url; $("#viser-link").hidden = false; }
  }).catch(() => {});
  route();
}

init();
