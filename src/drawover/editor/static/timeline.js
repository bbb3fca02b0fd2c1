// The timeline: frame ticks, the playhead, and each drawing's frame with its ease-in/ease-out range.

export class Timeline {
  // el: the container; first/last: the shot's frames; callbacks:
  //   onScrub(frame), onSelect(frame), onRange(frame, {before, after}, final)
  constructor(el, callbacks) {
    this.el = el;
    this.cb = callbacks;
    this.first = 0;
    this.last = 1;
    this.frame = 0;
    this.examples = [];
    this.selected = null;
    this.drag = null;
    el.addEventListener("pointerdown", (ev) => this.down(ev));
    el.addEventListener("pointermove", (ev) => this.move(ev));
    el.addEventListener("pointerup", (ev) => this.up(ev));
    el.addEventListener("pointercancel", (ev) => this.up(ev));
    new ResizeObserver(() => this.render()).observe(el);
  }

  set(first, last, examples, selected) {
    this.first = first;
    this.last = Math.max(last, first + 1);
    this.examples = examples;
    this.selected = selected;
    this.render();
  }

  setFrame(frame) {
    this.frame = frame;
    const head = this.el.querySelector(".playhead");
    if (head) head.style.left = `${this.x(frame)}px`;
  }

  x(frame) {
    const w = this.el.clientWidth - 20;
    return 10 + ((frame - this.first) / (this.last - this.first)) * w;
  }

  frameAt(clientX) {
    const r = this.el.getBoundingClientRect();
    const w = this.el.clientWidth - 20;
    const f = this.first + ((clientX - r.left - 10) / w) * (this.last - this.first);
    return Math.round(f);
  }

  clamp(f) {
    return Math.min(this.last, Math.max(this.first, f));
  }

  render() {
    const el = this.el;
    el.replaceChildren();
    const n = this.last - this.first;
    const step = n > 400 ? 50 : n > 200 ? 20 : n > 80 ? 10 : 5;
    for (let f = this.first; f <= this.last; f++) {
      if (f % step && f !== this.first && f !== this.last) continue;
      const t = document.createElement("div");
      t.className = "tick";
      t.style.left = `${this.x(f)}px`;
      t.style.height = f % (step * 2) === 0 ? "10px" : "6px";
      el.append(t);
      if (f % (step * 2) === 0 || f === this.last) {
        const l = document.createElement("div");
        l.className = "ticklabel";
        l.textContent = f;
        l.style.left = `${this.x(f)}px`;
        el.append(l);
      }
    }
    for (const e of this.examples) {
      const a = this.clamp(e.frame - e.before);
      const b = this.clamp(e.frame + e.after);
      const band = document.createElement("div");
      band.className = "range" + (e.frame === this.selected ? " selected" : "");
      band.style.left = `${this.x(a)}px`;
      band.style.width = `${Math.max(2, this.x(b) - this.x(a))}px`;
      band.title = `Drawing at frame ${e.frame}: eases in over ${e.before}, out over ${e.after} frames`;
      el.append(band);
      const m = document.createElement("div");
      m.className = "marker";
      m.dataset.frame = e.frame;
      m.dataset.testid = `marker-${e.frame}`;
      m.style.left = `${this.x(e.frame)}px`;
      m.title = `Drawing at frame ${e.frame}`;
      el.append(m);
      for (const side of ["before", "after"]) {
        const h = document.createElement("div");
        h.className = "handle";
        h.dataset.frame = e.frame;
        h.dataset.side = side;
        h.dataset.testid = `handle-${e.frame}-${side}`;
        h.style.left = `${this.x(side === "before" ? e.frame - e.before : e.frame + e.after)}px`;
        h.title = side === "before" ? "Drag to change where the change starts" : "Drag to change where it ends";
        if ((side === "before" ? e.frame - e.before : e.frame + e.after) === this.clamp(side === "before" ? e.frame - e.before : e.frame + e.after)) el.append(h);
      }
    }
    const head = document.createElement("div");
    head.className = "playhead";
    head.style.left = `${this.x(this.frame)}px`;
    el.append(head);
  }

  down(ev) {
    const t = ev.target;
    this.el.setPointerCapture(ev.pointerId);
    if (t.classList.contains("handle")) {
      const frame = Number(t.dataset.frame);
      const ex = this.examples.find((e) => e.frame === frame);
      this.drag = { kind: "range", frame, side: t.dataset.side, before: ex.before, after: ex.after };
      this.cb.onSelect(frame);
      return;
    }
    if (t.classList.contains("marker")) {
      const frame = Number(t.dataset.frame);
      this.cb.onSelect(frame);
      this.drag = null;
      return;
    }
    this.drag = { kind: "scrub" };
    this.cb.onScrub(this.clamp(this.frameAt(ev.clientX)));
  }

  move(ev) {
    if (!this.drag) return;
    const f = this.frameAt(ev.clientX);
    if (this.drag.kind === "scrub") {
      this.cb.onScrub(this.clamp(f));
      return;
    }
    const d = this.drag;
    const value = d.side === "before" ? Math.max(0, d.frame - f) : Math.max(0, f - d.frame);
    if (value === d[d.side] && d.moved) return;
    d[d.side] = value;
    d.moved = true;
    const ex = this.examples.find((e) => e.frame === d.frame);
    if (ex) ex[d.side] = value;
    this.render();
    this.cb.onRange(d.frame, { [d.side]: value }, false);
  }

  up(ev) {
    if (this.el.hasPointerCapture(ev.pointerId)) this.el.releasePointerCapture(ev.pointerId);
    const d = this.drag;
    this.drag = null;
    if (d && d.kind === "range" && d.moved) this.cb.onRange(d.frame, { [d.side]: d[d.side] }, true);
  }
}
