// The busy indicator: on every wait over 150 ms a spinner over the picture says what the editor is waiting for
// and for how long. Waits overlap (a preview and the traced lines); the oldest one is named, with a count of
// the others.

const SHOW_AFTER_MS = 150;

export class Busy {
  constructor(el) {
    this.el = el; // contains .busy-label and .busy-time
    this.tasks = new Map(); // id -> {label, t0}
    this.next = 1;
    this.timer = null;
  }

  // Start a wait; returns the function that ends it (call it once, in a finally).
  begin(label) {
    const id = this.next++;
    this.tasks.set(id, { label, t0: performance.now() });
    this.schedule();
    return () => {
      this.tasks.delete(id);
      this.render();
    };
  }

  // Wait for ``promise`` under ``label``; its result (or its error) comes back unchanged.
  async track(label, promise) {
    const end = this.begin(label);
    try {
      return await promise;
    } finally {
      end();
    }
  }

  schedule() {
    if (this.timer === null) this.timer = setInterval(() => this.render(), 100);
    setTimeout(() => this.render(), SHOW_AFTER_MS + 5);
  }

  oldest() {
    let best = null;
    for (const t of this.tasks.values()) if (!best || t.t0 < best.t0) best = t;
    return best;
  }

  render() {
    const t = this.oldest();
    const waited = t ? performance.now() - t.t0 : 0;
    const show = !!t && waited >= SHOW_AFTER_MS;
    this.el.hidden = !show;
    document.body.toggleAttribute("data-busy", show);
    if (show) {
      const more = this.tasks.size - 1;
      this.el.querySelector(".busy-label").textContent = `${t.label}${more > 0 ? ` (+${more} more)` : ""}`;
      this.el.querySelector(".busy-time").textContent = `${(waited / 1000).toFixed(waited < 10000 ? 1 : 0)} s`;
    }
    if (!t && this.timer !== null) {
      clearInterval(this.timer);
      this.timer = null;
    }
  }
}
