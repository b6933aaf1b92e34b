// Zoom and pan of the top-down scene (issue 21 item 5), along the road only (issue 29 item 1: the lanes always fill
// the height): the wheel zooms about the cursor's place on the road, a drag pans along it, a reset button returns
// to the whole range. One SceneZoom may serve several canvases (compare: one shared zoom).
const ZOOM_STEP = 1.2; // one wheel notch
const ZOOM_MIN = 1;
const ZOOM_MAX = 40;
const DRAG_PX = 3; // a press that moves less than this is a click (picks a value circle), not a pan

export class SceneZoom {
  // `redraw()` draws every canvas again; `frameOf(canvas)` is the frame drawScene returned for it last.
  constructor(redraw, frameOf) {
    this.view = { zoom: 1, panX: 0 };
    this.redraw = redraw;
    this.frameOf = frameOf;
    this.dragged = false;
  }

  reset() {
    this.view = { zoom: 1, panX: 0 };
    this.redraw();
  }

  attach(canvas) {
    canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      this.zoomAt(canvas, e.offsetX, e.deltaY < 0 ? ZOOM_STEP : 1 / ZOOM_STEP);
    }, { passive: false });
    canvas.addEventListener("pointerdown", (e) => {
      const start = [e.clientX, e.clientY];
      let last = start;
      this.dragged = false;
      const move = (ev) => {
        if (Math.hypot(ev.clientX - start[0], ev.clientY - start[1]) >= DRAG_PX) this.dragged = true;
        if (!this.dragged) return;
        this.panBy(canvas, ev.clientX - last[0]);
        last = [ev.clientX, ev.clientY];
      };
      const up = () => { window.removeEventListener("pointermove", move); window.removeEventListener("pointerup", up); };
      window.addEventListener("pointermove", move);
      window.addEventListener("pointerup", up);
    });
  }

  // Zoom by `factor` keeping the place on the road under x = px (CSS px) where it is.
  zoomAt(canvas, px, factor) {
    const f = this.frameOf(canvas);
    if (!f) return;
    const zoom = Math.min(ZOOM_MAX, Math.max(ZOOM_MIN, this.view.zoom * factor));
    const k = zoom / this.view.zoom;
    const xw = f.xmin + px / f.sx; // metres under the cursor
    const range = f.cssW / f.sx / k;
    const xmin = xw - px / (f.sx * k);
    const cx0 = f.xmin + f.cssW / f.sx / 2 - this.view.panX; // the ego-centred middle at no pan
    this.view = { zoom, panX: zoom === ZOOM_MIN ? 0 : xmin + range / 2 - cx0 };
    this.redraw();
  }

  panBy(canvas, dx) {
    const f = this.frameOf(canvas);
    if (!f) return;
    this.view = { ...this.view, panX: this.view.panX - dx / f.sx };
    this.redraw();
  }

  // True once after a drag, so the click that ends it does not also pick a node.
  consumeDrag() {
    const d = this.dragged;
    this.dragged = false;
    return d;
  }
}
