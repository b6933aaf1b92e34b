// The episode inspector page (#/inspector, #/episode/<id>): create or reopen an episode, step it, travel back over
// the steps taken (the server keeps each step: server/history.py), draw its scene, tree, values and belief.
import { $, fmt, rgb, aggColor } from "./dom.js";
import { api, ApiError, clearErrors, showErrors, numOrNull, applyLimits, limitErrors } from "./api.js";
import { drawScene } from "./scene_canvas.js";
import { TreeExplorer } from "./tree_explorer.js";
import { drawParameters } from "./belief_params.js";
import { Compare } from "./compare.js";
import { TimeSeries } from "./timeseries.js";
import { SceneZoom } from "./scene_zoom.js";
import { exportScene, exportTimeSeries } from "./figure_export.js";

const STEP_CHUNK = 25; // steps per request when running to the end
const PICK_RADIUS_PX = 8; // a click this close to a value circle picks its node
const VIEW_CACHE = 8; // step views the page keeps (about 150 KB each once parsed)
const PREFETCH_DELAY_MS = 50; // the neighbours' views are fetched after the step on screen is painted
const SCENE_SEGMENTS = 12000; // tree and rollout segments a step's scene carries (delta-coded: about 35 KB gzipped)

export const Inspector = {
  id: null,
  episode: null,
  actionNames: [],
  history: [], // HistoryStepOut per step taken (0: the initial scene)
  firstHardBrake: null,
  view: null, // the step on screen
  scene: null,
  belief: null,
  playing: false,
  busy: false,
  loadSeq: 0,
  views: new Map(), // "episode/step" -> the promise of its view, the VIEW_CACHE latest used (a taken step never changes)
  beliefsAt: null, // "episode/step" whose belief the belief panel shows

  init() {
    $("#episode-form").addEventListener("submit", (e) => { e.preventDefault(); this.create(); });
    $("#compare-btn").addEventListener("click", () => this.compare());
    $("#step-btn").addEventListener("click", () => this.forward());
    $("#back-btn").addEventListener("click", () => this.show(this.view - 1));
    $("#step10-btn").addEventListener("click", () => this.step(10));
    $("#play-btn").addEventListener("click", () => this.togglePlay());
    $("#jump-brake").addEventListener("click", () => this.jumpFirstHardBrake());
    $("#jump-end").addEventListener("click", () => this.runToEnd());
    $("#timeline").addEventListener("input", (e) => this.show(Number(e.target.value)));
    this.zoom = new SceneZoom(() => this.draw(), () => this.frame);
    this.zoom.attach($("#scene"));
    $("#zoom-reset").addEventListener("click", () => this.zoom.reset());
    for (const fmt of ["svg", "png"]) {
      $(`#export-scene-${fmt}`).addEventListener("click", () => this.exportFigure("scene", fmt));
      $(`#export-ts-${fmt}`).addEventListener("click", () => this.exportFigure("timeseries", fmt));
    }
    $("#scene").addEventListener("mousemove", (e) => this.hoverCar(e));
    $("#scene").addEventListener("mouseleave", () => { $("#car-tip").hidden = true; });
    for (const id of ["range", "show-rollouts", "show-tree", "show-glyphs", "show-particles", "value-depth"]) {
      $("#" + id).addEventListener("change", () => this.draw());
    }
    document.addEventListener("keydown", (e) => this.onKey(e));
    $("#scene").addEventListener("click", (e) => this.pickNode(e));
    TimeSeries.onPick = (k) => this.show(k);
    TreeExplorer.onSelect = (n) => { this.nodeCars = n.cars; this.draw(); };
    $("#param-car").addEventListener("change", () => drawParameters(this.params, $("#param-car").value));
    window.addEventListener("resize", () => this.draw());
    // The belief per parameter and the tree explorer load when their cards are on screen (issue 29 item 3: a step
    // is one request, two when it plans; they are below the scene and its time-series).
    this.onScreen = new Set();
    const watch = new IntersectionObserver((entries) => {
      for (const e of entries) {
        if (e.isIntersecting) this.onScreen.add(e.target.id); else this.onScreen.delete(e.target.id);
      }
      this.loadBelow();
    });
    for (const id of ["beliefs", "params", "tree-browser"]) watch.observe($("#" + id));
    applyLimits($("#episode-form"), ["EpisodeCreate", "PlannerSettingsIn"]);
    this.draw();
  },

  // Space play/pause, → next step (plans a new one at the end), ← back, Home / End: first / last step taken.
  onKey(e) {
    if ($("#page-inspector").hidden || this.id === null) return;
    const tag = (e.target && e.target.tagName) || "";
    if (["INPUT", "SELECT", "TEXTAREA", "BUTTON"].includes(tag) && e.target.type !== "range") return;
    const last = this.history.length - 1;
    const keys = {
      " ": () => this.togglePlay(),
      ArrowRight: () => this.forward(),
      ArrowLeft: () => this.show(this.view - 1),
      Home: () => this.show(0),
      End: () => this.show(last),
    };
    const act = keys[e.key];
    if (!act) return;
    e.preventDefault();
    act();
  },

  setControls() {
    const has = this.id !== null && this.episode;
    const live = has && !this.episode.done;
    const last = this.history.length - 1;
    $("#step-btn").disabled = !has || this.busy || this.playing || (!live && this.view >= last);
    $("#back-btn").disabled = !has || this.busy || this.playing || this.view <= 0;
    $("#step10-btn").disabled = !live || this.busy || this.playing;
    $("#jump-end").disabled = !live || this.busy || this.playing;
    for (const b of ["scene-svg", "scene-png", "ts-svg", "ts-png"]) $(`#export-${b}`).disabled = !has || !this.scene;
    $("#jump-brake").disabled = !has || this.busy || this.playing || (this.episode.done && this.firstHardBrake === null);
    $("#play-btn").disabled = !has || (!live && this.view >= last);
    $("#play-btn").textContent = this.playing ? "Pause" : "Play";
    const tl = $("#timeline");
    tl.max = String(Math.max(last, 0));
    tl.value = String(this.view ?? 0);
    tl.disabled = !has || last < 1;
    $("#timeline-label").textContent = has ? `step ${this.view} / ${last}` + (this.episode.done ? " (end)" : "") : "";
  },

  formBody() {
    const f = $("#episode-form").elements;
    return {
      planner: f.planner.value,
      lam: numOrNull(f.lam.value),
      rho: numOrNull(f.rho.value),
      plan_rho: numOrNull(f.plan_rho.value),
      expansion: numOrNull(f.expansion.value),
      plan_expansion: numOrNull(f.plan_expansion.value),
      terminate_unsafe: f.terminate_unsafe.checked,
      seed: numOrNull(f.seed.value) ?? "",
      settings: {
        iterations: numOrNull(f.iterations.value) ?? "",
        depth: numOrNull(f.depth.value) ?? "",
        collect_tree: true,
        collect_rollouts: f.rollouts.checked,
      },
    };
  },

  // Show an episode's configuration in the form (an episode opened from a job shows the job's exact settings).
  fillForm(cfg) {
    const f = $("#episode-form").elements;
    f.planner.value = cfg.planner;
    for (const k of ["lam", "rho", "expansion", "plan_expansion", "seed", "iterations", "depth"]) f[k].value = cfg[k];
    f.plan_rho.value = cfg.plan_rho ?? "";
    f.terminate_unsafe.checked = !!cfg.terminate_unsafe;
    f.rollouts.checked = !!cfg.collect_rollouts;
  },

  // Create an episode from the form (or `body`) and open it; `replace` puts it in place of the current address.
  async create(body, { replace = false } = {}) {
    const form = $("#episode-form");
    clearErrors(form);
    const early = body ? [] : limitErrors(form);
    if (early.length) { showErrors(form, { errors: early }); return null; }
    this.playing = false;
    $("#create-episode").disabled = true;
    try {
      const ep = await api("POST", "/api/episodes", body || this.formBody());
      if (replace) location.replace(`#/episode/${ep.id}`); // the router opens it
      else location.hash = `#/episode/${ep.id}`;
      return ep;
    } catch (err) {
      if (err instanceof ApiError) showErrors(form, err);
      else $('[data-error-for="body"]', form).textContent = String(err);
      return null;
    } finally {
      $("#create-episode").disabled = false;
      this.setControls();
    }
  },

  // Run the form's episode with each selected planner, side by side (compare.js).
  async compare() {
    const form = $("#episode-form");
    clearErrors(form);
    const planners = Array.from($("#compare-planners").selectedOptions).map((o) => o.value);
    if (planners.length < 2) {
      $('[data-error-for="body"]', form).textContent = "pick two or more planners to compare";
      return;
    }
    try {
      await Compare.create(this.formBody(), planners);
    } catch (err) {
      if (err instanceof ApiError) showErrors(form, err);
      else $('[data-error-for="body"]', form).textContent = String(err);
    }
  },

  // Open a live episode by id (#/episode/<id>): its configuration, the steps taken, and the latest step.
  async open(id) {
    if (id === this.id && this.episode) { this.setControls(); this.draw(); return; }
    this.playing = false;
    this.id = id;
    this.episode = null;
    this.history = [];
    this.scene = null;
    $("#episode-id").textContent = `episode ${id}`;
    this.setLinks();
    $("#rrd-link").hidden = $("#rerun-link").hidden = false;
    try {
      this.episode = await api("GET", `/api/episodes/${id}`);
      this.fillForm(this.episode.config);
      await this.loadHistory();
      await this.show(this.history.length - 1);
      $("#inspector-error").textContent = "";
    } catch (err) {
      this.id = null;
      $("#episode-id").textContent = "";
      $("#rrd-link").hidden = $("#rerun-link").hidden = true;
      TimeSeries.clear();
      $("#inspector-error").textContent = err.status === 404
        ? `episode ${id} is gone (deleted, evicted or the server restarted): create a new one`
        : err.message;
      this.draw();
    }
    this.setControls();
    LiveList.refresh();
  },

  // Nothing on screen (the episode was deleted).
  close() {
    this.playing = false;
    this.id = null;
    this.episode = null;
    this.history = [];
    this.scene = null;
    $("#episode-id").textContent = "";
    $("#rrd-link").hidden = $("#rerun-link").hidden = true;
    for (const id of ["metrics", "qtable", "beliefs", "params", "tree-browser", "tree-detail"]) $("#" + id).innerHTML = "";
    this.beliefsAt = null;
    $("#belief-kind").textContent = $("#tree-count").textContent = "";
    TimeSeries.clear();
    this.setControls();
    this.draw();
  },

  // The recording links of the episode on screen: plain paths, signed when clicked on a keyed server (api.js Links).
  setLinks() {
    if (this.id === null) return;
    const rrd = `/api/episodes/${this.id}/recording.rrd`;
    $("#rrd-link").href = rrd;
    $("#rerun-link").href = "/rerun/?url=" + encodeURIComponent(location.origin + rrd);
  },

  async loadHistory() {
    const h = await api("GET", `/api/episodes/${this.id}/history`);
    this.history = h.steps;
    this.firstHardBrake = h.first_hard_brake;
    this.actionNames = h.action_names;
  },

  // Show step k of the steps taken: its scene (with the tree while the server keeps it) and belief; no planning.
  async show(k, fresh = false) {
    if (this.id === null || !this.history.length) return;
    // A step just taken (`fresh`) is one past the rows known: its view brings its row.
    k = Math.max(0, Math.min(this.history.length - (fresh ? 0 : 1), k));
    const seq = ++this.loadSeq;
    const id = this.id;
    const t0 = performance.now();
    const v = await this.viewOf(id, k);
    if (seq !== this.loadSeq || id !== this.id) return;
    const { scene, belief } = v;
    if (k === this.history.length) this.history = [...this.history, v.row]; // a new array: the time-series rebuilds
    this.firstHardBrake = v.first_hard_brake;
    const moved = k !== this.view;
    if (moved) {
      this.picked = null;
      this.nodeCars = null;
      $("#node-detail").textContent = "click a value circle to see its tree node";
    }
    this.view = k;
    this.scene = scene;
    this.belief = belief;
    this.draw();
    this.drawMetrics();
    TimeSeries.show(this.history, k);
    this.setControls();
    $("#scene").dataset.redrawMs = String(Math.round(performance.now() - t0));
    this.loadBelow();
    this.prefetch(id, k);
  },

  // Step k's view (GET .../history/{k}/view), from the page's cache when it was shown or prefetched lately.
  viewOf(id, k) {
    const key = `${id}/${k}`;
    let v = this.views.get(key);
    if (v) this.views.delete(key); // re-inserted below: the latest used
    else {
      v = api("GET", `/api/episodes/${id}/history/${k}/view?max_segments=${SCENE_SEGMENTS}`);
      v.catch(() => this.views.delete(key)); // a failed fetch is not kept (show reports it)
    }
    this.views.set(key, v);
    while (this.views.size > VIEW_CACHE) this.views.delete(this.views.keys().next().value);
    return v;
  },

  // The steps beside the one on screen, fetched once the page is idle, so Back and Step over them fetch nothing.
  prefetch(id, k) {
    setTimeout(() => {
      if (id !== this.id || k !== this.view) return;
      for (const j of [k - 1, k + 1]) {
        if (j >= 0 && j < this.history.length && !this.views.has(`${id}/${j}`)) this.viewOf(id, j).catch(() => null);
      }
    }, PREFETCH_DELAY_MS);
  },

  // The cards below the scene that are on screen, for the step on screen: the belief per parameter and the tree.
  async loadBelow() {
    const id = this.id, k = this.view;
    if (id === null || k === null || !this.scene) return;
    if (this.onScreen.has("beliefs") && this.beliefsAt !== `${id}/${k}`) {
      this.beliefsAt = `${id}/${k}`;
      this.drawBeliefs();
    }
    if (this.onScreen.has("params") && this.paramsAt !== `${id}/${k}`) {
      this.paramsAt = `${id}/${k}`;
      const params = await api("GET", `/api/episodes/${id}/history/${k}/parameters`).catch(() => null);
      if (params && this.paramsAt === `${id}/${k}`) { this.params = params; drawParameters(params, $("#param-car").value); }
    }
    if (this.onScreen.has("tree-browser")) await this.loadTree();
  },

  // The tree explorer at the step on screen (once per step).
  async loadTree() {
    if (TreeExplorer.episode !== this.id || TreeExplorer.step !== this.view) {
      await TreeExplorer.show(this.id, this.view, this.scene.has_tree);
    }
  },

  // A car under the cursor shows its whole belief: every particle's aggressiveness as a histogram, mean ± std and
  // the true value (the strip over the car on the scene is a sample of it).
  hoverCar(e) {
    const tip = $("#car-tip");
    const s = this.scene;
    const car = s && this.cars && this.cars.find(([x0, y0, x1, y1]) =>
      e.offsetX >= x0 - 2 && e.offsetX <= x1 + 2 && e.offsetY >= y0 - 8 && e.offsetY <= y1 + 2);
    const b = car && this.belief && this.belief.cars.find((c) => c.id === s.car_id[car[4]]);
    if (!car || !b) { tip.hidden = true; tip.dataset.car = ""; return; }
    if (tip.dataset.car !== String(b.id)) {
      tip.innerHTML = "";
      tip.appendChild(beliefCard(b, this.belief.kind));
      tip.insertAdjacentHTML("beforeend", `<div class="small muted">speed ${fmt(s.car_speed[car[4]], 2)} m/s</div>`);
      tip.dataset.car = String(b.id);
    }
    tip.hidden = false;
    const flip = e.offsetX > e.target.clientWidth / 2;
    tip.style.left = flip ? `${e.offsetX - tip.offsetWidth - 14}px` : `${e.offsetX + 14}px`;
    tip.style.top = `${Math.max(0, e.offsetY - tip.offsetHeight - 6)}px`;
  },

  // A click picks the value circle nearest to it (within PICK_RADIUS_PX): that action node's depth, action, visits,
  // mean value, highlighted in the tree explorer.  The click that ends a drag (a pan) picks nothing.
  pickNode(e) {
    const s = this.scene;
    if (this.zoom.consumeDrag()) return;
    if (!s || !this.hits || !this.hits.length) return;
    const r = e.target.getBoundingClientRect();
    const x = e.clientX - r.left, y = e.clientY - r.top;
    let best = null, bestD = PICK_RADIUS_PX ** 2;
    for (const [hx, hy, i] of this.hits) {
      const d = (hx - x) ** 2 + (hy - y) ** 2;
      if (d <= bestD) { best = i; bestD = d; }
    }
    this.picked = best;
    const box = $("#node-detail");
    if (best === null) { box.textContent = "click a value circle to see its tree node"; box.dataset.node = ""; }
    else {
      const names = this.actionNames;
      box.innerHTML = `<b>node ${s.value_node[best]}</b> · depth ${s.value_depth[best]} · action ` +
        `${names[s.value_action[best]] ?? s.value_action[best]} · visits ${s.value_visits[best]} · ` +
        `mean value ${fmt(s.value[best], 3)}`;
      box.dataset.node = String(s.value_node[best]);
      this.loadTree().then(() => TreeExplorer.reveal(s.value_node[best]));
    }
    this.draw();
  },

  forward() {
    if (this.view < this.history.length - 1) return this.show(this.view + 1);
    return this.step(1);
  },

  async step(n) {
    if (this.busy || this.id === null || !this.episode || this.episode.done) return;
    this.busy = true;
    this.setControls();
    try {
      const out = await api("POST", `/api/episodes/${this.id}/step`, { n });
      this.applySteps(out);
      // One step's row comes with its view (show); several steps' rows with the history.
      if (out.steps.length > 1 || out.record.steps !== this.history.length) await this.loadHistory();
      await this.show(out.record.steps, true);
      if (out.done) LiveList.refresh();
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

  applySteps(out) {
    this.episode.done = out.done;
    this.episode.terminal = out.terminal;
    this.episode.record = out.record;
    this.episode.steps = out.record.steps;
  },

  // Play (without drawing each step) until `stop(step)` holds or the episode ends; then show the step it names.
  async runUntil(stop) {
    if (this.busy) return;
    this.busy = true;
    this.setControls();
    try {
      while (!this.episode.done) {
        const out = await api("POST", `/api/episodes/${this.id}/step`, { n: stop ? 1 : STEP_CHUNK });
        this.applySteps(out);
        $("#timeline-label").textContent = `playing… step ${out.record.steps}`;
        if (stop && out.steps.some(stop)) break;
      }
      await this.loadHistory();
    } catch (err) {
      $("#inspector-error").textContent = err.message;
    } finally {
      this.busy = false;
    }
  },

  async runToEnd() {
    await this.runUntil(null);
    await this.show(this.history.length - 1);
  },

  // The first step with a hard brake; when the episode ends without one, its last step (scene, metrics and
  // time-series together: issue 29 item 5) and a note.
  async jumpFirstHardBrake() {
    if (this.firstHardBrake === null && !this.episode.done) await this.runUntil((s) => s.hard_brakes > 0);
    if (this.firstHardBrake !== null) await this.show(this.firstHardBrake);
    else {
      await this.show(this.history.length - 1);
      $("#inspector-error").textContent = "no hard brake in this episode";
    }
    this.setControls();
  },

  togglePlay() {
    this.playing = !this.playing;
    this.setControls();
    if (this.playing) this.playLoop();
  },

  // Play forward: through the steps already taken, then planning new ones until the end.
  async playLoop() {
    while (this.playing && this.episode && (!this.episode.done || this.view < this.history.length - 1)) {
      const t0 = performance.now();
      await this.forward();
      const wait = Number($("#speed").value) - (performance.now() - t0);
      if (wait > 0) await new Promise((r) => setTimeout(r, wait));
    }
    this.playing = false;
    this.setControls();
  },

  // The scene as shown or the time-series as an SVG or print-resolution PNG download (figure_export.js); the Blob
  // is kept for the browser tests.
  async exportFigure(what, fmt) {
    if (!this.scene) return;
    const name = `lanechange-${this.id}-step${this.view}-${what}`;
    this.lastExport = what === "scene"
      ? await exportScene($("#scene"), this.scene, this.drawOptions(), fmt, name)
      : await exportTimeSeries(this.history, this.view, fmt, name);
  },

  drawOptions() {
    return {
      range: Number($("#range").value),
      showTree: $("#show-tree").checked,
      showRollouts: $("#show-rollouts").checked,
      showParticles: $("#show-particles").checked,
      showGlyphs: $("#show-glyphs").checked,
      valueDepth: Number($("#value-depth").value),
      view: this.zoom.view,
      picked: this.picked,
      nodeCars: this.nodeCars,
    };
  },

  // ---- scene canvas (scene_canvas.js) ----
  draw() {
    const canvas = $("#scene");
    if (!canvas || $("#page-inspector").hidden) return;
    const out = drawScene(canvas, this.scene, this.drawOptions());
    this.hits = out.hits;
    this.values = out.values; // the value circles drawn ({x, y, i, color, r}): the browser tests read them back
    this.labels = out.labels; // the labels' and belief glyphs' boxes (none overlaps another)
    this.cars = out.cars;
    this.frame = out.frame;
  },

  drawMetrics() {
    const ep = this.episode;
    const r = ep.record || {};
    const h = this.history[this.view] || {};
    const d = h.decision;
    const last = this.history.length - 1;
    const rows = [
      ["planner", ep.config.planner],
      ["step", this.view === last ? `${this.view}` : `${this.view} of ${last} (going back)`],
      ["distance", `${fmt(h.distance, 1)} m`],
      ["ego speed", `${fmt(h.ego_speed, 2)} m/s`],
      ["ego lane", fmt(h.ego_lane, 2)],
      ["action to here", h.action_name ?? "–"],
      ["reward", h.action_name ? fmt(h.reward, 2) : "–"],
      ["hard brakes on this step", h.hard_brakes],
      ["plan time", d ? `${fmt(d.plan_ms, 1)} ms (${d.iterations} it, ${d.n_nodes} nodes)` : "–"],
      ["mean plan time", `${fmt(r.mean_plan_ms, 1)} ms`],
      ["hard brakes (episode)", r.hard_brakes],
      ["unsafe (episode)", r.unsafe ? "yes" : "no"],
      ["min speed", `${fmt(r.min_speed, 2)} m/s`],
      ["steps taken", ep.steps],
      ["terminal", ep.done ? `${ep.terminal} (${r.success ? "success" : "failure"})` : "running"],
    ];
    $("#metrics").innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td>${v ?? "–"}</td></tr>`).join("");
    $("#metrics").dataset.steps = String(ep.steps);
    $("#metrics").dataset.terminal = ep.terminal || "";
    $("#metrics").dataset.view = String(this.view);
    const q = $("#qtable");
    // The heuristic does not search: no root values to show.
    const searched = d && d.n.some((x) => x > 0);
    $("#qcard").hidden = !!d && !searched;
    if (!d) { q.innerHTML = '<tr><td class="muted">no decision yet (step 0)</td></tr>'; return; }
    if (!searched) return;
    const names = this.actionNames;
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
    for (const car of b.cars) box.appendChild(beliefCard(car, b.kind));
    if (!b.cars.length) box.innerHTML = '<p class="muted">no other cars in the scene</p>';
  },
};

// One car's belief as a card: title (true value, mean ± std) and the histogram of its particles' aggressiveness
// with the true value as a white line (the belief panel, and the scene's hover).
function beliefCard(car, kind) {
  const div = document.createElement("div");
  div.className = "belief";
  const col = aggColor(car.true_aggressiveness);
  const mean = car.mean_aggressiveness;
  div.innerHTML = `<div class="title"><span class="swatch" style="background:${rgb(col)}"></span>` +
    `car #${car.id} · true ${fmt(car.true_aggressiveness, 2)}` +
    (mean !== null && mean !== undefined ? ` · mean ${fmt(mean, 2)} ± ${fmt(car.std_aggressiveness, 2)}` : "") +
    "</div>";
  if (!car.histogram && kind !== "none") {
    div.insertAdjacentHTML("beforeend", '<p class="muted small untracked">just entered: no particles yet ' +
      "(its belief is the prior until the next update)</p>");
    return div;
  }
  const cv = document.createElement("canvas");
  cv.width = 420; cv.height = 180;
  div.appendChild(cv);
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
  return div;
}

// The live episodes on the server (GET /api/episodes), newest use first: a link back to each.
window.__inspector = Inspector; // for the browser tests (hit points of the value circles)

export const LiveList = {
  init() {
    $("#live-episodes").addEventListener("click", (e) => {
      const btn = e.target.closest("button.delete");
      if (btn) this.remove(btn.closest("li").dataset.episode);
    });
  },

  // Delete a live episode (DELETE /api/episodes/{id}); the one on screen is closed.
  async remove(id) {
    try {
      await api("DELETE", `/api/episodes/${id}`);
      if (Inspector.id === id) { Inspector.close(); location.hash = "#/inspector"; }
      await this.refresh();
    } catch (err) {
      $("#live-error").textContent = err.message;
    }
  },

  async refresh() {
    const box = $("#live-episodes");
    try {
      const out = await api("GET", "/api/episodes");
      const items = out.episodes.slice().reverse().map((e) =>
        `<li data-episode="${e.id}" class="${e.id === Inspector.id ? "current" : ""}">` +
        `<a href="#/episode/${e.id}">${e.planner} · seed ${e.seed} · ${e.steps} steps` +
        `${e.done ? ` · ${e.terminal}` : ""}</a> <span class="muted small">${e.id}</span> ` +
        `<button class="small delete" title="delete this live episode">×</button></li>`);
      box.innerHTML = items.join("") || '<li class="muted">none yet</li>';
      $("#live-error").textContent = "";
    } catch (err) {
      box.innerHTML = `<li class="form-error">${err.message}</li>`;
    }
  },
};
