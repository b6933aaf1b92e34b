// The job page's per-cell histogram of per-episode hard brakes per km (GET /api/jobs/<id>/brake-histograms,
// jobs.aggregate.rate_histogram): the bar of episodes that never braked, then the braking episodes' rates, so the
// tail that drives a cell's mean is in view (issue 32 item 4).  Drawn as a small inline SVG, one cell at a time.
import { $, fmt } from "./dom.js";
import { api } from "./api.js";

const W = 460, H = 180, PAD = { l: 44, r: 10, t: 10, b: 34 };

export const BrakeHistogram = {
  id: null,
  cells: [],

  init() {
    $("#hist-cell").addEventListener("change", () => this.draw());
  },

  start(id) {
    this.id = id;
    this.cells = [];
    $("#hist-cell").innerHTML = "";
    $("#brake-hist").innerHTML = '<p class="muted">The histogram appears when episodes are stored.</p>';
  },

  async load() {
    const id = this.id;
    const out = await api("GET", `/api/jobs/${id}/brake-histograms`);
    if (id !== this.id) return;
    const keep = $("#hist-cell").value;
    this.cells = out.cells;
    $("#hist-cell").innerHTML = this.cells.map((c) =>
      `<option value="${c.cell}">${c.cell}: ${c.planner} · λ ${c.lam} · ρ ${c.rho_sim} · f ${c.expansion}</option>`).join("");
    if (keep !== "" && this.cells.some((c) => String(c.cell) === keep)) $("#hist-cell").value = keep;
    this.draw();
  },

  // Show one cell (a plot point or a cells-table row was clicked).
  show(cell) {
    if (!this.cells.some((c) => c.cell === cell)) return;
    $("#hist-cell").value = String(cell);
    this.draw();
  },

  draw() {
    const c = this.cells.find((x) => String(x.cell) === $("#hist-cell").value);
    const box = $("#brake-hist");
    if (!c || !c.n) { box.innerHTML = '<p class="muted">no episodes stored for this cell yet</p>'; return; }
    // Bar 0 is the episodes without a hard brake; bars 1.. the braking episodes' rate bins.
    const bars = [{ label: "0", count: c.zero, title: `${c.zero} episodes without a hard brake` }];
    c.counts.forEach((k, i) => bars.push({
      label: fmt(c.edges[i + 1], 1), count: k,
      title: `${k} episodes with ${fmt(c.edges[i], 2)}–${fmt(c.edges[i + 1], 2)} hard brakes/km`,
    }));
    // A log scale (count + 1) keeps a single braking episode visible beside hundreds that never braked.
    const top = Math.log10(Math.max(...bars.map((b) => b.count)) + 1);
    const bw = (W - PAD.l - PAD.r) / bars.length, ph = H - PAD.t - PAD.b;
    let svg = `<svg id="brake-hist-svg" viewBox="0 0 ${W} ${H}" width="${W}" height="${H}" role="img" ` +
      `aria-label="histogram of hard brakes per km per episode, cell ${c.cell}">`;
    bars.forEach((b, i) => {
      const h = top > 0 ? (ph * Math.log10(b.count + 1)) / top : 0;
      const x = PAD.l + i * bw, y = PAD.t + ph - h;
      svg += `<rect class="hist-bar${i === 0 ? " hist-zero" : ""}" data-count="${b.count}" x="${x + 1}" y="${y}" ` +
        `width="${Math.max(bw - 2, 1)}" height="${h}"><title>${b.title}</title></rect>`;
      svg += `<text x="${x + bw / 2}" y="${H - PAD.b + 12}" text-anchor="middle" font-size="9">${b.label}</text>`;
      if (b.count) svg += `<text x="${x + bw / 2}" y="${y - 2}" text-anchor="middle" font-size="9">${b.count}</text>`;
    });
    svg += `<line x1="${PAD.l}" y1="${PAD.t + ph}" x2="${W - PAD.r}" y2="${PAD.t + ph}" stroke="currentColor"/>`;
    svg += `<text x="${PAD.l + (W - PAD.l - PAD.r) / 2}" y="${H - 4}" text-anchor="middle" font-size="10">` +
      "hard brakes per km in the episode (bin's upper edge; log-scaled counts)</text>";
    svg += `<text x="10" y="${PAD.t + ph / 2}" font-size="10" transform="rotate(-90 10 ${PAD.t + ph / 2})" ` +
      'text-anchor="middle">episodes</text></svg>';
    const braked = c.n - c.zero;
    box.innerHTML = svg + `<p class="muted small" id="brake-hist-note">${braked} of ${c.n} episodes braked hard` +
      " at least once; each braking episode adds its rate / n to the cell's mean.</p>";
  },
};
