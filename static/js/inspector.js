// The episode inspector page (#/inspector): create an episode, step it, draw its scene, tree, values and belief.
import { $, fmt, rgb, aggColor } from "./dom.js";
import { api, ApiError, clearErrors, showErrors, numOrNull } from "./api.js";

export const Inspector = {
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
    if (!canvas || $("#page-inspector").hidden) return;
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
