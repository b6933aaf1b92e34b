// The episode table of a job's results page: filtered, sorted and paged by the API
// (GET /api/jobs/{id}/episodes?unsafe=&success=&terminal=&sort=&order=&offset=&limit=); each row opens that
// episode in the inspector with the job's exact configuration, or downloads its rerun recording.
import { $, fmt } from "./dom.js";
import { api } from "./api.js";
import { Inspector } from "./inspector.js";

const PAGE = 25;
// [field, header, digits]: the SPEC §8 fields a researcher scans first.
const COLUMNS = [
  ["cell", "cell", 0], ["episode", "ep.", 0], ["planner", "planner", null], ["lam", "λ", 2], ["seed", "seed", 0],
  ["terminal", "terminal", null], ["steps", "steps", 0], ["distance", "distance (m)", 1],
  ["hard_brakes", "hard brakes", 0], ["unsafe", "unsafe", null], ["min_speed", "min speed", 2],
  ["mean_plan_ms", "plan (ms)", 1],
];
const SORTABLE = new Set(["cell", "episode", "seed", "terminal", "steps", "distance", "hard_brakes", "unsafe",
  "min_speed", "mean_plan_ms"]);

export const EpisodeTable = {
  job: null,
  offset: 0,
  sort: null,
  order: "asc",
  total: 0,

  init() {
    for (const id of ["ep-unsafe", "ep-outcome", "ep-terminal"]) {
      $("#" + id).addEventListener("change", () => { this.offset = 0; this.refresh(); });
    }
    $("#ep-prev").addEventListener("click", () => { this.offset = Math.max(0, this.offset - PAGE); this.refresh(); });
    $("#ep-next").addEventListener("click", () => { this.offset += PAGE; this.refresh(); });
  },

  start(jobId) {
    this.job = jobId;
    this.offset = 0;
    $("#episodes-table").innerHTML = "";
    $("#ep-count").textContent = "";
  },

  query() {
    const q = new URLSearchParams({ offset: String(this.offset), limit: String(PAGE) });
    const unsafe = $("#ep-unsafe").value;
    const outcome = $("#ep-outcome").value;
    const terminal = $("#ep-terminal").value;
    if (unsafe) q.set("unsafe", unsafe);
    if (outcome) q.set("success", outcome);
    if (terminal) q.set("terminal", terminal);
    if (this.sort) { q.set("sort", this.sort); q.set("order", this.order); }
    return q;
  },

  async refresh() {
    if (this.job === null) return;
    const job = this.job;
    const q = this.query();
    const key = q.toString();
    try {
      const out = await api("GET", `/api/jobs/${job}/episodes?${key}`);
      if (job !== this.job || key !== this.query().toString()) return;
      this.total = out.total;
      this.draw(out.rows);
    } catch (err) {
      $("#ep-count").textContent = err.message;
    }
  },

  draw(rows) {
    const head = "<tr>" + COLUMNS.map(([k, label]) => {
      const mark = this.sort === k ? (this.order === "asc" ? " ▲" : " ▼") : "";
      return SORTABLE.has(k) ? `<th class="sortable" data-sort="${k}">${label}${mark}</th>` : `<th>${label}</th>`;
    }).join("") + "<th></th></tr>";
    const body = rows.map((r) => {
      const cells = COLUMNS.map(([k, , d]) => {
        const v = r[k];
        if (typeof v === "boolean") return `<td class="${v && k === "unsafe" ? "bad" : ""}">${v ? "yes" : "no"}</td>`;
        return `<td>${typeof v === "number" && d !== null ? fmt(v, d) : v ?? "–"}</td>`;
      }).join("");
      const rrd = `/api/jobs/${this.job}/episodes/${r.cell}/${r.episode}/recording.rrd`;
      return `<tr data-cell="${r.cell}" data-episode="${r.episode}" data-steps="${r.steps}" ` +
        `data-terminal="${r.terminal}" data-unsafe="${r.unsafe}">${cells}` +
        `<td class="nowrap"><button class="inspect small">inspect</button> <a href="${rrd}" download>.rrd</a></td></tr>`;
    }).join("");
    const table = $("#episodes-table");
    table.innerHTML = head + (body || `<tr><td colspan="${COLUMNS.length + 1}" class="muted">no episode matches</td></tr>`);
    for (const th of table.querySelectorAll("th[data-sort]")) {
      th.addEventListener("click", () => {
        const k = th.dataset.sort;
        this.order = this.sort === k && this.order === "asc" ? "desc" : "asc";
        this.sort = k;
        this.offset = 0;
        this.refresh();
      });
    }
    for (const btn of table.querySelectorAll("button.inspect")) {
      btn.addEventListener("click", () => {
        const tr = btn.closest("tr");
        this.inspect(Number(tr.dataset.cell), Number(tr.dataset.episode), btn);
      });
    }
    const last = Math.min(this.offset + PAGE, this.total);
    $("#ep-count").textContent = this.total ? `${this.offset + 1}–${last} of ${this.total}` : "0 episodes";
    $("#ep-prev").disabled = this.offset === 0;
    $("#ep-next").disabled = last >= this.total;
  },

  // Open a stored episode in the inspector: a live episode with the job's exact configuration (same trajectory).
  async inspect(cell, episode, btn) {
    btn.disabled = true;
    try {
      const out = await api("GET", `/api/jobs/${this.job}/episodes/${cell}/${episode}`);
      const ep = await Inspector.create(out.create);
      if (!ep) $("#job-error").textContent = "could not open the episode (see the inspector)";
    } catch (err) {
      $("#job-error").textContent = err.message;
    } finally {
      btn.disabled = false;
    }
  },
};
