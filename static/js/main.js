// lanechange browser UI: plain JavaScript ES modules, no build step, no external assets.
// Pages (hash routes): #/inspector, #/jobs, #/jobs/<id>.  Everything goes through the HTTP API of server/.
import { $, $$ } from "./dom.js";
import { api, Key } from "./api.js";
import { Inspector, LiveList } from "./inspector.js";
import { EpisodeTable } from "./episode_table.js";
import { Compare } from "./compare.js";
import { Jobs } from "./jobs.js";
import { JobPage } from "./job.js";

const pages = {
  inspector: $("#page-inspector"), jobs: $("#page-jobs"), job: $("#page-job"), compare: $("#page-compare"),
};
let currentPage = null;

function route() {
  const h = location.hash || "#/inspector";
  const m = h.match(/^#\/jobs\/(\d+)/);
  const e = h.match(/^#\/episode\/([0-9a-f]+)/);
  const c = h.match(/^#\/compare\/([0-9a-f,]+)/);
  const replay = h.match(/^#\/replay\/(\d+)\/(\d+)\/(\d+)$/);
  let name = "inspector";
  if (m) name = "job";
  else if (h.startsWith("#/compare")) name = "compare";
  else if (h.startsWith("#/jobs")) name = "jobs";
  for (const [k, el] of Object.entries(pages)) el.hidden = k !== name;
  $$("[data-nav]").forEach((a) => a.classList.toggle("active", a.dataset.nav === (name === "job" ? "jobs" : name)));
  if (currentPage === "jobs" && name !== "jobs") Jobs.stop();
  if (currentPage === "job" && name !== "job") JobPage.stop();
  currentPage = name;
  if (name === "jobs") Jobs.start();
  if (name === "job") JobPage.start(Number(m[1]));
  if (name === "compare") {
    if (c) { Compare.open(c[1].split(",")); $("#nav-compare").href = h; }
    else $("#cmp-error").textContent = "choose the planners to compare in the inspector's form";
  }
  if (name === "inspector") {
    // The address names the episode on screen (#/episode/<id>), so a reload or a shared link finds it again.
    if (replay) EpisodeTable.replay(...replay.slice(1).map(Number));
    else if (e) Inspector.open(e[1]);
    else if (Inspector.id) history.replaceState(null, "", `#/episode/${Inspector.id}`);
    else Inspector.draw();
    LiveList.refresh();
    $("#nav-inspector").href = Inspector.id ? `#/episode/${Inspector.id}` : "#/inspector";
  }
}
window.addEventListener("hashchange", route);

// The header's server line, refreshed: version, live episodes, job runner, and "warming up" while the numba kernels
// compile (GET /health's `warming`).
const HEALTH_POLL_MS = 3000;
const Health = {
  start() { this.poll(); setInterval(() => this.poll(), HEALTH_POLL_MS); },
  async poll() {
    const el = $("#health");
    try {
      const h = await api("GET", "/health");
      const warm = h.warming ? " · warming up the planners (first use compiles them)…" : "";
      el.textContent = `v${h.version} · ${h.live_episodes} live episodes · job runner ` +
        (h.jobs_runner ? "on" : "off") + warm;
      el.classList.toggle("warming", !!h.warming);
      el.dataset.warming = String(!!h.warming);
    } catch (e) {
      el.textContent = "server not answering";
    }
  },
};

async function init() {
  Key.init();
  Inspector.init();
  LiveList.init();
  EpisodeTable.init();
  Compare.init();
  Jobs.init();
  JobPage.init();
  try {
    const p = await api("GET", "/api/planners");
    const sel = $("#episode-form").elements.planner;
    sel.innerHTML = p.planners.map((x) => `<option value="${x.name}" title="${x.description}">${x.name}</option>`).join("");
    const pick = p.planners.find((x) => x.name === "pomcpow") || p.planners[0];
    if (pick) sel.value = pick.name;
    const cmp = $("#compare-planners");
    cmp.innerHTML = sel.innerHTML;
    cmp.size = p.planners.length; // every planner in view (issue 21 item 7)
    for (const o of cmp.options) o.selected = ["pomcpow", "qmdp"].includes(o.value);
  } catch (e) {
    $("#inspector-error").textContent = `cannot list planners: ${e.message}`;
  }
  Health.start();
  api("GET", "/api/views").then((v) => {
    if (v.viser_url) { $("#viser-link").href = v.viser_url; $("#viser-link").hidden = false; }
  }).catch(() => {});
  route();
}

init();
