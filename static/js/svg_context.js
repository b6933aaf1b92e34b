// An SVG recorder with the part of the canvas 2-D API the scene draws with (scene_canvas.js): paths of lines,
// rects and arcs, filled or stroked, dashes and text. drawScene draws into it as into a canvas, so the exported
// SVG is the scene as shown (issue 29 item 4). Text is measured with a real canvas, so labels land where they do
// on screen.
const esc = (t) => String(t).replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;");
const num = (v) => (Math.round(v * 100) / 100).toString();

// "rgba(r,g,b,a)" -> ["rgb(r,g,b)", a] (SVG 1.1 readers want the opacity apart); other colours as they are.
function paint(c) {
  const m = /^rgba\(([^,]+),([^,]+),([^,]+),([^)]+)\)$/.exec(String(c).replace(/\s+/g, ""));
  return m ? [`rgb(${m[1]},${m[2]},${m[3]})`, Number(m[4])] : [c, 1];
}

export class SvgContext {
  constructor(width, height) {
    this.width = width;
    this.height = height;
    this.parts = [];
    this.d = [];
    this.fillStyle = "#000";
    this.strokeStyle = "#000";
    this.lineWidth = 1;
    this.font = "10px sans-serif";
    this.dash = [];
    this.measurer = document.createElement("canvas").getContext("2d");
  }

  setTransform() {} // drawn in CSS pixels: the SVG's own units
  setLineDash(d) { this.dash = d.slice(); }
  beginPath() { this.d = []; }
  moveTo(x, y) { this.d.push(`M${num(x)} ${num(y)}`); }
  lineTo(x, y) { this.d.push(`L${num(x)} ${num(y)}`); }
  closePath() { this.d.push("Z"); }
  rect(x, y, w, h) { this.d.push(`M${num(x)} ${num(y)}h${num(w)}v${num(h)}h${num(-w)}Z`); }

  // A whole circle only (the scene draws no other arcs): two half arcs.
  arc(x, y, r) {
    this.d.push(`M${num(x - r)} ${num(y)}a${num(r)} ${num(r)} 0 1 0 ${num(2 * r)} 0a${num(r)} ${num(r)} 0 1 0 ${num(-2 * r)} 0`);
  }

  strokeAttrs() {
    const [c, a] = paint(this.strokeStyle);
    return `fill="none" stroke="${c}"${a < 1 ? ` stroke-opacity="${a}"` : ""} stroke-width="${num(this.lineWidth)}"` +
      (this.dash.length ? ` stroke-dasharray="${this.dash.join(" ")}"` : "");
  }

  fillAttrs() {
    const [c, a] = paint(this.fillStyle);
    return `fill="${c}"${a < 1 ? ` fill-opacity="${a}"` : ""}`;
  }

  stroke() { if (this.d.length) this.parts.push(`<path d="${this.d.join("")}" ${this.strokeAttrs()}/>`); }
  fill() { if (this.d.length) this.parts.push(`<path d="${this.d.join("")}" ${this.fillAttrs()}/>`); }
  fillRect(x, y, w, h) {
    this.parts.push(`<rect x="${num(x)}" y="${num(y)}" width="${num(w)}" height="${num(h)}" ${this.fillAttrs()}/>`);
  }
  strokeRect(x, y, w, h) {
    this.parts.push(`<rect x="${num(x)}" y="${num(y)}" width="${num(w)}" height="${num(h)}" ${this.strokeAttrs()}/>`);
  }

  measureText(text) { this.measurer.font = this.font; return this.measurer.measureText(text); }

  fillText(text, x, y) {
    const [size, ...family] = this.font.split(" ");
    this.parts.push(`<text x="${num(x)}" y="${num(y)}" font-size="${size}" font-family="${family.join(" ")}" ` +
      `${this.fillAttrs()}>${esc(text)}</text>`);
  }

  toString() {
    return `<svg xmlns="http://www.w3.org/2000/svg" width="${this.width}" height="${this.height}" ` +
      `viewBox="0 0 ${this.width} ${this.height}">${this.parts.join("")}</svg>`;
  }
}
