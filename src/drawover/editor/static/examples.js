// The drawing frames: the list in the panel, adding, removing, their ease in/out, loading a drawing.
import { ApiError, Coalescer, gestureId, send, upload } from "./api.js";
import { ask } from "./recovery.js";
import { cancelPendingAnchor } from "./anchors.js";
import { setFrame, showFrame, timeline, updateDrawingOverlay } from "./frames.js";
import { save } from "./history.js";
import { refreshOverlay } from "./overlay.js";
import { $, applyState, busy, exampleAt, examples, guarded, selectedExample, status, ui } from "./state.js";

// ------------------------------------------------------------------------------------------ examples panel

export function renderExampleList() {
  const ul = $("#examples");
  ul.replaceChildren();
  if (!examples().length) {
    const li = document.createElement("li");
    li.className = "sub";
    li.textContent = "No drawings yet. Go to a frame and press “Add drawing”.";
    li.style.cursor = "default";
    ul.append(li);
  }
  for (const e of examples()) {
    const li = document.createElement("li");
    li.dataset.frame = e.frame;
    li.dataset.testid = `example-${e.frame}`;
    if (e.frame === ui.selected) li.className = "selected";
    const anchors = Array.isArray(e.anchors) ? `${e.anchors.length} anchors` : "automatic correspondence";
    const drawing = e.has_drawing
      ? `${e.drawing.split("/").pop()}${e.pending_drawing ? " (not saved yet)" : ""}`
      : '<span class="warn">no drawing yet</span>';
    li.innerHTML = `<div><strong>Frame ${e.frame}</strong> · ease ${e.before} in / ${e.after} out</div>
      <div class="sub">${drawing} · ${anchors}${e.pairs_count ? ` · ${e.pairs_count} pairs` : ""}</div>`;
    li.addEventListener("click", () => select(e.frame, { jump: true }));
    ul.append(li);
  }
  const ex = selectedExample();
  $("#example-tools").hidden = !ex;
  $("#add-example").disabled = !!exampleAt(ui.frame);
  if (ex) {
    $("#before").value = ex.before;
    $("#after").value = ex.after;
    const placed = Array.isArray(ex.anchors) ? ex.anchors.length : 0;
    $("#auto-anchors").checked = ex.anchors === "auto";
    $("#auto-anchors").disabled = placed > 0;
    const stem = ui.state.name.replace(/\.json$/, "");
    $("#dl-frame").href = `/api/frame.png?frame=${ex.frame}&mode=edited&download=1&v=${ui.state.version}`;
    $("#dl-frame").download = `${stem}_frame_${String(ex.frame).padStart(4, "0")}.png`;
    $("#dl-lines").href = `/api/frame.png?frame=${ex.frame}&mode=edited&style=lines&download=1&v=${ui.state.version}`;
    $("#dl-lines").download = `${stem}_lines_${String(ex.frame).padStart(4, "0")}.png`;
  }
}

export function select(frame, { jump }) {
  if (ui.selected !== frame) {
    ui.selected = frame;
    ui.anchorSel = null;
    cancelPendingAnchor();
  }
  renderExampleList();
  timeline.set(ui.state.shot.frames[0], ui.state.shot.frames[1], examples().map((e) => ({ ...e })), ui.selected);
  if (jump && ui.frame !== frame) setFrame(frame);
}

export async function addExample() {
  await guarded(async () => {
    applyState(await send("POST", "/api/examples", { frame: ui.frame }));
    select(ui.frame, { jump: false });
    const ex = exampleAt(ui.frame);
    status(`Added a drawing frame at ${ui.frame} (eases in over ${ex.before}, out over ${ex.after} frames). ` +
      "Download the frame, draw over it, and load the drawing.", "ok");
    await showFrame();
  });
}

export async function removeExample() {
  const ex = selectedExample();
  if (!ex) return;
  await guarded(async () => {
    applyState(await send("DELETE", `/api/examples/${ex.frame}`));
    status(`Removed the drawing frame ${ex.frame} (Undo brings it back).`, "ok");
    await showFrame();
    await refreshOverlay();
  });
}

export async function setRange(frame, change, gesture) {
  const s = await send("PATCH", `/api/examples/${frame}`, { ...change, gesture });
  applyState(s);
  const e = exampleAt(frame);
  status(`Frame ${frame}: eases in over ${e.before} and out over ${e.after} frames.`);
}

export let rangeGesture = null;
export const rangeSender = new Coalescer((frame, change, gesture) => guarded(() => setRange(frame, change, gesture)));

// A drag of an example's ease on the timeline: one gesture (one undo step), its updates coalesced.
export function rangeDragged(frame, change, final) {
  if (!rangeGesture) rangeGesture = gestureId();
  const g = rangeGesture;
  if (final) rangeGesture = null;
  rangeSender.push(frame, change, g);
}

// A drawing loaded or dropped goes to the frame under the playhead (a drawing frame is made there if there is
// none). Replacing a drawing that has anchors asks first whether they still fit it.
export async function uploadDrawing(file) {
  const frame = ui.frame;
  const ex = exampleAt(frame);
  await guarded(async () => {
    if (file.size > 50 * 1024 * 1024) throw new ApiError(413, "That file is over 50 MB; save the drawing as a PNG.");
    const n = ex && Array.isArray(ex.anchors) ? ex.anchors.length : 0;
    let anchors = "keep";
    if (n) {
      anchors = await ask(`Replace the drawing of frame ${frame}?`,
        `${ex.drawing.split("/").pop()} has ${n} anchor${n === 1 ? "" : "s"}. Load ${file.name} in its place?`,
        [{ label: "Replace, keep the anchors", value: "keep", kind: "primary" },
          { label: "Replace, remove the anchors", value: "clear" }, { label: "Cancel", value: "cancel" }],
        "Keep them if the new drawing is the same pose, corrected; remove them for a new pose. " +
        "Undo brings back the old drawing and its anchors.");
      if (anchors === "cancel") {
        status(`Kept the drawing of frame ${frame}.`);
        return;
      }
    }
    status(`Loading ${file.name}…`);
    const res = await busy.track(`Loading ${file.name}`, upload(`/api/frames/${frame}/drawing?anchors=${anchors}`, file));
    applyState(res);
    select(frame, { jump: true });
    const made = res.created ? " (a new drawing frame)" : "";
    const removed = res.anchors_removed ? `; removed its ${res.anchors_removed} anchors` : (n ? `; kept its ${n} anchors` : "");
    status(`Loaded ${file.name} as the drawing of frame ${frame}${made}${removed}. ` +
      "It is written beside the shot when you save.", "ok");
    updateDrawingOverlay();
    await refreshOverlay();
  });
}
