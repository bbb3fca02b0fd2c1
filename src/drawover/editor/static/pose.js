// Pose mode: the joint panel, hand pose edits sent as gestures, the pose fit and its cancel.
import { ApiError, Coalescer, gestureId, get, send } from "./api.js";
import { showOnion } from "./draw.js";
import { setFitMarks, syncFitMarks } from "./fitmarks.js";
import { captionFor, frameURL, showFrame, showImage } from "./frames.js";
import { drawSkeleton } from "./overlay.js";
import { $, busy, exampleAt, examples, fail, guarded, imageXY, px, refreshState, status, ui } from "./state.js";

// ------------------------------------------------------------------------------------------ pose

export function updatePosePanel() {
  $("#joint-name").textContent = ui.joint || "none — click one";
  const j = ui.skeleton && ui.joint ? ui.skeleton.joints.find((x) => x.name === ui.joint) : null;
  for (const id of ["#bone-length", "#bone-scale", "#reset-joint"]) $(id).disabled = !j;
  if (j) {
    $("#bone-length").value = j.length;
    $("#bone-scale").value = j.scale;
    $("#bone-length-v").textContent = `${Math.round(j.length * 100)}%`;
    $("#bone-scale-v").textContent = `${Math.round(j.scale * 100)}%`;
  }
}

export function tool() {
  return document.querySelector('input[name="tool"]:checked').value;
}

// One pose edit; ``keepMarks``: the fit's marks stay (applying one of its alternatives), else the edit clears them.
export async function poseOp(body, final, keepMarks = false) {
  const ex = exampleAt(ui.frame);
  if (!ex) throw new ApiError(409, "Posing works at a drawing frame; add one here first.");
  const res = await send("POST", `/api/examples/${ex.frame}/pose`, body);
  if (keepMarks && ui.fitMarks) ui.fitMarks.version = res.version;
  ui.state.version = res.version;
  ui.state.dirty = res.dirty;
  ui.state.can_undo = res.can_undo;
  ui.state.can_redo = res.can_redo;
  ex.pose = res.pose;
  syncFitMarks();
  $("#dirty").hidden = !res.dirty;
  $("#undo").disabled = !res.can_undo;
  $("#redo").disabled = !res.can_redo;
  const [sk] = await Promise.all([
    get(`/api/skeleton?frame=${ui.frame}`),
    showImage(frameURL(ui.frame, { mode: "edited", scale: final ? 1 : 0.5 }), captionFor(ui.frame)),
  ]);
  ui.skeleton = sk;
  drawSkeleton();
  updatePosePanel();
  if (final) showOnion();
  return res;
}

// "Fit pose to drawing": the server fits the joints (a few seconds); the status line counts the time.
export let fitting = false;

export async function fitPose() {
  if (fitting) return;
  const ex = exampleAt(ui.frame);
  if (!ex) {
    status("Fitting works at a drawing frame: add one here first.", "error");
    return;
  }
  if (!ex.has_drawing) {
    status("Load the drawing first: the pose is fitted to it.", "error");
    return;
  }
  const chainOnly = $("#fit-chain").checked;
  if (chainOnly && !ui.joint) {
    status("Click a joint first, or untick “Only the selected joint”.", "error");
    return;
  }
  const chain = Number($("#ik-chain").value) || 2;
  const body = chainOnly ? { op: "fit", joint: ui.joint, chain } : { op: "fit" };
  const what = chainOnly ? `${ui.joint} and ${chain} joint${chain === 1 ? "" : "s"} above it` : "the pose";
  fitting = true;
  $("#fit-pose").disabled = true;
  document.body.dataset.fitting = "1";
  setFitMarks(null);
  const t0 = performance.now();
  const tick = () => status(`Fitting ${what} to the drawing… ${Math.round((performance.now() - t0) / 1000)} s (Esc cancels)`);
  tick();
  const timer = setInterval(tick, 500);
  try {
    const res = await busy.track(`Fitting ${what} to the drawing`, poseOp(body, true));
    clearInterval(timer);
    setFitMarks({ frame: ex.frame, version: res.version, ...res.fit });
    status(...fitStatus(res.fit, what, ex.frame));
    await refreshState();
  } catch (err) {
    clearInterval(timer);
    if (err instanceof ApiError && err.status === 409 && err.message.endsWith(": cancelled")) {
      status("Fit cancelled: the pose is as it was.");
    } else if (!(err instanceof ApiError && err.superseded)) {
      fail(err);
    }
  } finally {
    fitting = false;
    $("#fit-pose").disabled = false;
    delete document.body.dataset.fitting;
  }
}

// Esc during a fit: the server drops it (a cancelled fit writes nothing).
export async function cancelFit() {
  const running = await guarded(() => get("/api/jobs"));
  const job = running && running.jobs.find((j) => j.kind === "fit");
  if (job) await guarded(() => send("DELETE", `/api/jobs/${job.id}`));
}

// What the status line says after a fit: "Fitted …" (ok), or "Partly fitted …" (a warning) naming what the pose
// does not explain. Returns [text, kind].
export function fitStatus(f, what, frame) {
  const n = f.alternatives.length;
  const notes = (kinds) => f.flags.filter((x) => kinds.includes(x.kind)).map((x) => x.message).join("; ");
  if (f.partial) {
    const alts = n ? ` ${n} depth alternative${n === 1 ? "" : "s"} in the Pose panel.` : "";
    return [`Partly fitted ${what} at frame ${frame}: not explained: ${notes(["unexplained", "unsupported"])} — place ` +
      `an anchor there or fit those joints by hand (boxed on the picture). Lines ${f.residual_px_after.toFixed(1)} px ` +
      `from the ink (were ${f.residual_px_before.toFixed(1)} px).${alts} Undo puts the old pose back.`, "warn"];
  }
  const stray = notes(["stray"]);
  const alts = n ? ` ${n} other pose${n === 1 ? "" : "s"} match the drawing as well, differing in depth: try ` +
    `${n === 1 ? "it" : "them"} in the Pose panel.` : "";
  return [`Fitted ${what} at frame ${frame}: the lines are now ${f.residual_px_after.toFixed(1)} px from the ink on ` +
    `average (were ${f.residual_px_before.toFixed(1)} px), ${f.joints} joint${f.joints === 1 ? "" : "s"} turned.` +
    `${stray ? ` Note: ${stray}.` : ""}${alts} Undo puts the old pose back.`, "ok"];
}


export let poseRefused = false; // the last pose update sent was refused (its reason is in the status line)
export const poseSender = new Coalescer(async (body, final) => {
  poseRefused = !(await guarded(() => poseOp(body, final)));
});
export let poseDrag = null;

export function poseDown(ev) {
  const target = ev.target;
  const ex = exampleAt(ui.frame);
  if (!ex) {
    status("Posing works at a drawing frame: add one here first.", "error");
    return;
  }
  const t = tool();
  const xy = imageXY(ev);
  if (t === "root") {
    poseDrag = { op: "root", start: xy, gesture: gestureId() };
    status("Moving the whole character…");
  } else if (target.dataset && target.dataset.joint) {
    const name = target.dataset.joint;
    ui.joint = name;
    const j = ui.skeleton.joints.find((x) => x.name === name);
    if (!j.parent) {
      status(`${name} is the root: use “Move whole character” to move it.`, "error");
      drawSkeleton();
      return;
    }
    const parent = ui.skeleton.joints.find((x) => x.name === j.parent);
    // Turn: swing the bone that ends at this joint about its parent joint (the joint follows the pointer).
    // Move end: IK drags this joint and bends the joints above it.
    poseDrag = { op: t, joint: name, pivot: j.parent, center: parent.xy, start: xy, gesture: gestureId(), shift: ev.shiftKey };
    status(t === "ik" ? `Moving ${name}; ${$("#ik-chain").value} joints above it follow.` : `Swinging ${name} about ${j.parent}…`);
  } else {
    ui.joint = null;
    drawSkeleton();
    updatePosePanel();
    return;
  }
  $("#overlay").setPointerCapture(ev.pointerId);
  drawSkeleton();
  updatePosePanel();
}

export function poseBody(d, xy) {
  if (d.op === "root") return { op: "root", delta: [xy[0] - d.start[0], xy[1] - d.start[1]], gesture: d.gesture };
  if (d.op === "ik") {
    return { op: "ik", joint: d.joint, target: xy, chain: Number($("#ik-chain").value) || 2, gesture: d.gesture };
  }
  if (d.shift) {
    const k = 0.01;
    return { op: "rotate", joint: d.pivot, angles: { up: (xy[0] - d.start[0]) * k, right: (xy[1] - d.start[1]) * k }, gesture: d.gesture };
  }
  const a0 = Math.atan2(d.start[1] - d.center[1], d.start[0] - d.center[0]);
  const a1 = Math.atan2(xy[1] - d.center[1], xy[0] - d.center[0]);
  let a = a1 - a0;
  if (d.lastAngle !== undefined) {
    while (a - d.lastAngle > Math.PI) a -= 2 * Math.PI;
    while (a - d.lastAngle < -Math.PI) a += 2 * Math.PI;
  }
  d.lastAngle = a;
  return { op: "rotate", joint: d.pivot, angles: { view: a }, gesture: d.gesture };
}

export function poseMove(ev) {
  if (!poseDrag) return;
  const xy = imageXY(ev);
  poseDrag.moved = true;
  poseDrag.last = xy;
  poseSender.push(poseBody(poseDrag, xy), false);
}

export async function poseUp(ev) {
  const d = poseDrag;
  poseDrag = null;
  if (!d) return;
  if ($("#overlay").hasPointerCapture(ev.pointerId)) $("#overlay").releasePointerCapture(ev.pointerId);
  if (!d.moved) {
    status(`Selected ${d.joint || "the character"}. Drag to pose it.`);
    return;
  }
  await poseSender.flush();
  await poseSender.push(poseBody(d, d.last), true);
  if (poseRefused) return; // the status line says why; the skeleton was re-read from the server
  const what = d.op === "root" ? "Moved the character" : d.op === "ik" ? `Moved ${d.joint} (IK)` : `Turned ${d.pivot}`;
  status(`${what} at frame ${ui.frame}.`, "ok");
  await refreshState();
}

export async function slider(op, value) {
  if (!ui.joint) return;
  await poseSender.push({ op, joint: ui.joint, value: Number(value), gesture: `${op}-${ui.joint}-${sliderGesture}` }, false);
}
export let sliderGesture = gestureId();

// A bone length or scale slider let go: its gesture ends (the next drag is a new undo step).
export async function sliderDone(id) {
  await poseSender.flush();
  sliderGesture = gestureId();
  if (poseRefused) return; // the status line says why
  await showFrame();
  await refreshState();
  status(`${ui.joint}: ${id === "#bone-length" ? "bone length" : "scale"} ${Math.round($(id).value * 100)}%.`, "ok");
}
