// Side by side (#/compare/<id>,<id>,…): two or more planners on the same seed and configuration, shown in lockstep.
// The seed fixes the initial scene and the world's noise for every planner (SPEC §8, common random numbers), so the
// scenes differ only where the planners' actions do; the page says at which step they first differ.
import { $, fmt } from "./dom.js";
import { api } from "./api.js";
import { drawScene } from "./scene_canvas.js";
import { SceneZoom } from "./scene_zoom.js";

const STEP_CHUNK = 25;
const MAX_COLUMNS = 3; // runs side by side per row (more wrap to the next row)

export const Compare = {
  ids: [],
  runs: [], // per episode: {id, episode, history, scene}
  view: 0,
  busy: false,
  playing: false,
  seq: 0,

  init() {
    $("#cmp-step").addEventListener("click", () => this.forward());
    $("#cmp-back").addEventListener("click", () => this.show(this.view - 1));
    $("#cmp-end").addEventListener("click", () => this.runToEnd());
    $("#cmp-play").addEventListener("click", () => this.togglePlay());
    $("#cmp-diff").addEventListener("click", () => { const k = this.firstDifference(); if (k !== null) this.show(k); });
    $("#cmp-timeline").addEventListener("input", (e) => this.show(Number(e.target.value)));
    window.addEventListener("resize", () => this.drawAll());
    // One zoom for every run, so the scenes stay comparable (issue 21 item 5).
    this.frames = new Map();
    this.zoom = new SceneZoom(() => this.drawAll(), (canvas) => this.frames.get(canvas));
    $("#cmp-zoom-reset").addEventListener("click", () => this.zoom.reset());
  },

  // Create one episode per planner with the same configuration and open them side by side.
  async create(body, planners) {
    const ids = [];
    for (const planner of planners) ids.push((await api("POST", "/api/episodes", { ...body, planner })).id);
    location.hash = `#/compare/${ids.join(",")}`;
  },

  async open(ids) {
    this.ids = ids;
    this.playing = false;
    $("#cmp-error").textContent = "";
    try {
      this.runs = await Promise.all(ids.map(async (id) => ({ id, episode: await api("GET", `/api/episodes/${id}`) })));
      this.layout();
      await this.loadHistories();
      await this.show(this.last());
    } catch (err) {
      $("#cmp-error").textContent = err.status === 404 ? `an episode is gone: ${err.message}` : err.message;
    }
  },

  layout() {
    const box = $("#cmp-runs");
    box.innerHTML = this.runs.map((r, i) => `<div class="card cmp-run" data-run="${i}">` +
      `<h3>${r.episode.config.planner} <span class="muted small">episode ${r.id}</span></h3>` +
      `<canvas class="cmp-scene" aria-label="scene of ${r.episode.config.planner}"></canvas>` +
      '<div class="row cmp-facts small"></div><table class="small cmp-q"></table></div>').join("");
    box.style.setProperty("--runs", String(Math.min(this.runs.length, MAX_COLUMNS)));
    this.frames.clear();
    for (const canvas of box.querySelectorAll("canvas")) this.zoom.attach(canvas);
    const c = this.runs[0].episode.config;
    $("#cmp-config").textContent = `seed ${c.seed} · λ ${c.lam} · ρ ${c.rho} · ρ_plan ${c.plan_rho ?? c.rho} · ` +
      `f ${c.expansion} · ${c.iterations} iterations · depth ${c.depth}` + (c.terminate_unsafe ? " · ends on unsafe" : "");
  },

  last() { return Math.max(...this.runs.map((r) => r.history.length - 1)); },
  allDone() { return this.runs.every((r) => r.episode.done); },

  async loadHistories() {
    await Promise.all(this.runs.map(async (r) => {
      const h = await api("GET", `/api/episodes/${r.id}/history`);
      r.history = h.steps;
      r.names = h.action_names;
    }));
  },

  // The first step whose action differs between any two planners (null: none so far).
  firstDifference() {
    const n = Math.min(...this.runs.map((r) => r.history.length));
    for (let k = 1; k < n; k++) {
      const a = this.runs[0].history[k].action;
      if (this.runs.some((r) => r.history[k].action !== a)) return k;
    }
    return null;
  },

  // Step k of every run (a run that ended earlier shows its last step).
  async show(k) {
    if (!this.runs.length) return;
    k = Math.max(0, Math.min(this.last(), k));
    const seq = ++this.seq;
    const scenes = await Promise.all(this.runs.map((r) => {
      const kk = Math.min(k, r.history.length - 1);
      return api("GET", `/api/episodes/${r.id}/history/${kk}/scene?max_segments=6000`);
    }));
    if (seq !== this.seq) return;
    this.view = k;
    scenes.forEach((s, i) => { this.runs[i].scene = s; });
    this.drawAll();
    this.controls();
  },

  drawAll() {
    if ($("#page-compare").hidden) return;
    const range = Number($("#cmp-range").value);
    this.runs.forEach((r, i) => {
      const card = $(`#cmp-runs [data-run="${i}"]`);
      if (!card || !r.scene) return;
      const canvas = card.querySelector("canvas");
      const out = drawScene(canvas, r.scene,
        { range, view: this.zoom.view, showTree: true, showRollouts: false, showParticles: false, showGlyphs: true });
      this.frames.set(canvas, out.frame);
      const kk = Math.min(this.view, r.history.length - 1);
      const h = r.history[kk];
      const rec = r.episode.record || {};
      card.dataset.step = String(kk);
      card.dataset.action = h.action_name || "";
      card.querySelector(".cmp-facts").innerHTML = `step ${kk}` + (kk < this.view ? " (ended)" : "") +
        ` · action ${h.action_name ?? "–"} · distance ${fmt(h.distance, 1)} m · speed ${fmt(h.ego_speed, 1)} m/s` +
        ` · lane ${fmt(h.ego_lane, 1)} · hard brakes here ${h.hard_brakes}` +
        ` · episode: ${r.episode.done ? `${r.episode.terminal}, ` : ""}${rec.hard_brakes ?? 0} hard brakes`;
      const d = h.decision;
      const q = card.querySelector(".cmp-q");
      if (!d || !d.n.some((x) => x > 0)) { q.innerHTML = ""; return; }
      q.innerHTML = "<tr><th>root action</th><th>Q</th><th>visits</th></tr>" + d.q.map((v, a) =>
        (v === null && !d.n[a]) ? "" : `<tr class="${a === d.action ? "chosen" : ""}"><td>${r.names[a]}</td>` +
          `<td>${fmt(v, 3)}</td><td>${d.n[a]}</td></tr>`).join("");
    });
    const diff = this.firstDifference();
    $("#cmp-diff-text").textContent = diff === null ? "the planners' actions agree so far"
      : `actions first differ at step ${diff}: ` + this.runs.map((r) => `${r.episode.config.planner} ` +
        `${r.history[diff].action_name}`).join(" · ");
    $("#cmp-diff-text").dataset.step = diff === null ? "" : String(diff);
    $("#cmp-diff").disabled = diff === null;
  },

  controls() {
    const last = this.last();
    const tl = $("#cmp-timeline");
    tl.max = String(last);
    tl.value = String(this.view);
    $("#cmp-label").textContent = `step ${this.view} / ${last}` + (this.allDone() ? " (all ended)" : "");
    $("#cmp-step").disabled = this.busy || (this.allDone() && this.view >= last);
    $("#cmp-back").disabled = this.busy || this.view <= 0;
    $("#cmp-end").disabled = this.busy || this.allDone();
    $("#cmp-play").textContent = this.playing ? "Pause" : "Play";
  },

  // One step of every run still going (in lockstep), or forward through the steps already taken.
  async forward() {
    if (this.view < this.last()) return this.show(this.view + 1);
    return this.stepAll(1);
  },

  async stepAll(n) {
    if (this.busy) return;
    this.busy = true;
    this.controls();
    try {
      await Promise.all(this.runs.filter((r) => !r.episode.done).map(async (r) => {
        const out = await api("POST", `/api/episodes/${r.id}/step`, { n });
        Object.assign(r.episode, { done: out.done, terminal: out.terminal, record: out.record, steps: out.record.steps });
      }));
      await this.loadHistories();
      await this.show(this.last());
    } catch (err) {
      $("#cmp-error").textContent = err.message;
    } finally {
      this.busy = false;
      this.controls();
    }
  },

  async runToEnd() {
    while (!this.allDone()) await this.stepAll(STEP_CHUNK);
  },

  togglePlay() {
    this.playing = !this.playing;
    this.controls();
    if (this.playing) this.playLoop();
  },

  async playLoop() {
    while (this.playing && (!this.allDone() || this.view < this.last())) {
      const t0 = performance.now();
      await this.forward();
      const wait = Number($("#speed").value) - (performance.now() - t0);
      if (wait > 0) await new Promise((r) => setTimeout(r, wait));
    }
    this.playing = false;
    this.controls();
  },
};
