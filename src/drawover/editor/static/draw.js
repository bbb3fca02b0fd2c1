// Draw mode (the pen), the onion skin and the zoom and pan of the picture.
import { upload } from "./api.js";
import { OnionSkin } from "./onion.js";
import { Pen } from "./pen.js";
import { Viewport } from "./viewport.js";
import { select } from "./examples.js";
import { drawFitMarks } from "./fitmarks.js";
import { drawAnchors, drawPreviewAnchors, drawSkeleton, setMode } from "./overlay.js";
import { play } from "./playback.js";
import { $, applyState, exampleAt, examples, fail, imageXY, px, status, ui } from "./state.js";

// ------------------------------------------------------------------------------------------ draw, onion skin, zoom
// The pen (pen.js) draws on a layer over the frame; every stroke is uploaded as the example's drawing, one server
// edit each, so the editor's Undo takes back one stroke and the layer is then reloaded from the server: the server's
// undo stack stays the one history. The onion skin (onion.js) and the zoom (viewport.js) only change the view.

export const pen = new Pen($("#pen-layer"), {
  commit: commitStroke,
  onError: (err) => {
    fail(err);
    syncPen();
  },
  onIdle: () => syncPen(),
});
export const onion = new OnionSkin($("#onion"));
export const viewport = new Viewport($("#viewport"), $("#stage"), {
  onChange: redrawOverlays,
  onSpaceTap: () => play(),
  onPinchStart: () => pen.cancel(),
});

// One stroke's result: the whole layer as the drawing of ``frame`` (a drawing frame is added there if none).
export async function commitStroke(frame, blob) {
  const fresh = !exampleAt(frame);
  const file = new File([blob], `f${String(frame).padStart(4, "0")}.png`, { type: "image/png" });
  // one request, one undo step: the drawing frame is made here if there is none, its anchors are kept
  const s = await upload(`/api/frames/${frame}/drawing?anchors=keep`, file);
  applyState(s);
  if (fresh) select(frame, { jump: false });
  status(`Stroke added to the drawing of frame ${frame} (Undo takes it back; Save writes the drawing beside the shot).`, "ok");
  const ex = exampleAt(frame);
  return { drawing: s.drawing, rev: ex ? ex.drawing_rev : null };
}

// Show the pen layer in Draw mode, holding the drawing of the frame under the playhead.
export function syncPen() {
  const layer = $("#pen-layer");
  layer.hidden = ui.mode !== "draw";
  layer.style.opacity = $("#opacity").value;
  if (ui.mode !== "draw" || !ui.state || pen.busy()) return;
  const ex = exampleAt(ui.frame);
  const drawing = ex && ex.has_drawing ? ex.drawing : null;
  const rev = drawing ? ex.drawing_rev : null; // the pen rewrites one file: Undo changes the revision, not the name
  if (pen.shows.frame === ui.frame && pen.shows.drawing === drawing && pen.shows.rev === rev) return;
  const url = drawing ? `/api/examples/${ex.frame}/drawing?d=${encodeURIComponent(drawing)}&v=${ui.state.version}` : null;
  pen.load(ui.frame, drawing, url, rev);
}

export function penDown(ev) {
  if (ev.pointerType === "mouse" && ev.button !== 0) return;
  if (ui.playing) {
    status("Pause the playback to draw.", "error");
    return;
  }
  if (!pen.begin(ev, imageXY(ev), ui.frame)) {
    status("Wait a moment: the drawing of this frame is still loading.");
    return;
  }
  $("#overlay").setPointerCapture(ev.pointerId);
}

export function penMove(ev) {
  const samples = ev.getCoalescedEvents ? ev.getCoalescedEvents() : [];
  for (const e of samples.length ? samples : [ev]) pen.extend(e, imageXY(e));
  pen.cursor($("#overlay"), imageXY(ev), px());
}

export function penUp(ev) {
  if ($("#overlay").hasPointerCapture(ev.pointerId)) $("#overlay").releasePointerCapture(ev.pointerId);
  if (ev.type === "pointercancel") pen.cancel();
  else pen.end(imageXY(ev));
}

export function setPenTool(tool) {
  pen.tool = tool;
  document.querySelector(`input[name="pen-tool"][value="${tool}"]`).checked = true;
  $("#pen-size").value = pen.size;
  $("#pen-size-v").textContent = `${pen.size} px`;
}

// The keys of the pen and the onion skin (as in Krita and Grease Pencil); true when the key was taken.
export function drawKey(ev) {
  const k = ev.key.toLowerCase();
  if (k === "o") {
    $("#onion-on").checked = !$("#onion-on").checked;
    configureOnion();
  } else if ((k === "b" && ui.mode !== "preview") || k === "e") {
    setPenTool(k === "b" ? "brush" : "eraser");
    if (ui.mode !== "draw") setMode("draw");
  } else if ((k === "[" || k === "]") && ui.mode === "draw") {
    const step = Math.max(1, Math.round(pen.size * 0.2));
    pen.size += k === "]" ? step : -step;
    setPenTool(pen.tool);
  } else if (k === "escape" && pen.stroke) {
    pen.cancel();
    status("Stroke cancelled.");
  } else {
    return false;
  }
  return true;
}

export function configureOnion() {
  onion.configure({ on: $("#onion-on").checked, count: Number($("#onion-count").value), step: Number($("#onion-step").value) });
  showOnion();
}

// The onion skin of the frame under the playhead, of the motion on screen (not over the stylized result).
export function showOnion() {
  if (!ui.state) return;
  const mode = ui.mode === "view" && ui.show === "original" ? "original" : "edited";
  const visible = !ui.playing && ui.mode !== "preview" && !(ui.mode === "view" && ui.show === "stylized");
  const poseKey = JSON.stringify(examples().map((e) => [e.frame, e.before, e.after, e.pose]));
  onion.show({ frame: ui.frame, range: ui.state.shot.frames, mode, poseKey, visible });
}

// After a zoom: handles and labels keep their size on screen.
export function redrawOverlays() {
  const r = $("#stage").getBoundingClientRect();
  $("#zoom-level").textContent = `${Math.round((100 * r.width) / Number($("#stage").dataset.w || r.width))}%`;
  if (!ui.state || ui.playing) return;
  if (ui.mode === "pose" && ui.skeleton) drawSkeleton();
  else if (ui.mode === "anchors" && exampleAt(ui.frame) && ui.anchors) drawAnchors();
  else if (ui.mode === "preview" && exampleAt(ui.frame)) drawPreviewAnchors();
  if (ui.fitMarks) drawFitMarks();
}

export function wireDraw() {
  for (const r of document.querySelectorAll('input[name="pen-tool"]')) r.addEventListener("change", () => setPenTool(r.value));
  $("#pen-size").addEventListener("input", (ev) => {
    pen.size = Number(ev.target.value);
    setPenTool(pen.tool);
  });
  $("#pen-smoothing").addEventListener("input", (ev) => {
    pen.smoothing = Number(ev.target.value);
  });
  for (const id of ["#onion-on", "#onion-count", "#onion-step"]) $(id).addEventListener("change", configureOnion);
  $("#zoom-fit").addEventListener("click", () => viewport.reset());
}
