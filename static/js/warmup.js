// Cold start without silence (issue 21 item 6): while the server's start-up warm-up compiles the numba kernels
// (server/warmup.py), a banner under the header says which group is compiling, how many are done and the ETA
// (GET /api/warmup), and the planner controls stay disabled until the planner they would start is warm; the server
// answers 503 + Retry-After to an episode of a planner not warm yet.  Self-contained: index.html loads it.
const POLL_MS = 1000;
const SHOW_READY_MS = 4000; // how long "kernels ready" stays up once the warm-up ends
const CONTROLS = [
  // [button, the planners it would start]
  ["#create-episode", () => [document.querySelector("#episode-form")?.elements.planner?.value].filter(Boolean)],
  ["#compare-btn", () => Array.from(document.querySelector("#compare-planners")?.selectedOptions || [], (o) => o.value)],
];

const banner = document.createElement("div");
banner.id = "warmup-banner";
banner.setAttribute("role", "status");
banner.hidden = true;
banner.style.cssText = "padding:4px 12px;background:#fff4d6;color:#5b4300;border-bottom:1px solid #e8d08a;font-size:13px";
document.querySelector("header")?.after(banner);

function describe(w) {
  if (w.ready) return w.error ? `warm-up failed (${w.error}); kernels compile on first use` : `kernels ready (${w.seconds} s)`;
  const eta = w.eta_s === null ? "" : `, about ${Math.ceil(w.eta_s)} s left`;
  const now = w.current ? `compiling ${w.current}` : "starting";
  const ready = w.planners_ready.length ? ` · ready: ${w.planners_ready.join(", ")}` : "";
  return `Warming up the planners' numba kernels: ${now} (${w.done}/${w.total} groups done${eta})${ready}`;
}

function gate(w) {
  for (const [sel, planners] of CONTROLS) {
    const el = document.querySelector(sel);
    if (!el) continue;
    const cold = !w.ready && planners().some((p) => !w.planners_ready.includes(p));
    if (cold) {
      el.disabled = true;
      el.dataset.warmupDisabled = "1";
      el.title = "this planner's kernels are still compiling (see the banner)";
    } else if (el.dataset.warmupDisabled) {
      el.disabled = false;
      delete el.dataset.warmupDisabled;
      el.removeAttribute("title");
    }
  }
}

let last = null; // the latest status

async function poll() {
  let w;
  try {
    const res = await fetch("/api/warmup");
    if (!res.ok) throw new Error(`HTTP ${res.status}`);
    w = await res.json();
  } catch (e) {
    setTimeout(poll, POLL_MS); // server restarting: try again
    return;
  }
  last = w;
  banner.textContent = describe(w);
  banner.dataset.ready = String(w.ready);
  gate(w);
  if (!w.ready) {
    banner.hidden = false;
    setTimeout(poll, POLL_MS);
  } else if (!banner.hidden) {
    setTimeout(() => { banner.hidden = true; }, SHOW_READY_MS);
  }
}

// Re-gate as soon as the planner choice changes while warming.
document.addEventListener("change", (ev) => {
  if (last && !last.ready && ev.target.closest?.("#episode-form, #compare-planners")) gate(last);
});
poll();
