// The jobs page (#/jobs): submit a sweep, list the jobs.
import { $ } from "./dom.js";
import { api, ApiError, clearErrors, showErrors, numOrNull, applyLimits, limitErrors } from "./api.js";

// The study grids come from GET /api/presets (jobs/spec.py, their one home); the episode counts are the UI's own
// (small, for sweeps started from the browser).
const UI_EPISODES = { custom: 20 };
const UI_EPISODES_DEFAULT = 50;
let PRESETS = {};

function presetFields(p) {
  const list = (xs) => (xs ? xs.join(", ") : "");
  return {
    planners: list(p.planners), lams: list(p.lams), rhos: list(p.rhos), plan_rhos: list(p.plan_rhos),
    expansions: list(p.expansions), episodes: UI_EPISODES[p.study] ?? UI_EPISODES_DEFAULT,
  };
}

function parseList(text, numeric) {
  const t = String(text || "").trim();
  if (!t) return null;
  if (!numeric && t === "all") return "all";
  return t.split(/[\s,;]+/).filter(Boolean).map((x) => (numeric ? numOrNull(x) : x));
}

export function fmtEta(s) {
  if (s === null || s === undefined) return "–";
  if (s < 90) return `${Math.round(s)} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}

const escapeHtml = (t) => String(t).replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);

export const Jobs = {
  timer: null,
  touched: false,
  lastKey: null,

  init() {
    const form = $("#job-form");
    form.elements.study.addEventListener("change", () => this.applyPreset());
    form.addEventListener("input", () => { this.touched = true; this.estimate(); });
    form.addEventListener("submit", (e) => { e.preventDefault(); this.submit(); });
    applyLimits(form, ["JobCreate"]);
    $("#jobs-table tbody").addEventListener("click", (e) => {
      const btn = e.target.closest("button[data-act]");
      if (btn) this.act(btn);
    });
    this.loadPresets();
  },

  async loadPresets() {
    try {
      const body = await api("GET", "/api/presets");
      PRESETS = Object.fromEntries(body.presets.map((p) => [p.study, presetFields(p)]));
    } catch (e) {
      return; // the fields keep what the page has; a study's grid is still filled in by the server
    }
    if (!this.touched) this.applyPreset(); // never overwrite what the user typed meanwhile
  },

  applyPreset() {
    const f = $("#job-form").elements;
    const p = PRESETS[f.study.value] || PRESETS.custom;
    if (!p) return; // presets not loaded yet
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
    // Numbers the form always has: left empty they go to the server as "" and come back as a 422 by the field
    // (as in the inspector), instead of silently taking the spec's default.
    for (const k of ["episodes", "iterations", "seed"]) if (!(k in body)) body[k] = "";
    return body;
  },

  estimate() {
    const b = this.body();
    const n = (v) => (Array.isArray(v) ? v.length : v === "all" ? 6 : 1);
    const cells = n(b.planners) * n(b.lams) * n(b.rhos) * n(b.plan_rhos) * n(b.expansions);
    const per = Number(b.episodes);
    $("#job-estimate").textContent = Number.isInteger(per) && per >= 1
      ? `${cells} cells × ${per} episodes = ${cells * per} episodes`
      : `${cells} cells × ? episodes (episodes per cell must be a whole number ≥ 1)`;
  },

  // Entries of the list fields that are not numbers, each named (field, position, text), in the API's error
  // shape: shown with the number inputs' errors in one round, before a request (issue 21 item 7).
  listErrors() {
    const errors = [];
    const f = $("#job-form").elements;
    for (const k of ["lams", "rhos", "plan_rhos", "expansions"]) {
      const items = parseList(f[k].value, true) || [];
      items.forEach((x, i) => {
        if (typeof x !== "number") errors.push({ field: k, message: `entry ${i + 1} ("${x}") is not a number` });
      });
    }
    return errors;
  },

  async submit() {
    const form = $("#job-form");
    clearErrors(form);
    const early = [...limitErrors(form), ...this.listErrors()];
    if (early.length) { showErrors(form, { errors: early }); return; }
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

  start() { this.lastKey = null; this.refresh(); this.stop(); this.timer = setInterval(() => this.refresh(), 1500); },
  stop() { if (this.timer) clearInterval(this.timer); this.timer = null; },

  async refresh() {
    try {
      const out = await api("GET", "/api/jobs?limit=50");
      const key = JSON.stringify(out.jobs.map((j) => [j.id, j.status, j.done, j.failed, j.label, Math.round(j.eta_s ?? -1)]));
      if (key === this.lastKey) return; // re-render only on change
      this.lastKey = key;
      const finished = ["done", "failed", "cancelled"];
      const rows = out.jobs.map((j) => {
        const pct = Math.round(100 * j.progress);
        return `<tr data-job="${j.id}"><td><a href="#/jobs/${j.id}">${j.id}</a></td>` +
          `<td class="label">${j.label ? escapeHtml(j.label) : '<span class="muted">–</span>'}</td><td>${j.study}</td>` +
          `<td class="status-${j.status}">${j.status}</td>` +
          `<td><span class="mini-progress"><div style="width:${pct}%"></div></span>${j.done}/${j.total}` +
          (j.failed ? ` (${j.failed} failed)` : "") + `</td><td>${j.cells}</td><td>${fmtEta(j.eta_s)}</td>` +
          `<td class="nowrap"><a href="#/jobs/${j.id}">results</a> <button class="small" data-act="label">label</button>` +
          (finished.includes(j.status) ? ' <button class="small" data-act="delete">delete</button>' : "") + "</td></tr>";
      });
      $("#jobs-table tbody").innerHTML = rows.join("") ||
        '<tr><td colspan="8" class="muted">no jobs yet</td></tr>';
      $("#jobs-error").textContent = "";
    } catch (err) {
      $("#jobs-error").textContent = err.message;
    }
  },

  // Label (PATCH) or delete (DELETE ?purge=true) the job of a row's button.
  async act(btn) {
    const id = btn.closest("tr").dataset.job;
    try {
      if (btn.dataset.act === "label") {
        const label = window.prompt(`label of job ${id} (empty: none)`, btn.closest("tr").querySelector(".label").textContent.replace(/^–$/, ""));
        if (label === null) return;
        await api("PATCH", `/api/jobs/${id}`, { label });
      } else if (btn.dataset.act === "delete") {
        if (!window.confirm(`delete job ${id} and all its stored episodes?`)) return;
        await api("DELETE", `/api/jobs/${id}?purge=true`);
      }
      this.lastKey = null;
      await this.refresh();
    } catch (err) {
      $("#jobs-error").textContent = err.message;
    }
  },
};
