// The client's state: the server's last answer (ui.state) and what the page shows, the status line, the layout
// of the picture and its coordinates. Every other module imports from here.
import { ApiError, get } from "./api.js";
import { Busy } from "./busy.js";
import { pen, viewport } from "./draw.js";
import { renderExampleList } from "./examples.js";
import { syncFitMarks } from "./fitmarks.js";
import { timeline } from "./frames.js";
import { refreshOverlay } from "./overlay.js";

export function $(sel) {
  return document.querySelector(sel);
}
export const SVG = "http://www.w3.org/2000/svg";
export const busy = new Busy($("#busy"));

export const ui = {
  state: null, // the server's /api/state
  frame: 0,
  mode: "view",
  show: "edited",
  selected: null, // frame of the selected example
  joint: null, // selected joint name
  skeleton: null,
  anchors: null,
  anchorSel: null, // index of the selected anchor
  pendingMesh: null, // first click of a new anchor: {at, mesh}
  provisional: [], // anchor clicks drawn at once, waiting for the server's snap: [{end, xy}]
  playing: false,
  dragLowRes: false,
  beforeAfter: "after",
  frameToken: 0,
  fitMarks: null, // after a fit: {frame, version, partial, flags, alternatives, active} (see drawFitMarks)
};

// ------------------------------------------------------------------------------------------ status

export function status(text, kind = "") {
  const el = $("#status");
  el.textContent = text;
  el.className = kind;
}

export function fail(err) {
  let msg = err instanceof ApiError ? err.message : `Something went wrong: ${err.message || err}`;
  msg = msg.charAt(0).toUpperCase() + msg.slice(1);
  status(msg, "error");
}

// Run one interaction. A refused edit shows the server's reason and the client re-reads the server's state, so
// nothing on screen claims what the server did not do. An answer superseded by a newer request is dropped.
export async function guarded(fn) {
  try {
    return await fn();
  } catch (err) {
    if (err instanceof ApiError && err.superseded) return undefined;
    fail(err);
    if (err instanceof ApiError && err.status >= 400 && err.status < 500) resync();
    return undefined;
  }
}

// Re-read the state and the overlay from the server after a refusal (the status line keeps the reason).
export async function resync() {
  try {
    applyState(await get("/api/state"));
    await refreshOverlay();
  } catch {
    // the status line already says what went wrong
  }
}

// ------------------------------------------------------------------------------------------ state

export function examples() {
  return ui.state ? ui.state.shot.examples : [];
}

export function exampleAt(frame) {
  return examples().find((e) => e.frame === frame) || null;
}

export function selectedExample() {
  return ui.selected === null ? null : exampleAt(ui.selected);
}

export function applyState(s) {
  ui.state = s;
  if (ui.selected !== null && !exampleAt(ui.selected)) ui.selected = null;
  $("#shot-name").textContent = `${s.name} — ${s.clip.name}, ${s.clip.fps} fps`;
  $("#dirty").hidden = !s.dirty;
  $("#undo").disabled = !s.can_undo;
  $("#redo").disabled = !s.can_redo;
  const [a, b] = s.shot.frames;
  $("#frame").min = a;
  $("#frame").max = b;
  $("#frame-range").textContent = `of ${a}–${b}`;
  const stage = $("#stage");
  stage.dataset.w = s.image.width;
  stage.dataset.h = s.image.height;
  $("#overlay").setAttribute("viewBox", `0 0 ${s.image.width} ${s.image.height}`);
  $("#marks").setAttribute("viewBox", `0 0 ${s.image.width} ${s.image.height}`);
  pen.setImageSize(s.image.width, s.image.height);
  fitStage();
  syncFitMarks();
  renderExampleList();
  timeline.set(a, b, examples().map((e) => ({ ...e })), ui.selected);
  timeline.setFrame(ui.frame);
}

export async function refreshState() {
  applyState(await get("/api/state"));
}

// ------------------------------------------------------------------------------------------ layout

export function fitStage() {
  const stage = $("#stage");
  const vp = $("#viewport");
  const w = Number(stage.dataset.w || 640);
  const h = Number(stage.dataset.h || 480);
  const availW = vp.clientWidth - 20;
  const availH = vp.clientHeight - 40;
  const s = Math.max(0.1, Math.min(availW / w, availH / h));
  stage.style.width = `${Math.floor(w * s)}px`;
  stage.style.height = `${Math.floor(h * s)}px`;
  if (ui.state) viewport.apply(); // keeps the zoom, and says what it is now
}
window.addEventListener("resize", fitStage);

// image coordinates (pixels of the camera image) of a pointer event
export function imageXY(ev) {
  const r = $("#stage").getBoundingClientRect();
  const w = Number($("#stage").dataset.w);
  const h = Number($("#stage").dataset.h);
  return [((ev.clientX - r.left) / r.width) * w, ((ev.clientY - r.top) / r.height) * h];
}

// size of one screen pixel in image pixels (to keep handles a constant size on screen)
export function px() {
  const r = $("#stage").getBoundingClientRect();
  return Number($("#stage").dataset.w) / Math.max(1, r.width);
}
