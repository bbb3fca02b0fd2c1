// Anchors mode: clicks queued and honoured in order (a mesh point, then its ink point), drags, deletes.
import { ClickQueue, gestureId, get, send } from "./api.js";
import { showImage } from "./frames.js";
import { drawAnchors, drawPreviewAnchors } from "./overlay.js";
import { $, applyState, busy, exampleAt, examples, fail, guarded, imageXY, status, ui } from "./state.js";

export async function showPreview(quick) {
  const f = ui.frame;
  const q = new URLSearchParams({ v: ui.state.version });
  if (quick) q.set("quick", "1");
  return showImage(`/api/examples/${f}/preview.png?${q}`, `Frame ${f} · after: stylized to the drawing${quick ? " (refining…)" : ""}`,
    quick ? "Bending the character to the drawing" : "Tracing the lines and bending the character to the drawing");
}

export async function previewDown(ev) {
  const t = ev.target;
  if (!(t.dataset && t.dataset.anchor !== undefined)) return;
  anchorDrag = { index: Number(t.dataset.anchor), end: "ink", gesture: gestureId(), moved: false, preview: true };
  $("#overlay").setPointerCapture(ev.pointerId);
}

export async function previewUp(ev) {
  const d = anchorDrag;
  anchorDrag = null;
  if (!d) return;
  if ($("#overlay").hasPointerCapture(ev.pointerId)) $("#overlay").releasePointerCapture(ev.pointerId);
  if (!d.moved) return;
  const res = await guarded(() => send("PATCH", `/api/examples/${ui.frame}/anchors/${d.index}`, { xy: d.last, gesture: d.gesture }));
  if (!res) return; // refused: the status line says why; resync put the dot back
  ui.anchors = res;
  applyState(res.state);
  drawPreviewAnchors();
  if (!res.changed) {
    status(...movedStatus(d, res));
    return;
  }
  status(`Anchor ${d.index + 1} moved; the preview follows (refining the traced lines…)`);
  const version = ui.state.version;
  await showPreview(true);
  const ok = await showPreview(false);
  if (ok && ui.state.version === version) status(`Anchor ${d.index + 1} moved (snapped to the ink). Preview updated.`, "ok");
}

// ------------------------------------------------------------------------------------------ anchors

export let anchorDrag = null;

export async function anchorsChanged(res, message, kind = "ok") {
  ui.anchors = { ...res, curves: ui.anchors ? ui.anchors.curves : [] };
  if (res.state) applyState(res.state);
  drawAnchors();
  if (message) status(message, kind);
  // the matched curves take longer: fetch them after the dots are drawn
  const frame = ui.frame;
  const version = ui.state.version;
  const full = await guarded(() => busy.track("Tracing the lines between the anchors", get(`/api/examples/${frame}/anchors`)));
  if (full && ui.mode === "anchors" && ui.frame === frame && ui.state.version === version && !anchorDrag) {
    ui.anchors = full;
    drawAnchors();
  }
}

export async function anchorDown(ev) {
  const ex = exampleAt(ui.frame);
  if (!ex) {
    status("Anchors belong to a drawing frame: add one here first.", "error");
    return;
  }
  const t = ev.target;
  // a click on a dot selects (and drags) that anchor, but not while an anchor is half made: that click is its ink end
  if (t.dataset && t.dataset.anchor !== undefined && nextEnd === "mesh") {
    ui.anchorSel = Number(t.dataset.anchor);
    anchorDrag = { index: ui.anchorSel, end: t.dataset.end, gesture: gestureId(), moved: false };
    $("#overlay").setPointerCapture(ev.pointerId);
    drawAnchors();
    status(`Anchor ${ui.anchorSel + 1} selected: drag to adjust, Delete removes it.`);
    return;
  }
  if (!ex.has_drawing) {
    status("Load the drawing first: the second click of an anchor snaps to its ink.", "error");
    return;
  }
  anchorClick(ex, imageXY(ev));
}

// ---- anchor clicks: queued, in order
// Two clicks make an anchor: the character's line (mesh), then the ink. Which end a click gives is decided when it
// is made, and a dot is drawn there at once; the queue then asks the server to snap it, click after click, so two
// quick clicks during a wait are still the mesh end and then the ink end.
export const clicks = new ClickQueue(fail);
export let nextEnd = "mesh";

export function anchorClick(ex, xy) {
  const end = nextEnd;
  nextEnd = end === "mesh" ? "ink" : "mesh";
  const mark = { end, xy };
  ui.provisional.push(mark);
  drawAnchors();
  clicks.push(() => (end === "mesh" ? meshClick(ex, xy, mark) : inkClick(ex, xy, mark)));
}

export function cancelPendingAnchor() {
  ui.pendingMesh = null;
  if (!clicks.pending) {
    nextEnd = "mesh";
    ui.provisional = [];
  }
}

export function dropMark(mark) {
  ui.provisional = ui.provisional.filter((m) => m !== mark);
}

export async function meshClick(ex, xy, mark) {
  const snap = await guarded(() => busy.track("Snapping the click to the character's line",
    send("POST", `/api/examples/${ex.frame}/snap`, { xy, side: "mesh" })));
  dropMark(mark);
  if (!snap) {
    ui.pendingMesh = null;
    if (clicks.pending <= 1) nextEnd = "mesh"; // no ink click queued behind it: the next click starts an anchor
    drawAnchors();
    return;
  }
  ui.pendingMesh = snap;
  ui.anchorSel = null;
  drawAnchors();
  if (clicks.pending <= 1) status("Now click where this point is in the drawing (Esc cancels).");
}

export async function inkClick(ex, xy, mark) {
  const mesh = ui.pendingMesh;
  ui.pendingMesh = null;
  if (!mesh) { // its line click was refused (the status line says why) or cancelled
    dropMark(mark);
    drawAnchors();
    return;
  }
  const res = await guarded(() => busy.track("Placing the anchor on the ink",
    send("POST", `/api/examples/${ex.frame}/anchors`, { mesh_xy: mesh.at, xy })));
  dropMark(mark);
  if (!res) {
    drawAnchors();
    return;
  }
  ui.anchorSel = res.index;
  const a = res.anchors[res.index];
  await anchorsChanged(res, `Anchor ${res.index + 1} placed: the character's line at (${a.mesh_at.map((v) => v.toFixed(0)).join(", ")}) ` +
    `goes to the ink at (${a.xy.map((v) => v.toFixed(0)).join(", ")}).`);
}

export function anchorMove(ev) {
  if (!anchorDrag) return;
  const xy = imageXY(ev);
  anchorDrag.moved = true;
  anchorDrag.last = xy;
  // move the dot at once; the server snaps it
  const sel = anchorDrag.end === "mesh" ? ".anchor-mesh" : ".anchor-ink";
  const dot = [...document.querySelectorAll(sel)].find((c) => Number(c.dataset.anchor) === anchorDrag.index);
  if (dot) {
    dot.setAttribute("cx", xy[0]);
    dot.setAttribute("cy", xy[1]);
  }
}

export async function anchorUp(ev) {
  const d = anchorDrag;
  anchorDrag = null;
  if (!d) return;
  if ($("#overlay").hasPointerCapture(ev.pointerId)) $("#overlay").releasePointerCapture(ev.pointerId);
  if (!d.moved) return;
  const body = d.end === "mesh" ? { mesh_xy: d.last, gesture: d.gesture } : { xy: d.last, gesture: d.gesture };
  const res = await guarded(() => send("PATCH", `/api/examples/${ui.frame}/anchors/${d.index}`, body));
  if (!res) return; // refused: the status line has the server's reason and the dots are back where it has them
  await anchorsChanged(res, ...movedStatus(d, res));
}

// What the status line says after a drag of an anchor's end, from what the server did.
export function movedStatus(d, res) {
  const where = d.end === "mesh" ? "the character's line" : "the ink";
  if (!res.changed) return [`Anchor ${d.index + 1} did not change: it snapped back to the same place on ${where}.`, ""];
  return [`Anchor ${d.index + 1} moved (snapped to ${where}).`, "ok"];
}

export async function deleteAnchor() {
  if (ui.anchorSel === null || !exampleAt(ui.frame)) return;
  const i = ui.anchorSel;
  const res = await guarded(() => send("DELETE", `/api/examples/${ui.frame}/anchors/${i}`));
  if (!res) return;
  ui.anchorSel = null;
  await anchorsChanged(res, `Anchor ${i + 1} removed (Undo brings it back).`);
}
