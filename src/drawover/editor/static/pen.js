// The pen: strokes drawn on a layer over the frame, in the image's own pixels, saved as the example's drawing.
//
// The layer is a canvas the size of the shot's image holding the whole drawing: the drawing loaded from the
// server (a file loaded earlier, or the last stroke's result) and the strokes drawn since. Each stroke, when the
// pen lifts, is sent as the complete layer (a transparent PNG) through ``commit``; the server makes it one edit,
// so Undo takes one stroke back and the layer is then reloaded from the server. Strokes are sent one at a time,
// in order; the next stroke can start while one is being sent.

export const INK = "#151515"; // dark ink, no colours: the pipeline reads ink, not colour

const MIN_STEP = 0.4; // image px: closer pointer samples add nothing

// Width of a stroke at a pointer sample: a pen's pressure thins it down to 15 %, a mouse draws at full size.
export function strokeWidth(size, ev) {
  const p = ev.pressure;
  const pressured = ev.pointerType === "pen" || (ev.pointerType === "touch" && p > 0 && p < 1);
  return pressured ? size * (0.15 + 0.85 * Math.min(1, Math.max(0, p))) : size;
}

export class Pen {
  // canvas: the layer; commit(frame, blob) -> Promise of {drawing, rev}, the drawing's name and revision on the
  // server (the name stays, the revision changes with each stroke); onError(err);
  // onIdle(): every sent stroke has been answered (the layer may be reloaded then).
  constructor(canvas, { commit, onError = () => {}, onIdle = () => {} }) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.commit = commit;
    this.onError = onError;
    this.onIdle = onIdle;
    this.tool = "brush";
    this.sizes = { brush: 3, eraser: 14 };
    this.smoothing = 0.5; // 0: raw pointer; 0.9: a strong stabiliser (Krita's "smoothing")
    this.stroke = null;
    this.queue = Promise.resolve();
    this.pending = 0;
    this.shows = { frame: null, drawing: null, rev: null }; // what the layer holds (besides strokes not answered yet)
    this.loading = null;
    this.loadToken = 0;
  }

  setImageSize(w, h) {
    if (this.canvas.width === w && this.canvas.height === h) return;
    this.canvas.width = w;
    this.canvas.height = h;
    this.shows = { frame: null, drawing: null, rev: null };
  }

  get size() {
    return this.sizes[this.tool];
  }

  set size(v) {
    this.sizes[this.tool] = Math.min(40, Math.max(1, Math.round(v)));
  }

  // A stroke is being drawn or sent: the layer is ahead of the server and must not be reloaded.
  busy() {
    return !!this.stroke || this.pending > 0;
  }

  // Resolves when every stroke sent so far has been answered.
  idle() {
    return this.queue;
  }

  // Show the drawing ``url`` (null: an empty layer) as revision ``rev`` of the drawing ``drawing`` of ``frame``.
  async load(frame, drawing, url, rev = null) {
    const token = ++this.loadToken;
    this.shows = { frame, drawing, rev };
    const { width: w, height: h } = this.canvas;
    if (!url) {
      this.ctx.clearRect(0, 0, w, h);
      this.loading = null;
      return;
    }
    const img = new Image();
    img.src = url;
    this.loading = img.decode();
    try {
      await this.loading;
      if (token !== this.loadToken) return;
      this.ctx.clearRect(0, 0, w, h);
      this.ctx.drawImage(img, 0, 0, w, h); // a drawing on disk may be of another size: it is read scaled too
    } catch {
      if (token !== this.loadToken) return;
      this.shows = { frame: null, drawing: null, rev: null };
      this.onError(new Error(`the browser cannot read the drawing ${drawing}; load it as a PNG to draw on it`));
    } finally {
      if (token === this.loadToken) this.loading = null;
    }
  }

  // Start a stroke at image point ``xy``; false when the layer is not ready to take one.
  begin(ev, xy, frame) {
    if (this.stroke || this.loading || this.shows.frame !== frame) return false;
    const erase = this.tool === "eraser" || (ev.buttons & 32) !== 0; // a stylus's eraser end
    const { width: w, height: h } = this.canvas;
    const s = { x: xy[0], y: xy[1], w: strokeWidth(this.sizes[erase ? "eraser" : "brush"], ev) };
    this.stroke = { frame, erase, size: this.sizes[erase ? "eraser" : "brush"], pts: [s], last: s, before: this.ctx.getImageData(0, 0, w, h) };
    this.paint(() => {
      this.ctx.beginPath();
      this.ctx.arc(s.x, s.y, s.w / 2, 0, 2 * Math.PI);
      this.ctx.fill();
    });
    return true;
  }

  // The pointer moved to image point ``xy`` (call once per coalesced sample).
  extend(ev, xy) {
    const st = this.stroke;
    if (!st) return;
    if (Math.hypot(xy[0] - st.last.x, xy[1] - st.last.y) < MIN_STEP) return;
    const k = this.smoothing;
    const w = strokeWidth(st.size, ev);
    // an exponential moving average of the samples: hand jitter is smoothed away, the line trails a little
    const p = st.last;
    const s = { x: p.x + (xy[0] - p.x) * (1 - k), y: p.y + (xy[1] - p.y) * (1 - k), w: p.w + (w - p.w) * (1 - k) };
    st.last = s;
    this.add(s);
  }

  // The pen lifted at ``xy``: the stroke catches up with the pointer and is sent. Returns true if one ended.
  end(xy) {
    const st = this.stroke;
    if (!st) return false;
    if (xy && Math.hypot(xy[0] - st.last.x, xy[1] - st.last.y) >= MIN_STEP) this.add({ x: xy[0], y: xy[1], w: st.last.w });
    const n = st.pts.length;
    if (n >= 2) this.segment(mid(st.pts[n - 2], st.pts[n - 1]), null, st.pts[n - 1], st.pts[n - 1].w);
    this.stroke = null;
    this.send(st.frame);
    return true;
  }

  // Drop the stroke being drawn (Esc, a pinch starting).
  cancel() {
    const st = this.stroke;
    if (!st) return;
    this.ctx.putImageData(st.before, 0, 0);
    this.stroke = null;
  }

  add(s) {
    const pts = this.stroke.pts;
    pts.push(s);
    const n = pts.length;
    // a quadratic curve through the midpoints, with the samples as control points: no corners
    if (n === 2) this.segment(pts[0], null, mid(pts[0], pts[1]), pts[0].w);
    else this.segment(mid(pts[n - 3], pts[n - 2]), pts[n - 2], mid(pts[n - 2], pts[n - 1]), pts[n - 2].w);
  }

  segment(a, ctrl, b, w) {
    this.paint(() => {
      this.ctx.lineWidth = w;
      this.ctx.beginPath();
      this.ctx.moveTo(a.x, a.y);
      if (ctrl) this.ctx.quadraticCurveTo(ctrl.x, ctrl.y, b.x, b.y);
      else this.ctx.lineTo(b.x, b.y);
      this.ctx.stroke();
    });
  }

  paint(draw) {
    const c = this.ctx;
    c.save();
    c.globalCompositeOperation = this.stroke.erase ? "destination-out" : "source-over";
    c.strokeStyle = c.fillStyle = INK;
    c.lineCap = c.lineJoin = "round";
    draw();
    c.restore();
  }

  send(frame) {
    // toBlob copies the layer now; the strokes drawn while it is sent are not in this one
    const blob = new Promise((resolve) => this.canvas.toBlob(resolve, "image/png"));
    this.pending += 1;
    this.queue = this.queue.then(async () => {
      try {
        const { drawing, rev } = await this.commit(frame, await blob);
        if (this.shows.frame === frame) this.shows = { frame, drawing, rev };
      } catch (err) {
        this.shows = { frame: null, drawing: null, rev: null }; // reload what the server has
        this.onError(err);
      } finally {
        this.pending -= 1;
        this.canvas.dataset.answered = (Number(this.canvas.dataset.answered) || 0) + 1; // strokes the server answered
        if (!this.pending && !this.stroke) this.onIdle();
      }
    });
  }

  // The brush outline at image point ``xy`` in ``svg`` (the overlay, in image coordinates); null hides it.
  cursor(svg, xy, strokePx) {
    let c = svg.querySelector(".pen-cursor");
    if (!xy) {
      if (c) c.remove();
      return;
    }
    if (!c) {
      c = document.createElementNS("http://www.w3.org/2000/svg", "circle");
      c.setAttribute("class", "pen-cursor");
      svg.append(c);
    }
    c.setAttribute("cx", xy[0]);
    c.setAttribute("cy", xy[1]);
    c.setAttribute("r", Math.max(this.size / 2, strokePx));
    c.setAttribute("stroke-width", strokePx);
    c.classList.toggle("eraser", this.tool === "eraser");
  }
}

function mid(a, b) {
  return { x: (a.x + b.x) / 2, y: (a.y + b.y) / 2, w: (a.w + b.w) / 2 };
}
