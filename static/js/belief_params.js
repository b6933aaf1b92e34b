// Belief per parameter: for one car, the weighted particle histogram of each of the 8 IDM/MOBIL parameters and of
// the aggressiveness (GET /api/episodes/{id}/history/{k}/parameters), the true value as a white line, the posterior
// mean dashed. A car without particles yet (it just entered) says so instead of showing an empty chart.
import { $, fmt } from "./dom.js";

const W = 150, H = 70, PAD = 8; // one small chart, CSS pixels

export function drawParameters(out, pickId) {
  const sel = $("#param-car");
  const box = $("#params");
  box.innerHTML = "";
  sel.hidden = !out || out.kind === "none"; // no belief: no car to choose (issue 21 item 7)
  if (!out || out.kind === "none") {
    sel.innerHTML = "";
    box.innerHTML = '<p class="muted">this planner keeps no belief (it plans with the true parameters)</p>';
    return;
  }
  const ids = out.cars.map((c) => String(c.id));
  const keep = ids.includes(pickId) ? pickId : ids[0];
  sel.innerHTML = out.cars.map((c) => `<option value="${c.id}">car #${c.id}${c.tracked ? "" : " (just entered)"}` +
    "</option>").join("");
  if (!out.cars.length) { box.innerHTML = '<p class="muted">no other cars in the scene</p>'; return; }
  sel.value = keep;
  const car = out.cars.find((c) => String(c.id) === keep);
  box.dataset.car = keep;
  if (!car.tracked) {
    box.innerHTML = `<p class="muted" data-untracked="1">car #${car.id}: ${car.reason}</p>`;
    return;
  }
  for (const p of car.parameters) {
    const div = document.createElement("div");
    div.className = "param";
    div.innerHTML = `<div class="title">${p.name} · true ${fmt(p.true, 2)} · mean ${fmt(p.mean, 2)}</div>`;
    const cv = document.createElement("canvas");
    cv.width = 2 * W; cv.height = 2 * H;
    div.appendChild(cv);
    box.appendChild(div);
    const g = cv.getContext("2d");
    g.scale(2, 2);
    const lo = p.edges[0], hi = p.edges[p.edges.length - 1];
    const X = (v) => PAD + ((v - lo) / (hi - lo || 1)) * (W - 2 * PAD);
    const top = Math.max(...p.weights, 1e-9);
    g.fillStyle = "#4fa3ff";
    for (let k = 0; k < p.weights.length; k++) {
      const h = (H - 22) * p.weights[k] / top;
      g.fillRect(X(p.edges[k]) + 0.5, H - 12 - h, X(p.edges[k + 1]) - X(p.edges[k]) - 1, h);
    }
    g.fillStyle = "#8d96a3"; g.font = "9px sans-serif";
    g.fillText(fmt(lo, 2), PAD - 4, H - 2);
    g.fillText(fmt(hi, 2), W - PAD - 22, H - 2);
    g.setLineDash([3, 2]); g.strokeStyle = "#d0d0d0";
    g.beginPath(); g.moveTo(X(p.mean), 4); g.lineTo(X(p.mean), H - 12); g.stroke(); g.setLineDash([]);
    g.strokeStyle = "#ffffff"; g.lineWidth = 2;
    g.beginPath(); g.moveTo(X(p.true), 2); g.lineTo(X(p.true), H - 12); g.stroke();
  }
}
