// A job's results page (#/jobs/<id>): progress, interactive plots (result_plot.js) and the server's SVG / PNG
// figures as downloads, cells (a row opens its episodes), episodes (episode_table.js).
import { $, fmt } from "./dom.js";
import { api } from "./api.js";
import { fmtEta } from "./jobs.js";
import { EpisodeTable } from "./episode_table.js";
import { ResultPlot } from "./result_plot.js";
import { BrakeHistogram } from "./brake_histogram.js";

const CELL_COLUMNS = [
  ["cell", 0], ["planner", null], ["lam", 2], ["rho_sim", 2], ["rho_plan", 2], ["expansion", 2], ["n", 0],
  ["errors", 0], ["success_fraction", 3], ["success_fraction_se", 3], ["unsafe_fraction", 3],
  ["unsafe_fraction_se", 3], ["hard_brakes_per_km", 3], ["hard_brakes_per_km_se", 3], ["hard_brakes_per_km_boot_se", 3],
  ["hard_brakes_per_km_boot_lo", 3], ["hard_brakes_per_km_boot_hi", 3], ["hard_brakes_per_km_total", 3],
  ["hard_brakes_per_km_total_se", 3], ["safe_success_fraction", 3],
  ["safe_success_fraction_se", 3], ["hoeffding_68", 3], ["mean_steps", 1], ["mean_plan_ms", 1], ["max_plan_ms", 1],
];
const CELL_SKIP = ["job_id", "study"];
// Header tooltips (the header text is the cells.csv column name).
const CELL_TITLES = {
  hard_brakes_per_km: "hard brakes/km (mean of episodes)",
  hard_brakes_per_km_se: "standard error of hard brakes/km (mean of episodes)",
  hard_brakes_per_km_boot_se: "bootstrap standard error of hard brakes/km (mean of episodes, seeded)",
  hard_brakes_per_km_boot_lo: "lower end of the 95 % bootstrap interval of hard brakes/km (mean of episodes)",
  hard_brakes_per_km_boot_hi: "upper end of the 95 % bootstrap interval of hard brakes/km (mean of episodes)",
  hard_brakes_per_km_total: "hard brakes/km (total ratio)",
  hard_brakes_per_km_total_se: "standard error of hard brakes/km (total ratio, delta method)",
};

export const JobPage = {
  id: null,
  source: null,
  timer: null,
  lastDone: -1,

  init() {
    ResultPlot.init();
    BrakeHistogram.init();
    ResultPlot.onPick = (cell) => { BrakeHistogram.show(cell); EpisodeTable.showCell(cell); };
    $("#cells-table").addEventListener("click", (e) => {
      const tr = e.target.closest("tr[data-cell]");
      if (tr) { BrakeHistogram.show(Number(tr.dataset.cell)); EpisodeTable.showCell(Number(tr.dataset.cell)); }
    });
  },

  start(id) {
    this.stop();
    this.id = id;
    this.lastDone = -1;
    $("#job-title").textContent = `Job ${id}`;
    $("#job-cells-csv").href = `/api/jobs/${id}/cells?format=csv`;
    $("#job-episodes-csv").href = `/api/jobs/${id}/episodes?format=csv`;
    $("#job-error").textContent = "";
    $("#plots").innerHTML = '<li class="muted">Plots appear when episodes are stored.</li>';
    ResultPlot.start(id);
    $("#cells-table").innerHTML = "";
    $("#job-cancel").onclick = () => this.cancel();
    EpisodeTable.start(id);
    BrakeHistogram.start(id);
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
      (j.status === "running" ? ` · ETA ${fmtEta(j.eta_s)}` : "") + (j.error ? ` · ${j.error}` : "") +
      ` · code lanechange ${j.code_version}, kernels ${j.kernel_hash}`;
    st.dataset.status = j.status;
    $("#job-cancel").hidden = !["queued", "running"].includes(j.status);
    const finished = ["done", "failed", "cancelled"].includes(j.status);
    if (j.done !== this.lastDone && (finished || j.done - this.lastDone >= Math.max(1, j.total / 20))) {
      this.lastDone = j.done;
      this.loadResults();
    }
    if (finished) this.stop();
  },

  async loadResults() {
    const id = this.id;
    try {
      const cells = await api("GET", `/api/jobs/${id}/cells`);
      this.drawCells(cells.cells);
      EpisodeTable.setCells(cells.cells);
      await ResultPlot.setCells(cells.cells);
      await BrakeHistogram.load();
    } catch (e) {
      $("#job-error").textContent = e.message;
    }
    EpisodeTable.refresh();
    try {
      const out = await api("GET", `/api/jobs/${id}/plots`);
      this.drawPlots(out.plots || []);
    } catch (e) {
      if (e.status !== 404) $("#plots").innerHTML = `<p class="form-error">${e.message}</p>`;
    }
  },

  // The server's figures (jobs.plots, as in the paper) as SVG and PNG downloads.
  drawPlots(plots) {
    $("#plots").innerHTML = plots.map((p) => `<li data-plot="${p.name}">${p.title}: ` +
      `<a href="${p.svg}" target="_blank" rel="noopener">SVG</a> · <a href="${p.png}" download>PNG</a></li>`).join("") ||
      '<li class="muted">no figures for this grid yet</li>';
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
      html += `<tr data-cell="${c.cell}" title="show this cell's episodes">` + cols.map(([k, d]) => {
        const v = c[k];
        return `<td>${typeof v === "number" && d !== null ? fmt(v, d) : v ?? "–"}</td>`;
      }).join("") + "</tr>";
    }
    $("#cells-table").innerHTML = html;
  },
};
