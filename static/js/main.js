// lanechange browser UI: plain JavaScript ES modules, no build step, no external assets.
// Pages (hash routes): #/inspector, #/jobs, #/jobs/<id>.  Everything goes through the HTTP API of server/.
import { $, $$ } from "./dom.js";
import { api } from "./api.js";
import { Inspector } from "./inspector.js";
import { Jobs } from "./jobs.js";
import { JobPage } from "./job.js";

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
