// The picture: frame URLs, the frames kept for playback, the caption, the drawing laid over it, the playhead.
import { Timeline } from "./timeline.js";
import { showPreview } from "./anchors.js";
import { showOnion, syncPen } from "./draw.js";
import { rangeDragged, select } from "./examples.js";
import { syncFitMarks } from "./fitmarks.js";
import { refreshOverlay } from "./overlay.js";
import { $, busy, exampleAt, examples, status, ui } from "./state.js";

// ------------------------------------------------------------------------------------------ frames

export function frameURL(frame, opts = {}) {
  const mode = opts.mode || ui.show;
  const q = new URLSearchParams({ frame, mode, v: ui.state ? ui.state.version : 0 });
  if (opts.scale && opts.scale !== 1) q.set("scale", opts.scale);
  return `/api/frame.png?${q}`;
}

// Load an image URL into the frame <img> once it has arrived; older requests never overwrite newer ones. While a
// new picture is coming (over 150 ms) the old one is dimmed, the caption names the one coming, and the busy
// indicator says what is being made (``label``).
export const frameCache = new Map(); // url -> decoded Image, for playback of frames already seen (same state version)

export function showImage(url, caption, label) {
  const token = ++ui.frameToken;
  const cached = frameCache.get(url);
  if (cached) {
    putImage(url, caption);
    return Promise.resolve(true);
  }
  const end = busy.begin(label || (caption ? `Drawing ${caption.split(" · ")[0].toLowerCase()}` : "Drawing the frame"));
  const dim = setTimeout(() => {
    if (token !== ui.frameToken) return;
    $("#stage").classList.add("stale");
    if (caption !== undefined) $("#view-caption").textContent = `${caption} — coming…`;
  }, 150);
  return new Promise((resolve) => {
    const img = new Image();
    const done = (ok) => {
      clearTimeout(dim);
      end();
      resolve(ok);
    };
    img.onload = () => {
      if (token === ui.frameToken) putImage(url, caption);
      if (ui.playing) remember(url, img);
      done(true);
    };
    img.onerror = async () => {
      if (token === ui.frameToken) {
        try {
          const res = await fetch(url);
          const body = await res.json();
          if (!body.superseded) status(body.error || "could not draw this frame", "error");
        } catch {
          status("could not draw this frame", "error");
        }
      }
      done(false);
    };
    img.src = url;
  });
}

export function putImage(url, caption) {
  $("#frame-img").src = url;
  $("#frame-img").dataset.url = url;
  $("#stage").classList.remove("stale");
  if (caption !== undefined) $("#view-caption").textContent = caption;
}

export function remember(url, img) {
  frameCache.set(url, img);
  if (frameCache.size > 400) frameCache.delete(frameCache.keys().next().value);
}

export function captionFor(frame) {
  const ex = exampleAt(frame);
  const names = { edited: "posed", original: "original motion", stylized: "stylized" };
  return `Frame ${frame} · ${names[ui.show]}${ex ? " · drawing frame" : ""}`;
}

export async function showFrame(opts = {}) {
  const f = ui.frame;
  if (ui.mode === "preview" && exampleAt(f) && !ui.playing) {
    if (ui.beforeAfter === "before") {
      await showImage(frameURL(f, { mode: "edited" }), `Frame ${f} · before (your pose, not yet bent to the drawing)`);
    } else {
      await showPreview(false);
    }
  } else {
    const mode = ["pose", "anchors", "draw"].includes(ui.mode) ? "edited" : ui.show;
    const label = mode === "stylized" ? "Solving the drawings for the whole shot (the first stylized frame)" : undefined;
    await showImage(frameURL(f, { ...opts, mode }), captionFor(f), label);
  }
  updateDrawingOverlay();
}

export function updateDrawingOverlay() {
  const ex = exampleAt(ui.frame);
  const img = $("#drawing-img");
  const on = $("#show-drawing").checked && ex && ex.has_drawing && ui.mode !== "draw"; // draw: the pen layer shows it
  img.hidden = !on;
  img.style.opacity = $("#opacity").value;
  if (on) {
    const url = `/api/examples/${ex.frame}/drawing?d=${encodeURIComponent(ex.drawing)}&v=${ui.state.version}`;
    if (img.dataset.url !== url) {
      img.src = url;
      img.dataset.url = url;
    }
  }
  syncPen();
  showOnion();
}

export async function setFrame(frame, opts = {}) {
  const [a, b] = ui.state.shot.frames;
  ui.frame = Math.min(b, Math.max(a, Math.round(frame)));
  $("#frame").value = ui.frame;
  $("#add-frame").textContent = ui.frame;
  $("#add-example").disabled = !!exampleAt(ui.frame);
  timeline.setFrame(ui.frame);
  syncFitMarks();
  if (exampleAt(ui.frame) && !ui.playing) select(ui.frame, { jump: false });
  await Promise.all([showFrame(opts), ui.playing ? null : refreshOverlay()]);
}

// The timeline under the picture: the playhead, the drawing frames and their eases (drag: one undo step).
export const timeline = new Timeline($("#timeline"), {
  onScrub: (f) => setFrame(f, { scale: ui.playing ? 0.5 : 1 }),
  onSelect: (f) => select(f, { jump: true }),
  onRange: rangeDragged,
});
