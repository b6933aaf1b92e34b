// DOM, number formatting and colour helpers shared by the pages.
export const $ = (sel, root = document) => root.querySelector(sel);
export const $$ = (sel, root = document) => Array.from(root.querySelectorAll(sel));
export const fmt = (v, d = 2) => (v === null || v === undefined || Number.isNaN(v) ? "–" : Number(v).toFixed(d));

export const rgb = (c, a = 1) => (a >= 1 ? `rgb(${c[0]},${c[1]},${c[2]})` : `rgba(${c[0]},${c[1]},${c[2]},${a})`);
export function aggColor(t) {
  if (t === null || t === undefined || Number.isNaN(t)) return [150, 150, 150];
  t = Math.min(1, Math.max(0, t));
  return [40 + t * (235 - 40), 110 + t * (40 - 110), 255 + t * (40 - 255)].map(Math.round);
}

