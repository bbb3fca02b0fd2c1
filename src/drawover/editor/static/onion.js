// Onion skin: the character's lines at the frames before and after the playhead, faint, tinted green before and
// blue after (as Grease Pencil does), fainter the further away. The server renders the lines
// (``/api/frame.png?style=lines``, black on white); they are turned once into a mask (alpha = darkness) and
// tinted with CSS, so a frame's lines are fetched once per pose state and kept (a small cache of blob URLs).

export const BEFORE = "rgb(34, 150, 60)";
export const AFTER = "rgb(40, 80, 220)";
const FADE = [0.55, 0.38, 0.25]; // opacity at 1, 2, 3 steps away
const CACHE = 48; // frames' lines kept
const SETTLE_MS = 120; // while scrubbing, lines not cached yet are fetched only once the playhead rests

export class OnionSkin {
  constructor(layer) {
    this.layer = layer;
    this.on = false;
    this.count = 2; // frames each side
    this.step = 1; // frames between two onion frames
    this.cache = new Map(); // "mode|frame|pose key" -> Promise of a blob URL (oldest first)
    this.token = 0;
  }

  configure({ on = this.on, count = this.count, step = this.step }) {
    this.on = on;
    this.count = Math.min(3, Math.max(1, count));
    this.step = Math.max(1, step);
  }

  // The onion frames around ``frame`` (inside ``range``): [{frame, offset}], nearest first on each side.
  frames(frame, [a, b]) {
    const out = [];
    for (let k = 1; k <= this.count; k++) {
      for (const sign of [-1, 1]) {
        const f = frame + sign * k * this.step;
        if (f >= a && f <= b) out.push({ frame: f, offset: sign * k });
      }
    }
    return out;
  }

  // Show the onion skin of ``frame`` in ``mode`` (edited or original); ``poseKey`` changes when the poses do.
  async show({ frame, range, mode, poseKey, visible }) {
    const token = ++this.token;
    if (!this.on || !visible) {
      this.layer.replaceChildren();
      this.layer.hidden = true;
      return;
    }
    const wanted = this.frames(frame, range);
    if (!wanted.every((w) => this.cache.has(cacheKey(w.frame, mode, poseKey)))) {
      await new Promise((resolve) => setTimeout(resolve, SETTLE_MS));
      if (token !== this.token) return;
    }
    let urls;
    try {
      urls = await Promise.all(wanted.map((w) => this.lines(w.frame, mode, poseKey)));
    } catch {
      urls = null; // a frame that cannot be drawn: no onion skin rather than a broken one
    }
    if (token !== this.token) return; // the playhead moved on meanwhile
    this.layer.replaceChildren();
    this.layer.hidden = false;
    if (!urls) return;
    wanted.forEach((w, i) => {
      const d = document.createElement("div");
      d.className = `onion ${w.offset < 0 ? "before" : "after"}`;
      d.dataset.frame = w.frame;
      d.dataset.offset = w.offset;
      d.style.backgroundColor = w.offset < 0 ? BEFORE : AFTER;
      d.style.opacity = FADE[Math.abs(w.offset) - 1];
      d.style.webkitMaskImage = d.style.maskImage = `url("${urls[i]}")`;
      this.layer.append(d);
    });
  }

  lines(frame, mode, poseKey) {
    const key = cacheKey(frame, mode, poseKey);
    let p = this.cache.get(key);
    if (p) {
      this.cache.delete(key); // most recently used goes last
    } else {
      p = fetch(`/api/frame.png?${new URLSearchParams({ frame, mode, style: "lines" })}`).then((res) => {
        if (!res.ok) throw new Error(`frame ${frame}: the server answered ${res.status}`);
        return res.blob();
      }).then(toMask).then((blob) => URL.createObjectURL(blob));
      p.catch(() => this.cache.delete(key));
    }
    this.cache.set(key, p);
    while (this.cache.size > CACHE) {
      const [old, q] = this.cache.entries().next().value;
      this.cache.delete(old);
      q.then((url) => URL.revokeObjectURL(url), () => {});
    }
    return p;
  }
}

function cacheKey(frame, mode, poseKey) {
  return `${mode}|${frame}|${mode === "original" ? "" : poseKey}`;
}

// Black lines on white -> black lines on transparent (alpha = how dark the pixel is), as a PNG blob.
async function toMask(blob) {
  const bmp = await createImageBitmap(blob);
  const c = document.createElement("canvas");
  c.width = bmp.width;
  c.height = bmp.height;
  const ctx = c.getContext("2d");
  ctx.drawImage(bmp, 0, 0);
  const img = ctx.getImageData(0, 0, c.width, c.height);
  const d = img.data;
  for (let i = 0; i < d.length; i += 4) {
    const dark = 255 - Math.min(d[i], d[i + 1], d[i + 2]);
    d[i + 3] = Math.round((dark * d[i + 3]) / 255);
    d[i] = d[i + 1] = d[i + 2] = 0;
  }
  ctx.putImageData(img, 0, 0);
  return new Promise((resolve) => c.toBlob(resolve, "image/png"));
}
