// What is drawn over the picture (the skeleton, the anchors, the preview's anchors) and the modes.
import { get } from "./api.js";
import { cancelPendingAnchor } from "./anchors.js";
import { pen } from "./draw.js";
import { select } from "./examples.js";
import { showFrame, timeline } from "./frames.js";
import { play } from "./playback.js";
import { updatePosePanel } from "./pose.js";
import { $, exampleAt, examples, guarded, px, selectedExample, status, SVG, ui } from "./state.js";

// ------------------------------------------------------------------------------------------ overlay (skeleton, anchors)

export function clearOverlay() {
  $("#overlay").replaceChildren();
}

export async function refreshOverlay() {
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

export function el(name, attrs, parent) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.append(e);
  return e;
}

export function drawSkeleton() {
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

export function drawAnchors() {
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
export function drawPreviewAnchors() {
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
// ------------------------------------------------------------------------------------------ modes

export function setMode(mode) {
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
