// drawover editor client: the entry point. It wires the controls and the keys to the modules and opens the
// shot; frames are rendered by the server. One concept per ES module: state.js (the server's state, the status
// line, the picture's coordinates), frames.js (the picture, the playhead, the timeline), examples.js (the drawing
// frames), overlay.js (what is drawn over the picture, the modes), pose.js, fitmarks.js, anchors.js, playback.js,
// history.js (undo, save, export), draw.js (the pen, the onion skin, zoom and pan); api.js, busy.js, pen.js,
// onion.js, viewport.js, timeline.js and recovery.js are the parts they use.
import { ApiError, get, send, upload } from "./api.js";
import { pageOpened, startWatching } from "./recovery.js";
import { anchorDown, anchorMove, anchorUp, cancelPendingAnchor, deleteAnchor, previewDown, previewUp } from "./anchors.js";
import { drawKey, pen, penDown, penMove, penUp, viewport, wireDraw } from "./draw.js";
import { addExample, removeExample, setRange, uploadDrawing } from "./examples.js";
import { setFrame, showFrame, updateDrawingOverlay } from "./frames.js";
import { exportShot, save, undoRedo } from "./history.js";
import { drawAnchors, drawPreviewAnchors, refreshOverlay, setMode } from "./overlay.js";
import { play } from "./playback.js";
import { cancelFit, fitPose, fitting, poseDown, poseMove, poseOp, poseUp, slider, sliderDone, tool } from "./pose.js";
import { $, applyState, exampleAt, examples, fail, guarded, refreshState, selectedExample, status, ui } from "./state.js";

// ------------------------------------------------------------------------------------------ wiring

function wire() {
  wireDraw();
  wireControls();
  wirePointer();
  wireKeys();
}

// The buttons, boxes and sliders of the panels and the top bar.
function wireControls() {
  // a clicked button keeps no focus, so Space plays instead of pressing it again
  document.addEventListener("click", (ev) => {
    const b = ev.target.closest && ev.target.closest("button");
    if (b) b.blur();
  });
  $("#undo").addEventListener("click", () => undoRedo("undo"));
  $("#redo").addEventListener("click", () => undoRedo("redo"));
  $("#save").addEventListener("click", save);
  $("#export").addEventListener("click", exportShot);
  $("#add-example").addEventListener("click", addExample);
  $("#remove-example").addEventListener("click", removeExample);
  $("#upload").addEventListener("change", (ev) => {
    const f = ev.target.files[0];
    ev.target.value = "";
    if (f) uploadDrawing(f);
  });
  for (const id of ["before", "after"]) {
    $(`#${id}`).addEventListener("change", (ev) => {
      const ex = selectedExample();
      if (ex) guarded(() => setRange(ex.frame, { [id]: Number(ev.target.value) }, null));
    });
  }
  $("#auto-anchors").addEventListener("change", (ev) => {
    const ex = selectedExample();
    if (!ex) return;
    guarded(async () => {
      applyState(await send("PATCH", `/api/examples/${ex.frame}`, { auto_anchors: ev.target.checked }));
      status(ev.target.checked
        ? `Frame ${ex.frame}: drawover matches the lines to the drawing itself; place an anchor where it goes wrong.`
        : `Frame ${ex.frame}: no correspondences; place anchors or turn the automatic match back on.`);
      showFrame();
    });
  });
  $("#show-drawing").addEventListener("change", updateDrawingOverlay);
  $("#opacity").addEventListener("input", updateDrawingOverlay);
  for (const b of document.querySelectorAll(".mode")) b.addEventListener("click", () => setMode(b.dataset.mode));
  $("#show").addEventListener("change", (ev) => {
    ui.show = ev.target.value;
    if (ui.mode !== "view") setMode("view");
    else showFrame();
  });
  $("#frame").addEventListener("change", (ev) => setFrame(Number(ev.target.value)));
  $("#prev").addEventListener("click", () => setFrame(ui.frame - 1));
  $("#next").addEventListener("click", () => setFrame(ui.frame + 1));
  $("#play").addEventListener("click", () => play());
  $("#play-range").addEventListener("click", () => {
    const ex = exampleAt(ui.frame) || selectedExample();
    if (!ex) return;
    const [a, b] = ui.state.shot.frames;
    play([Math.max(a, ex.frame - ex.before), Math.min(b, ex.frame + ex.after)]);
  });
  for (const r of document.querySelectorAll('input[name="ba"]')) {
    r.addEventListener("change", () => {
      ui.beforeAfter = r.value;
      showFrame();
      drawPreviewAnchors();
    });
  }
  $("#bone-length").addEventListener("input", (ev) => {
    $("#bone-length-v").textContent = `${Math.round(ev.target.value * 100)}%`;
    slider("length", ev.target.value);
  });
  $("#bone-scale").addEventListener("input", (ev) => {
    $("#bone-scale-v").textContent = `${Math.round(ev.target.value * 100)}%`;
    slider("scale", ev.target.value);
  });
  for (const id of ["#bone-length", "#bone-scale"]) {
    $(id).addEventListener("change", () => sliderDone(id));
  }
  $("#reset-joint").addEventListener("click", () => guarded(async () => {
    await poseOp({ op: "reset", joint: ui.joint }, true);
    await refreshState();
    status(`Reset ${ui.joint} to the original motion at this frame.`, "ok");
  }));
  $("#reset-pose").addEventListener("click", () => guarded(async () => {
    await poseOp({ op: "reset" }, true);
    await refreshState();
    status("Reset the whole pose of this drawing frame.", "ok");
  }));
  $("#fit-pose").addEventListener("click", fitPose);
  $("#delete-anchor").addEventListener("click", deleteAnchor);
}

// The pointer on the picture (by mode), a drawing dropped on the window, leaving with unsaved changes.
function wirePointer() {
  const ov = $("#overlay");
  ov.addEventListener("pointerdown", (ev) => {
    if (ui.mode === "pose") poseDown(ev);
    else if (ui.mode === "anchors") anchorDown(ev);
    else if (ui.mode === "preview") previewDown(ev);
    else if (ui.mode === "draw") penDown(ev);
  });
  ov.addEventListener("pointermove", (ev) => {
    if (ui.mode === "pose") poseMove(ev);
    else if (ui.mode === "anchors" || ui.mode === "preview") anchorMove(ev);
    else if (ui.mode === "draw") penMove(ev);
  });
  ov.addEventListener("pointerleave", () => pen.cursor($("#overlay"), null));
  for (const type of ["pointerup", "pointercancel"]) {
    ov.addEventListener(type, (ev) => {
      if (ui.mode === "pose") poseUp(ev);
      else if (ui.mode === "anchors") anchorUp(ev);
      else if (ui.mode === "preview") previewUp(ev);
      else if (ui.mode === "draw") penUp(ev);
    });
  }

  // drag and drop a drawing anywhere on the window
  const stage = $("#stage");
  window.addEventListener("dragover", (ev) => {
    ev.preventDefault();
    stage.classList.add("dropping");
    $("#drop-hint").textContent = `Drop the drawing for frame ${ui.frame}`;
    $("#drop-hint").hidden = false;
  });
  window.addEventListener("dragleave", (ev) => {
    if (ev.relatedTarget === null) {
      stage.classList.remove("dropping");
      $("#drop-hint").hidden = true;
    }
  });
  window.addEventListener("drop", (ev) => {
    ev.preventDefault();
    stage.classList.remove("dropping");
    $("#drop-hint").hidden = true;
    const f = ev.dataTransfer.files[0];
    if (f) uploadDrawing(f);
  });

  window.addEventListener("beforeunload", (ev) => {
    if (ui.state && ui.state.dirty) {
      ev.preventDefault();
      ev.returnValue = "";
    }
  });
}

// The keys (docs/editor.md lists them).
function wireKeys() {
  window.addEventListener("keydown", (ev) => {
    const typing = ev.target instanceof HTMLInputElement && ev.target.type !== "range" && ev.target.type !== "checkbox" && ev.target.type !== "radio";
    const ctrl = ev.ctrlKey || ev.metaKey;
    const key = ev.key.toLowerCase();
    if (ctrl && key === "z") {
      ev.preventDefault();
      undoRedo(ev.shiftKey ? "redo" : "undo");
      return;
    }
    if (ctrl && key === "y") {
      ev.preventDefault();
      undoRedo("redo");
      return;
    }
    if (ctrl && key === "s") {
      ev.preventDefault();
      save();
      return;
    }
    if (typing || ctrl || ev.altKey) return;
    if (viewport.keydown(ev) || drawKey(ev)) return; // Space (tap: play; held: pan), 0 fit, B E [ ] O
    if (ev.key === "ArrowLeft") {
      ev.preventDefault();
      setFrame(ui.frame - (ev.shiftKey ? 10 : 1));
    } else if (ev.key === "ArrowRight") {
      ev.preventDefault();
      setFrame(ui.frame + (ev.shiftKey ? 10 : 1));
    } else if (ev.key === "Home") {
      setFrame(ui.state.shot.frames[0]);
    } else if (ev.key === "End") {
      setFrame(ui.state.shot.frames[1]);
    } else if (ev.key === "Delete" || ev.key === "Backspace") {
      if (ui.mode === "anchors") {
        ev.preventDefault();
        deleteAnchor();
      }
    } else if (ev.key === "Escape") {
      if (fitting) cancelFit();
      if (ui.pendingMesh || ui.provisional.length) {
        cancelPendingAnchor();
        drawAnchors();
        status("Cancelled the anchor.");
      }
    } else if (["1", "2", "3", "4", "5"].includes(ev.key)) {
      setMode(["view", "pose", "anchors", "preview", "draw"][Number(ev.key) - 1]);
    } else if (key === "d") {
      $("#show-drawing").checked = !$("#show-drawing").checked;
      updateDrawingOverlay();
    } else if (key === "b" && ui.mode === "preview") {
      ui.beforeAfter = ui.beforeAfter === "after" ? "before" : "after";
      document.querySelector(`input[name="ba"][value="${ui.beforeAfter}"]`).checked = true;
      showFrame();
      drawPreviewAnchors();
    } else if (ui.mode === "pose" && key === "f") {
      fitPose();
    } else if (ui.mode === "pose" && ["r", "i", "m"].includes(key)) {
      const v = { r: "rotate", i: "ik", m: "root" }[key];
      document.querySelector(`input[name="tool"][value="${v}"]`).checked = true;
    }
  });
}

// First launch: while the server warms up (compiles its kernels) the picture says so, with its progress.
async function waitForWarmup() {
  for (;;) {
    const w = await get("/api/warmup");
    const on = w.state === "running";
    const slow = on && w.elapsed_s >= 0.5; // on later runs it is over at once: no need to say so
    $("#preparing").hidden = !slow;
    if (!on) return;
    if (!slow) {
      await new Promise((r) => setTimeout(r, 100));
      continue;
    }
    $("#prep-progress").value = (w.step - 1) / Math.max(1, w.steps);
    $("#prep-step").textContent = `step ${w.step}/${w.steps}: ${w.label} (${Math.round(w.elapsed_s)} s)`;
    status(`Preparing (first run only): step ${w.step}/${w.steps}, ${w.label}…`);
    await new Promise((r) => setTimeout(r, 400));
  }
}

// what recovery.js needs of the app
const safetyHooks = {
  applyState,
  status,
  fail,
  isDirty: () => !!(ui.state && ui.state.dirty),
  async refresh(state) {
    if (state) applyState(state);
    else await refreshState();
    await showFrame();
    await refreshOverlay();
  },
};

async function main() {
  wire();
  try {
    const opened = await pageOpened(safetyHooks); // re-reads the shot file if it changed on disk
    applyState(opened);
    await waitForWarmup();
    const ex = examples()[0];
    ui.frame = ex ? ex.frame : ui.state.shot.frames[0];
    if (ex) ui.selected = ex.frame;
    await setFrame(ui.frame);
    const e = examples().length;
    status(`Opened ${ui.state.name}: ${ui.state.clip.n_frames} frames, ${e} drawing frame${e === 1 ? "" : "s"}.`, "ok");
    document.body.dataset.ready = "1";
    startWatching(opened.disk);
  } catch (err) {
    fail(err);
    if (err instanceof ApiError && err.status === 403) {
      // opened without the session token (or from another address): say which address lets this page in
      $("#no-access-message").textContent = err.message.charAt(0).toUpperCase() + err.message.slice(1);
      $("#no-access").hidden = false;
      document.body.dataset.access = "refused";
    }
  }
}

main();
