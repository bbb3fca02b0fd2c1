// Zoom and pan of the picture. The stage (frame, drawing, overlays) is scaled and moved with one CSS transform,
// so every pointer position read through getBoundingClientRect is still in image pixels: anchors, pose drags,
// the pen and snapping need no change. Wheel zooms about the cursor (a trackpad pinch arrives as Ctrl+wheel),
// two fingers pinch and pan, Space+drag and middle-drag pan, 0 fits the picture again.

const MIN_ZOOM = 0.5;
const MAX_ZOOM = 16;
const KEEP_PX = 48; // this much of the picture always stays on screen

export class Viewport {
  // container: the element that clips the stage and takes the gestures; onChange() after every change of view;
  // onSpaceTap(): Space pressed and released without a drag (the editor plays then); onPinchStart(): two fingers
  // came down (whatever the first finger started is cancelled).
  constructor(container, stage, { onChange = () => {}, onSpaceTap = () => {}, onPinchStart = () => {} } = {}) {
    this.container = container;
    this.stage = stage;
    this.onChange = onChange;
    this.onSpaceTap = onSpaceTap;
    this.onPinchStart = onPinchStart;
    this.zoom = 1;
    this.tx = 0;
    this.ty = 0;
    this.space = null; // while Space is held: {panned}
    this.pan = null; // {id, x, y}
    this.touches = new Map(); // touch pointer id -> [x, y]
    this.pinch = null; // {dist, mid}
    this.queued = false;
    stage.style.transformOrigin = "0 0";
    container.addEventListener("wheel", (ev) => this.wheel(ev), { passive: false });
    container.addEventListener("pointerdown", (ev) => this.down(ev), true);
    container.addEventListener("pointermove", (ev) => this.move(ev), true);
    for (const type of ["pointerup", "pointercancel"]) container.addEventListener(type, (ev) => this.up(ev), true);
    // no middle-click autoscroll or paste
    container.addEventListener("mousedown", (ev) => ev.button === 1 && ev.preventDefault());
    container.addEventListener("auxclick", (ev) => ev.button === 1 && ev.preventDefault());
    window.addEventListener("keyup", (ev) => this.keyup(ev));
    window.addEventListener("blur", () => this.endSpace(false));
  }

  // Back to the whole picture, centred (key 0, the Fit button).
  reset() {
    this.zoom = 1;
    this.tx = 0;
    this.ty = 0;
    this.apply();
  }

  // Zoom by ``factor`` keeping the image point under the screen point (clientX, clientY) where it is.
  zoomAt(clientX, clientY, factor) {
    const z = Math.min(MAX_ZOOM, Math.max(MIN_ZOOM, this.zoom * factor));
    const r = this.stage.getBoundingClientRect();
    const k = 1 - z / this.zoom;
    this.tx += (clientX - r.left) * k;
    this.ty += (clientY - r.top) * k;
    this.zoom = z;
    this.apply();
  }

  panBy(dx, dy) {
    this.tx += dx;
    this.ty += dy;
    this.apply();
  }

  apply() {
    // keep a strip of the picture inside the container, wherever it was thrown
    const s = this.stage;
    const cw = this.container.clientWidth;
    const ch = this.container.clientHeight;
    const w = s.offsetWidth * this.zoom;
    const h = s.offsetHeight * this.zoom;
    this.tx = Math.min(cw - KEEP_PX - s.offsetLeft, Math.max(KEEP_PX - w - s.offsetLeft, this.tx));
    this.ty = Math.min(ch - KEEP_PX - s.offsetTop, Math.max(KEEP_PX - h - s.offsetTop, this.ty));
    s.style.transform = this.zoom === 1 && !this.tx && !this.ty ? "" : `translate(${this.tx}px, ${this.ty}px) scale(${this.zoom})`;
    this.container.dataset.zoom = this.zoom.toFixed(3);
    if (!this.queued) {
      this.queued = true;
      requestAnimationFrame(() => {
        this.queued = false;
        this.onChange(this.zoom);
      });
    }
  }

  wheel(ev) {
    ev.preventDefault();
    const unit = ev.deltaMode === 1 ? 16 : ev.deltaMode === 2 ? 400 : 1;
    const rate = ev.ctrlKey ? 0.01 : 0.002; // a pinch's deltas are small; a wheel notch is ~100
    this.zoomAt(ev.clientX, ev.clientY, Math.exp(-ev.deltaY * unit * rate));
  }

  // Space held: the next drag pans (Krita, Photoshop). Returns true when the key was taken.
  keydown(ev) {
    if (ev.key === " ") {
      ev.preventDefault();
      if (!this.space) this.space = { panned: false };
      this.container.classList.add("panning");
      return true;
    }
    if (ev.key === "0") {
      this.reset();
      return true;
    }
    return false;
  }

  keyup(ev) {
    if (ev.key !== " " || !this.space) return;
    ev.preventDefault();
    this.endSpace(true);
  }

  endSpace(tap) {
    const s = this.space;
    this.space = null;
    this.container.classList.remove("panning");
    if (tap && s && !s.panned && !this.pan) this.onSpaceTap();
  }

  down(ev) {
    if (ev.pointerType === "touch") {
      this.touches.set(ev.pointerId, [ev.clientX, ev.clientY]);
      if (this.touches.size === 2) {
        this.pinch = this.pinchState();
        this.onPinchStart();
        ev.stopPropagation();
        return;
      }
    }
    if (ev.button === 1 || (ev.button === 0 && this.space)) {
      ev.preventDefault();
      ev.stopPropagation();
      this.pan = { id: ev.pointerId, x: ev.clientX, y: ev.clientY };
      if (this.space) this.space.panned = true;
      this.container.setPointerCapture(ev.pointerId);
      this.container.classList.add("panning");
    }
  }

  move(ev) {
    if (this.pinch && this.touches.has(ev.pointerId)) {
      ev.stopPropagation();
      this.touches.set(ev.pointerId, [ev.clientX, ev.clientY]);
      const now = this.pinchState();
      this.panBy(now.mid[0] - this.pinch.mid[0], now.mid[1] - this.pinch.mid[1]);
      this.zoomAt(now.mid[0], now.mid[1], now.dist / this.pinch.dist);
      this.pinch = now;
      return;
    }
    if (!this.pan || ev.pointerId !== this.pan.id) return;
    ev.stopPropagation();
    this.panBy(ev.clientX - this.pan.x, ev.clientY - this.pan.y);
    this.pan.x = ev.clientX;
    this.pan.y = ev.clientY;
  }

  up(ev) {
    if (this.touches.delete(ev.pointerId) && this.pinch) {
      ev.stopPropagation();
      if (this.touches.size < 2) this.pinch = null;
      return;
    }
    if (!this.pan || ev.pointerId !== this.pan.id) return;
    ev.stopPropagation();
    this.pan = null;
    if (this.container.hasPointerCapture(ev.pointerId)) this.container.releasePointerCapture(ev.pointerId);
    if (!this.space) this.container.classList.remove("panning");
  }

  pinchState() {
    const [a, b] = [...this.touches.values()];
    return { dist: Math.max(1, Math.hypot(a[0] - b[0], a[1] - b[1])), mid: [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2] };
  }
}
