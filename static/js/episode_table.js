// The episode table of a job's results page: filtered (cell, planner, unsafe, outcome, terminal reason), sorted
// by any column and paged by the API (GET /api/jobs/{id}/episodes?cell=&planner=&unsafe=&success=&terminal=&sort=
// &order=&offset=&limit=); each row links to its replay in the inspector (#/replay/<job>/<cell>/<episode>: a live
// episode with the job's exact configuration) and to its rerun recording (issue 21 item 3).
import { $, fmt } from "./dom.js";
import { api } from "./api.js";
import { Inspector } from "./inspector.js";

const PAGE = 25;
// [field, header, digits]: the SPEC §8 fields a researcher scans first; every one sorts (server EPISODE_SORT_KEYS).
const COLUMNS = [
  ["cell", "cell", 0], ["episode", "ep.", 0], ["planner", "planner", null], ["lam", "λ", 2], ["rho", "ρ", 2],
  ["seed", "seed", 0], ["success", "success", null], ["terminal", "terminal", null], ["steps", "steps", 0],
  ["distance", "distance (m)", 1], ["hard_brakes", "hard brakes", 0], ["unsafe", "unsafe", null],
  ["min_speed", "min speed", 2], ["mean_plan_ms", "plan (ms)", 1],
];
const FILTERS = ["ep-cell", "ep-planner", "ep-unsafe", "ep-outcome", "ep-terminal"];

export const EpisodeTable = {
  job: null,
  offset: 0,
  sort: null,
  order: "asc",
  total: 0,

  init() {
    for (const id of FILTERS) {
      $("#" + id).addEventListener("change", () => { this.offset = 0; this.refresh(); });
    }
    $("#ep-prev").addEventListener("click", () => { this.offset = Math.max(0, this.offset - PAGE); this.refresh(); });
    $("#ep-next").addEventListener("click", () => { this.offset += PAGE; this.refresh(); });
  },

  start(jobId) {
    this.job = jobId;
    this.offset = 0;
    this.cellsKey = "";
    $("#ep-cell").innerHTML = '<option value="">any</option>';
    $("#ep-planner").innerHTML = '<option value="">any</option>';
    $("#episodes-table").innerHTML = "";
    $("#ep-count").textContent = "";
  },

  // The cell and planner choices from the job's cells (GET /api/jobs/{id}/cells), keeping what is selected.
  setCells(cells) {
    const key = cells.map((c) => c.cell).join(",");
    if (key === this.cellsKey) return;
    this.cellsKey = key;
    const cellSel = $("#ep-cell"), plSel = $("#ep-planner");
    const keep = [cellSel.value, plSel.value];
    cellSel.innerHTML = '<option value="">any</option>' + cells.map((c) =>
      `<option value="${c.cell}">${c.cell}: ${c.planner} · λ ${c.lam} · ρ ${c.rho_sim} · f ${c.expansion}</option>`).join("");
    const planners = [...new Set(cells.map((c) => c.planner))];
    plSel.innerHTML = '<option value="">any</option>' + planners.map((p) => `<option>${p}</option>`).join("");
    [cellSel.value, plSel.value] = keep;
  },

  // Show one cell's episodes (a plot point or a cells-table row was clicked) and bring the table into view.
  showCell(cell) {
    $("#ep-cell").value = String(cell);
    this.offset = 0;
    this.refresh();
    $("#episodes-table").scrollIntoView({ block: "nearest" });
  },

  query() {
    const q = new URLSearchParams({ offset: String(this.offset), limit: String(PAGE) });
    const cell = $("#ep-cell").value;
    const planner = $("#ep-planner").value;
    if (cell) q.set("cell", cell);
    if (planner) q.set("planner", planner);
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
      return `<th class="sortable" data-sort="${k}">${label}${mark}</th>`;
    }).join("") + "<th></th></tr>";
    const body = rows.map((r) => {
      const cells = COLUMNS.map(([k, , d]) => {
        const v = r[k];
        const bad = (k === "unsafe" && v) || (k === "success" && v === false);
        if (typeof v === "boolean") return `<td class="${bad ? "bad" : ""}">${v ? "yes" : "no"}</td>`;
        return `<td>${typeof v === "number" && d !== null ? fmt(v, d) : v ?? "–"}</td>`;
      }).join("");
      const rrd = `/api/jobs/${this.job}/episodes/${r.cell}/${r.episode}/recording.rrd`; // signed on click (api.js)
      const failed = !r.success || r.unsafe;
      // What the replay shows: a failure, a success with a safety violation (issue 29 item 5), or a clean success.
      const what = !r.success ? "replay failure" : r.unsafe ? "replay unsafe success" : "replay";
      return `<tr data-cell="${r.cell}" data-episode="${r.episode}" data-steps="${r.steps}" ` +
        `data-terminal="${r.terminal}" data-unsafe="${r.unsafe}" data-success="${r.success}"` +
        ` class="${failed ? "failure" : ""}">${cells}<td class="nowrap">` +
        `<a class="inspect" href="#/replay/${this.job}/${r.cell}/${r.episode}" title="replay it in the inspector">` +
        `${what}</a> <a class="rrd" href="${rrd}" download>.rrd</a></td></tr>`;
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
    const last = Math.min(this.offset + PAGE, this.total);
    $("#ep-count").textContent = this.total ? `${this.offset + 1}–${last} of ${this.total}` : "0 episodes";
    $("#ep-prev").disabled = this.offset === 0;
    $("#ep-next").disabled = last >= this.total;
  },

  // #/replay/<job>/<cell>/<episode>: a live episode with the job's exact configuration (same trajectory), opened
  // in the inspector in place of the replay address (so Back does not create another).
  async replay(job, cell, episode) {
    try {
      const out = await api("GET", `/api/jobs/${job}/episodes/${cell}/${episode}`);
      await Inspector.create(out.create, { replace: true });
    } catch (err) {
      $("#inspector-error").textContent = `cannot replay episode ${cell}/${episode} of job ${job}: ${err.message}`;
    }
  },
};
