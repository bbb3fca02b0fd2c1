// drawover editor client: the view, the panels and every interaction. Frames are rendered by the server.
import { ApiError, ClickQueue, Coalescer, gestureId, get, send, upload } from "./api.js";
import { Busy } from "./busy.js";
import { OnionSkin } from "./onion.js";
import { Pen } from "./pen.js";
import { Timeline } from "./timeline.js";
import { ask, pageOpened, saveChecked, startWatching } from "./recovery.js";
import { Viewport } from "./viewport.js";

const $ = (sel) => document.querySelector(sel);
const SVG = "http://www.w3.org/2000/svg";
const busy = new Busy($("#busy"));

const ui = {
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

function status(text, kind = "") {
  const el = $("#status");
  el.textContent = text;
  el.className = kind;
}

function fail(err) {
  let msg = err instanceof ApiError ? err.message : `Something went wrong: ${err.message || err}`;
  msg = msg.charAt(0).toUpperCase() + msg.slice(1);
  status(msg, "error");
}

// Run one interaction. A refused edit shows the server's reason and the client re-reads the server's state, so
// nothing on screen claims what the server did not do. An answer superseded by a newer request is dropped.
async function guarded(fn) {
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
async function resync() {
  try {
    applyState(await get("/api/state"));
    await refreshOverlay();
  } catch {
    // the status line already says what went wrong
  }
}

// ------------------------------------------------------------------------------------------ state

function examples() {
  return ui.state ? ui.state.shot.examples : [];
}

function exampleAt(frame) {
  return examples().find((e) => e.frame === frame) || null;
}

function selectedExample() {
  return ui.selected === null ? null : exampleAt(ui.selected);
}

function applyState(s) {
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

async function refreshState() {
  applyState(await get("/api/state"));
}

// ------------------------------------------------------------------------------------------ layout

function fitStage() {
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
function imageXY(ev) {
  const r = $("#stage").getBoundingClientRect();
  const w = Number($("#stage").dataset.w);
  const h = Number($("#stage").dataset.h);
  return [((ev.clientX - r.left) / r.width) * w, ((ev.clientY - r.top) / r.height) * h];
}

// size of one screen pixel in image pixels (to keep handles a constant size on screen)
function px() {
  const r = $("#stage").getBoundingClientRect();
  return Number($("#stage").dataset.w) / Math.max(1, r.width);
}

// ------------------------------------------------------------------------------------------ frames

function frameURL(frame, opts = {}) {
  const mode = opts.mode || ui.show;
  const q = new URLSearchParams({ frame, mode, v: ui.state ? ui.state.version : 0 });
  if (opts.scale && opts.scale !== 1) q.set("scale", opts.scale);
  return `/api/frame.png?${q}`;
}

// Load an image URL into the frame <img> once it has arrived; older requests never overwrite newer ones. While a
// new picture is coming (over 150 ms) the old one is dimmed, the caption names the one coming, and the busy
// indicator says what is being made (``label``).
const frameCache = new Map(); // url -> decoded Image, for playback of frames already seen (same state version)

function showImage(url, caption, label) {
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

function putImage(url, caption) {
  $("#frame-img").src = url;
  $("#frame-img").dataset.url = url;
  $("#stage").classList.remove("stale");
  if (caption !== undefined) $("#view-caption").textContent = caption;
}

function remember(url, img) {
  frameCache.set(url, img);
  if (frameCache.size > 400) frameCache.delete(frameCache.keys().next().value);
}

function captionFor(frame) {
  const ex = exampleAt(frame);
  const names = { edited: "posed", original: "original motion", stylized: "stylized" };
  return `Frame ${frame} · ${names[ui.show]}${ex ? " · drawing frame" : ""}`;
}

async function showFrame(opts = {}) {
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

function updateDrawingOverlay() {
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

async function setFrame(frame, opts = {}) {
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

// ------------------------------------------------------------------------------------------ examples panel

function renderExampleList() {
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

function select(frame, { jump }) {
  if (ui.selected !== frame) {
    ui.selected = frame;
    ui.anchorSel = null;
    cancelPendingAnchor();
  }
  renderExampleList();
  timeline.set(ui.state.shot.frames[0], ui.state.shot.frames[1], examples().map((e) => ({ ...e })), ui.selected);
  if (jump && ui.frame !== frame) setFrame(frame);
}

async function addExample() {
  await guarded(async () => {
    applyState(await send("POST", "/api/examples", { frame: ui.frame }));
    select(ui.frame, { jump: false });
    const ex = exampleAt(ui.frame);
    status(`Added a drawing frame at ${ui.frame} (eases in over ${ex.before}, out over ${ex.after} frames). ` +
      "Download the frame, draw over it, and load the drawing.", "ok");
    await showFrame();
  });
}

async function removeExample() {
  const ex = selectedExample();
  if (!ex) return;
  await guarded(async () => {
    applyState(await send("DELETE", `/api/examples/${ex.frame}`));
    status(`Removed the drawing frame ${ex.frame} (Undo brings it back).`, "ok");
    await showFrame();
    await refreshOverlay();
  });
}

async function setRange(frame, change, gesture) {
  const s = await send("PATCH", `/api/examples/${frame}`, { ...change, gesture });
  applyState(s);
  const e = exampleAt(frame);
  status(`Frame ${frame}: eases in over ${e.before} and out over ${e.after} frames.`);
}

let rangeGesture = null;
const rangeSender = new Coalescer((frame, change, gesture) => guarded(() => setRange(frame, change, gesture)));

// A drawing loaded or dropped goes to the frame under the playhead (a drawing frame is made there if there is
// none). Replacing a drawing that has anchors asks first whether they still fit it.
async function uploadDrawing(file) {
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

// ------------------------------------------------------------------------------------------ overlay (skeleton, anchors)

function clearOverlay() {
  $("#overlay").replaceChildren();
}

async function refreshOverlay() {
  if (!ui.state) return;
  if (ui.mode === "pose") {
    ui.skeleton = await guarded(() => get(`/api/skeleton?frame=${ui.frame}`));
    drawSkeleton();
  } else if (ui.mode === "anchors" && exampleAt(ui.frame)) {
    ui.anchors = await guarded(() => get(`/api/examples/${ui.frame}/anchors`));
    drawAnchors();
  } else if (ui.mode === "preview" && exampleAt(ui.frame) && !ui.playing) {
    ui.anchors = await guarded(() => get(`/api/examples/${ui.frame}/anchors?curves=0`));
    drawPreviewAnchors();
  } else {
    clearOverlay();
  }
  updatePosePanel();
}

function el(name, attrs, parent) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.append(e);
  return e;
}

function drawSkeleton() {
  const svg = $("#overlay");
  svg.replaceChildren();
  if (!ui.skeleton) return;
  const r = 6 * px();
  const byName = Object.fromEntries(ui.skeleton.joints.map((j) => [j.name, j]));
  const g = el("g", {}, svg);
  for (const j of ui.skeleton.joints) {
    if (!j.parent || !byName[j.parent]) continue;
    const p = byName[j.parent];
    el("line", { x1: p.xy[0], y1: p.xy[1], x2: j.xy[0], y2: j.xy[1], class: "bone", "stroke-width": 5 * px() }, g);
    el("line", { x1: p.xy[0], y1: p.xy[1], x2: j.xy[0], y2: j.xy[1], class: "bone-core", "stroke-width": 2.5 * px() }, g);
  }
  for (const j of ui.skeleton.joints) {
    const cls = ["joint"];
    if (j.posed) cls.push("posed");
    if (j.name === ui.skeleton.root) cls.push("root");
    if (j.name === ui.joint) cls.push("selected");
    const c = el("circle", { cx: j.xy[0], cy: j.xy[1], r, class: cls.join(" "), "stroke-width": (j.name === ui.joint ? 3 : 1.5) * px() }, g);
    c.dataset.joint = j.name;
    c.dataset.testid = `joint-${j.name}`;
    const t = el("title", {}, c);
    t.textContent = j.name;
  }
}

function drawAnchors() {
  const svg = $("#overlay");
  svg.replaceChildren();
  const data = ui.anchors;
  if (!data) return;
  const r = 5.5 * px();
  for (const c of data.curves || []) {
    const extra = c.used ? "" : " unused";
    const w = { "stroke-width": 2 * px() };
    if (c.mesh) el("polyline", { points: c.mesh.map((p) => p.join(",")).join(" "), class: `curve-mesh${extra}`, ...w }, svg);
    if (c.ink) el("polyline", { points: c.ink.map((p) => p.join(",")).join(" "), class: `curve-ink${extra}`, ...w }, svg);
  }
  data.anchors.forEach((a, i) => {
    el("line", { x1: a.mesh_at[0], y1: a.mesh_at[1], x2: a.xy[0], y2: a.xy[1], class: "link", "stroke-width": 1.2 * px() }, svg);
  });
  data.anchors.forEach((a, i) => {
    const sel = i === ui.anchorSel ? " selected" : "";
    const sw = (i === ui.anchorSel ? 3 : 1.5) * px();
    const m = el("circle", { cx: a.mesh_at[0], cy: a.mesh_at[1], r, class: `anchor-mesh${sel}`, "stroke-width": sw }, svg);
    m.dataset.anchor = i;
    m.dataset.end = "mesh";
    const k = el("circle", { cx: a.xy[0], cy: a.xy[1], r, class: `anchor-ink${sel}`, "stroke-width": sw }, svg);
    k.dataset.anchor = i;
    k.dataset.end = "ink";
    const label = el("text", { x: a.xy[0] + r * 1.3, y: a.xy[1] - r * 1.3, class: "anchor-label", "font-size": 12 * px(), "stroke-width": 3 * px() }, svg);
    label.textContent = i + 1;
  });
  if (ui.pendingMesh) {
    el("circle", { cx: ui.pendingMesh.at[0], cy: ui.pendingMesh.at[1], r: r * 1.6, class: "pending", "stroke-width": 2 * px() }, svg);
    el("circle", { cx: ui.pendingMesh.at[0], cy: ui.pendingMesh.at[1], r, class: "anchor-mesh", "stroke-width": 1.5 * px() }, svg);
  }
  for (const m of ui.provisional) {
    const c = el("circle", { cx: m.xy[0], cy: m.xy[1], r, class: `anchor-${m.end} provisional`, "stroke-width": 1.5 * px() }, svg);
    c.dataset.testid = `provisional-${m.end}`;
  }
  $("#anchor-count").textContent = data.anchors.length;
  $("#pairs-note").textContent = data.pairs_count ? `(+ ${data.pairs_count} pairs from another program)` : "";
  $("#delete-anchor").disabled = ui.anchorSel === null;
  const curves = data.curves || [];
  const used = curves.filter((c) => c.used).length;
  $("#curve-note").textContent = curves.length
    ? `${used} of ${curves.length} lines between anchors matched to the ink` + (used < curves.length ? " (grey: not matched — add an anchor between)" : "")
    : "";
  $("#curve-note").title = (data.notes || []).join("\n");
}

// In the preview the drawing ends of the anchors can be dragged: the stylized frame follows.
function drawPreviewAnchors() {
  const svg = $("#overlay");
  svg.replaceChildren();
  if (!ui.anchors || ui.beforeAfter === "before") return;
  const r = 5 * px();
  ui.anchors.anchors.forEach((a, i) => {
    const k = el("circle", { cx: a.xy[0], cy: a.xy[1], r, class: "anchor-ink", "stroke-width": 1.5 * px() }, svg);
    k.dataset.anchor = i;
    k.dataset.end = "ink";
    const t = el("title", {}, k);
    t.textContent = `Anchor ${i + 1}: drag to move where it goes in the drawing`;
  });
}

async function showPreview(quick) {
  const f = ui.frame;
  const q = new URLSearchParams({ v: ui.state.version });
  if (quick) q.set("quick", "1");
  return showImage(`/api/examples/${f}/preview.png?${q}`, `Frame ${f} · after: stylized to the drawing${quick ? " (refining…)" : ""}`,
    quick ? "Bending the character to the drawing" : "Tracing the lines and bending the character to the drawing");
}

async function previewDown(ev) {
  const t = ev.target;
  if (!(t.dataset && t.dataset.anchor !== undefined)) return;
  anchorDrag = { index: Number(t.dataset.anchor), end: "ink", gesture: gestureId(), moved: false, preview: true };
  $("#overlay").setPointerCapture(ev.pointerId);
}

async function previewUp(ev) {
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

// ------------------------------------------------------------------------------------------ modes

function setMode(mode) {
  ui.mode = mode;
  for (const b of document.querySelectorAll(".mode")) b.classList.toggle("active", b.dataset.mode === mode);
  for (const p of document.querySelectorAll(".mode-panel")) p.hidden = p.dataset.for !== mode;
  cancelPendingAnchor();
  $("#stage").dataset.mode = mode;
  if (mode !== "draw") pen.cancel();
  const needsExample = mode === "pose" || mode === "anchors" || mode === "preview";
  if (needsExample && !exampleAt(ui.frame)) {
    const ex = selectedExample() || examples()[0];
    if (ex) {
      select(ex.frame, { jump: true });
    } else {
      status("Add a drawing frame first: posing, anchors and the preview work at a drawing's frame.", "error");
    }
  }
  const hints = {
    view: "View: scrub the timeline or press Space to play.",
    pose: "Pose: drag a joint to turn it (Shift: towards/away from you); pick “Move end” to drag hands and feet.",
    anchors: "Anchors: click a line of the character, then click the same place in the drawing.",
    preview: "Preview: the drawing's frame after stylizing. B switches before/after.",
    draw: "Draw: draw over the frame (B brush, E eraser, [ and ] size); each stroke goes into this frame's drawing.",
  };
  if (exampleAt(ui.frame) || mode === "view" || mode === "draw") status(hints[mode]);
  showFrame();
  refreshOverlay();
}

// ------------------------------------------------------------------------------------------ pose

function updatePosePanel() {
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

function tool() {
  return document.querySelector('input[name="tool"]:checked').value;
}

// One pose edit; ``keepMarks``: the fit's marks stay (applying one of its alternatives), else the edit clears them.
async function poseOp(body, final, keepMarks = false) {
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
let fitting = false;

async function fitPose() {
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
async function cancelFit() {
  const running = await guarded(() => get("/api/jobs"));
  const job = running && running.jobs.find((j) => j.kind === "fit");
  if (job) await guarded(() => send("DELETE", `/api/jobs/${job.id}`));
}

// What the status line says after a fit: "Fitted …" (ok), or "Partly fitted …" (a warning) naming what the pose
// does not explain. Returns [text, kind].
function fitStatus(f, what, frame) {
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

// ------------------------------------------------------------------------------------------ fit marks
// After a fit: a box around each part of the drawing it flags, and its depth alternatives as buttons. They belong
// to the state the fit (or one of its alternatives) left: the next edit, undo or another frame clears them.

function setFitMarks(marks) {
  ui.fitMarks = marks ? { ...marks, active: null, fitVersion: marks.version } : null;
  syncFitMarks();
  drawFitMarks();
}

function syncFitMarks() {
  const m = ui.fitMarks;
  if (m && (m.frame !== ui.frame || !ui.state || m.version !== ui.state.version)) setFitMarks(null);
}

function flipLabel(a) {
  return a.flipped.startsWith("(") ? "the unflipped pose" : `${a.flipped} flipped in depth`;
}

function drawFitMarks() {
  const svg = $("#marks");
  svg.replaceChildren();
  const m = ui.fitMarks;
  drawAlternatives(m);
  if (!m) return;
  const pad = 4;
  for (const f of m.flags) {
    const [x0, y0, x1, y1] = f.region_px;
    const cls = f.kind === "stray" ? " stray" : "";
    const r = { x: x0 - pad, y: y0 - pad, width: x1 - x0 + 2 * pad, height: y1 - y0 + 2 * pad, rx: 3 * px() };
    el("rect", { ...r, class: "flag-halo", "stroke-width": 4.5 * px() }, svg);
    const box = el("rect", { ...r, class: `flag-box${cls}`, "stroke-width": 2 * px() }, svg);
    box.dataset.testid = `flag-${f.kind}`;
    el("title", {}, box).textContent = f.message;
    const above = y0 - pad > 16 * px();
    const label = el("text", { x: x0 - pad, y: above ? y0 - pad - 4 * px() : y1 + pad + 13 * px(), class: `flag-label${cls}`,
      "font-size": 12 * px(), "stroke-width": 3 * px() }, svg);
    label.textContent = { stray: "stray ink, left out", unsupported: `${f.part}: no ink under it` }[f.kind] ||
      `not explained (near ${f.part})`;
  }
}

// The fit's depth alternatives: a button each, with a thumbnail of the character in that pose (rendered by the
// server, not applied). Built once per fit; applying one only moves the highlight.
function drawAlternatives(m) {
  const box = $("#fit-alt-buttons");
  $("#fit-alternatives").hidden = !m || !m.alternatives.length;
  if (!m || !m.alternatives.length) {
    box.replaceChildren();
    delete box.dataset.fit;
    return;
  }
  const key = `${m.frame}@${m.fitVersion}`;
  if (box.dataset.fit !== key) {
    box.replaceChildren();
    box.dataset.fit = key;
    const scale = Math.min(1, Math.max(0.2, 240 / ui.state.image.height)); // thumbnails ~2x their size on screen
    for (const a of m.alternatives) {
      const b = document.createElement("button");
      const img = document.createElement("img");
      img.alt = `the character with ${flipLabel(a)}`;
      img.src = `/api/examples/${m.frame}/alternatives/${a.index}.png?scale=${scale}&fit=${m.fitVersion}`;
      img.dataset.testid = `alternative-thumb-${a.index}`;
      const label = document.createElement("span");
      label.textContent = `Try ${flipLabel(a)} (${a.residual_px.toFixed(1)} px)`;
      b.append(img, label);
      b.title = `Matches the drawing ${a.residual_px.toFixed(2)} px from the ink on average; prior cost ${a.prior_cost} ` +
        "(how far from the captured motion; the fit is the nearest)";
      b.dataset.testid = `alternative-${a.index}`;
      b.addEventListener("click", () => tryAlternative(a));
      box.append(b);
    }
    $("#fit-alternatives").scrollIntoView({ block: "nearest" });
  }
  for (const b of box.children) b.classList.toggle("active", b.dataset.testid === `alternative-${m.active}`);
}

// Apply one of the fit's depth alternatives (one undoable edit); the status says "applied" once the server has.
async function tryAlternative(a) {
  const m = ui.fitMarks;
  if (!m || fitting) return;
  const what = flipLabel(a);
  status(`Trying ${what}…`);
  try {
    await poseOp({ op: "alternative", index: a.index }, true, true);
  } catch (err) {
    if (err instanceof ApiError && err.status === 409) setFitMarks(null); // the alternatives no longer apply
    fail(err);
    return;
  }
  m.active = a.index;
  drawFitMarks();
  const done = `Applied ${what} at frame ${m.frame} (lines ${a.residual_px.toFixed(1)} px from the ink).`;
  const missing = m.flags.filter((x) => x.kind !== "stray").map((x) => x.message).join("; ");
  if (m.partial) {
    status(`${done} The fit left unexplained (measured on its own pose, not this one): ${missing} — place an anchor there or fit those joints by hand. Undo goes back.`, "warn");
  } else {
    status(`${done} Undo goes back to the fit.`, "ok");
  }
  await guarded(refreshState);
}

let poseRefused = false; // the last pose update sent was refused (its reason is in the status line)
const poseSender = new Coalescer(async (body, final) => {
  poseRefused = !(await guarded(() => poseOp(body, final)));
});
let poseDrag = null;

function poseDown(ev) {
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

function poseBody(d, xy) {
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

function poseMove(ev) {
  if (!poseDrag) return;
  const xy = imageXY(ev);
  poseDrag.moved = true;
  poseDrag.last = xy;
  poseSender.push(poseBody(poseDrag, xy), false);
}

async function poseUp(ev) {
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

async function slider(op, value) {
  if (!ui.joint) return;
  await poseSender.push({ op, joint: ui.joint, value: Number(value), gesture: `${op}-${ui.joint}-${sliderGesture}` }, false);
}
let sliderGesture = gestureId();

// ------------------------------------------------------------------------------------------ anchors

let anchorDrag = null;

async function anchorsChanged(res, message, kind = "ok") {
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

async function anchorDown(ev) {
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
const clicks = new ClickQueue(fail);
let nextEnd = "mesh";

function anchorClick(ex, xy) {
  const end = nextEnd;
  nextEnd = end === "mesh" ? "ink" : "mesh";
  const mark = { end, xy };
  ui.provisional.push(mark);
  drawAnchors();
  clicks.push(() => (end === "mesh" ? meshClick(ex, xy, mark) : inkClick(ex, xy, mark)));
}

function cancelPendingAnchor() {
  ui.pendingMesh = null;
  if (!clicks.pending) {
    nextEnd = "mesh";
    ui.provisional = [];
  }
}

function dropMark(mark) {
  ui.provisional = ui.provisional.filter((m) => m !== mark);
}

async function meshClick(ex, xy, mark) {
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

async function inkClick(ex, xy, mark) {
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

function anchorMove(ev) {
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

async function anchorUp(ev) {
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
function movedStatus(d, res) {
  const where = d.end === "mesh" ? "the character's line" : "the ink";
  if (!res.changed) return [`Anchor ${d.index + 1} did not change: it snapped back to the same place on ${where}.`, ""];
  return [`Anchor ${d.index + 1} moved (snapped to ${where}).`, "ok"];
}

async function deleteAnchor() {
  if (ui.anchorSel === null || !exampleAt(ui.frame)) return;
  const i = ui.anchorSel;
  const res = await guarded(() => send("DELETE", `/api/examples/${ui.frame}/anchors/${i}`));
  if (!res) return;
  ui.anchorSel = null;
  await anchorsChanged(res, `Anchor ${i + 1} removed (Undo brings it back).`);
}

// ------------------------------------------------------------------------------------------ playback

async function play(range) {
  if (ui.playing) {
    ui.playing = false;
    return;
  }
  const [a, b] = range || ui.state.shot.frames;
  ui.playing = true;
  $("#play").textContent = "❚❚ Pause";
  clearOverlay();
  showOnion();
  const fps = ui.state.clip.fps;
  const start = range ? a : ui.frame >= b ? a : ui.frame;
  const showMode = range ? "stylized" : ui.show;
  status(showMode === "stylized" ? "Playing the stylized result (the first pass solves the drawings)…" : "Playing…");
  // The clock runs from the first frame shown. A frame that comes late (the whole-shot solve before the first
  // stylized frame, a frame drawn for the first time) holds the clock: playback goes on from the next frame, every
  // frame shown, instead of skipping ahead. Frames seen before come from the client's cache at the shot's rate.
  let t0 = null;
  let failed = false;
  let k = 0; // frames advanced since the start
  const label = showMode === "stylized" ? "Solving the drawings for the whole shot (the first stylized frame)" : undefined;
  try {
    while (ui.playing) {
      const f = range ? start + k : a + ((start - a + k) % (b - a + 1));
      if (f > b) break;
      ui.frame = f;
      $("#frame").value = f;
      timeline.setFrame(f);
      syncFitMarks();
      const ok = await showImage(frameURL(f, { mode: showMode, scale: 0.5 }), `Frame ${f} · playing ${showMode === "stylized" ? "stylized" : ""}`, label);
      if (!ok) {
        failed = true; // the status line has the server's reason
        break;
      }
      const now = performance.now();
      if (t0 === null) t0 = now - (k * 1000) / fps;
      const due = t0 + ((k + 1) * 1000) / fps;
      if (now < due) await new Promise((r) => setTimeout(r, due - now));
      else t0 = now - ((k + 1) * 1000) / fps; // late: the clock waits for it, no frame is skipped
      k += 1;
    }
  } finally {
    ui.playing = false;
    $("#play").textContent = "▶ Play";
    if (!failed) status(range && ui.frame === b ? `Played frames ${a}–${b}.` : `Stopped at frame ${ui.frame}.`);
    await setFrame(ui.frame);
  }
}

// ------------------------------------------------------------------------------------------ history, save, export

async function undoRedo(which) {
  if (pen.stroke) return; // not in the middle of a stroke (as in a paint program)
  await pen.idle(); // a stroke still being sent is the last edit: undo takes that one
  const s = await guarded(() => send("POST", `/api/${which}`));
  if (!s) return;
  applyState(s);
  status(which === "undo" ? "Undone." : "Redone.", "ok");
  await showFrame();
  await refreshOverlay();
}

async function save() {
  await pen.idle();
  const res = await guarded(() => busy.track("Saving", saveChecked()));
  if (!res) return;
  applyState(res);
  const missing = res.missing_drawings || [];
  status(`Saved ${res.name}` + (missing.length ? ` — frame(s) ${missing.join(", ")} still need a drawing.` : "."), missing.length ? "" : "ok");
}

let exportTimer = null;

async function exportShot() {
  await pen.idle();
  const res = await guarded(() => send("POST", "/api/export"));
  if (!res) return;
  await refreshState();
  $("#export-box").hidden = false;
  $("#dl-glb").hidden = true;
  $("#dl-mp4").hidden = true;
  status("Saved. Exporting: solving the drawings, then rendering every frame…");
  clearInterval(exportTimer);
  exportTimer = setInterval(pollExport, 500);
  pollExport();
}

async function pollExport() {
  const s = await guarded(() => get("/api/export"));
  if (!s) return;
  $("#export-progress").value = s.progress;
  $("#export-message").textContent = s.message;
  if (s.state === "running") return;
  clearInterval(exportTimer);
  if (s.state === "done") {
    const t = Date.now();
    if (s.files.includes("stylized.glb")) {
      $("#dl-glb").href = `/api/export/files/stylized.glb?t=${t}`;
      $("#dl-glb").hidden = false;
    }
    if (s.files.includes("preview.mp4")) {
      $("#dl-mp4").href = `/api/export/files/preview.mp4?t=${t}`;
      $("#dl-mp4").hidden = false;
    }
    $("#export-message").textContent = `done in ${s.elapsed_s} s`;
    status(`Exported to ${s.folder}: download stylized.glb and preview.mp4 above.`, "ok");
  } else if (s.state === "failed") {
    status(`Export failed: ${s.message}`, "error");
  }
}

// ------------------------------------------------------------------------------------------ draw, onion skin, zoom
// The pen (pen.js) draws on a layer over the frame; every stroke is uploaded as the example's drawing, one server
// edit each, so the editor's Undo takes back one stroke and the layer is then reloaded from the server: the server's
// undo stack stays the one history. The onion skin (onion.js) and the zoom (viewport.js) only change the view.

const pen = new Pen($("#pen-layer"), {
  commit: commitStroke,
  onError: (err) => {
    fail(err);
    syncPen();
  },
  onIdle: () => syncPen(),
});
const onion = new OnionSkin($("#onion"));
const viewport = new Viewport($("#viewport"), $("#stage"), {
  onChange: redrawOverlays,
  onSpaceTap: () => play(),
  onPinchStart: () => pen.cancel(),
});

// One stroke's result: the whole layer as the drawing of ``frame`` (a drawing frame is added there if none).
async function commitStroke(frame, blob) {
  const fresh = !exampleAt(frame);
  const file = new File([blob], `f${String(frame).padStart(4, "0")}.png`, { type: "image/png" });
  // one request, one undo step: the drawing frame is made here if there is none, its anchors are kept
  const s = await upload(`/api/frames/${frame}/drawing?anchors=keep`, file);
  applyState(s);
  if (fresh) select(frame, { jump: false });
  status(`Stroke added to the drawing of frame ${frame} (Undo takes it back; Save writes the drawing beside the shot).`, "ok");
  return s.drawing;
}

// Show the pen layer in Draw mode, holding the drawing of the frame under the playhead.
function syncPen() {
  const layer = $("#pen-layer");
  layer.hidden = ui.mode !== "draw";
  layer.style.opacity = $("#opacity").value;
  if (ui.mode !== "draw" || !ui.state || pen.busy()) return;
  const ex = exampleAt(ui.frame);
  const drawing = ex && ex.has_drawing ? ex.drawing : null;
  if (pen.shows.frame === ui.frame && pen.shows.drawing === drawing) return;
  const url = drawing ? `/api/examples/${ex.frame}/drawing?d=${encodeURIComponent(drawing)}&v=${ui.state.version}` : null;
  pen.load(ui.frame, drawing, url);
}

function penDown(ev) {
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

function penMove(ev) {
  const samples = ev.getCoalescedEvents ? ev.getCoalescedEvents() : [];
  for (const e of samples.length ? samples : [ev]) pen.extend(e, imageXY(e));
  pen.cursor($("#overlay"), imageXY(ev), px());
}

function penUp(ev) {
  if ($("#overlay").hasPointerCapture(ev.pointerId)) $("#overlay").releasePointerCapture(ev.pointerId);
  if (ev.type === "pointercancel") pen.cancel();
  else pen.end(imageXY(ev));
}

function setPenTool(tool) {
  pen.tool = tool;
  document.querySelector(`input[name="pen-tool"][value="${tool}"]`).checked = true;
  $("#pen-size").value = pen.size;
  $("#pen-size-v").textContent = `${pen.size} px`;
}

// The keys of the pen and the onion skin (as in Krita and Grease Pencil); true when the key was taken.
function drawKey(ev) {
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

function configureOnion() {
  onion.configure({ on: $("#onion-on").checked, count: Number($("#onion-count").value), step: Number($("#onion-step").value) });
  showOnion();
}

// The onion skin of the frame under the playhead, of the motion on screen (not over the stylized result).
function showOnion() {
  if (!ui.state) return;
  const mode = ui.mode === "view" && ui.show === "original" ? "original" : "edited";
  const visible = !ui.playing && ui.mode !== "preview" && !(ui.mode === "view" && ui.show === "stylized");
  const poseKey = JSON.stringify(examples().map((e) => [e.frame, e.before, e.after, e.pose]));
  onion.show({ frame: ui.frame, range: ui.state.shot.frames, mode, poseKey, visible });
}

// After a zoom: handles and labels keep their size on screen.
function redrawOverlays() {
  const r = $("#stage").getBoundingClientRect();
  $("#zoom-level").textContent = `${Math.round((100 * r.width) / Number($("#stage").dataset.w || r.width))}%`;
  if (!ui.state || ui.playing) return;
  if (ui.mode === "pose" && ui.skeleton) drawSkeleton();
  else if (ui.mode === "anchors" && exampleAt(ui.frame) && ui.anchors) drawAnchors();
  else if (ui.mode === "preview" && exampleAt(ui.frame)) drawPreviewAnchors();
  if (ui.fitMarks) drawFitMarks();
}

function wireDraw() {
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

// ------------------------------------------------------------------------------------------ wiring

const timeline = new Timeline($("#timeline"), {
  onScrub: (f) => setFrame(f, { scale: ui.playing ? 0.5 : 1 }),
  onSelect: (f) => select(f, { jump: true }),
  onRange: (frame, change, final) => {
    if (!rangeGesture) rangeGesture = gestureId();
    const g = rangeGesture;
    if (final) rangeGesture = null;
    rangeSender.push(frame, change, g);
  },
});

function wire() {
  wireDraw();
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
    $(id).addEventListener("change", async () => {
      await poseSender.flush();
      sliderGesture = gestureId();
      if (poseRefused) return; // the status line says why
      await showFrame();
      await refreshState();
      status(`${ui.joint}: ${id === "#bone-length" ? "bone length" : "scale"} ${Math.round($(id).value * 100)}%.`, "ok");
    });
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
