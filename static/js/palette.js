// The one palette of planners (issue 29 item 2): static/palette.json, which Python reads too (jobs/palette.py), so
// a planner has one hue in the UI, the figures, the reports and viser. The UI draws on a dark background: the
// palette's "dark" tones (each at a contrast of at least 3:1 against it).
import PALETTE from "../palette.json" with { type: "json" };

export { PALETTE };
export const PLOT_BACKGROUND = PALETTE.backgrounds.dark;

// A planner's colour on the dark UI; a planner outside the palette gets one of the "other" greys by its name.
export function plannerColor(name) {
  const st = PALETTE.planners[name];
  if (st) return st.dark;
  const others = PALETTE.other.dark;
  let h = 0;
  for (const ch of name) h += ch.codePointAt(0);
  return others[h % others.length];
}

// WCAG 2 contrast ratio of two "#rrggbb" (or "rgb(r,g,b)") colours, as jobs/palette.py computes it.
export function contrast(a, b) {
  const lum = (c) => {
    const v = c.startsWith("#") ? [1, 3, 5].map((k) => parseInt(c.slice(k, k + 2), 16)) : c.match(/\d+/g).map(Number);
    const lin = (x) => (x / 255 <= 0.03928 ? x / 255 / 12.92 : ((x / 255 + 0.055) / 1.055) ** 2.4);
    return 0.2126 * lin(v[0]) + 0.7152 * lin(v[1]) + 0.0722 * lin(v[2]);
  };
  const [hi, lo] = [lum(a), lum(b)].sort((x, y) => y - x);
  return (hi + 0.05) / (lo + 0.05);
}
