// After a pose fit: the marks of what it did not explain, and its depth alternatives as thumbnails.
import { ApiError } from "./api.js";
import { el } from "./overlay.js";
import { fitting, poseOp } from "./pose.js";
import { $, examples, fail, guarded, px, refreshState, status, ui } from "./state.js";

// ------------------------------------------------------------------------------------------ fit marks
// After a fit: a box around each part of the drawing it flags, and its depth alternatives as buttons. They belong
// to the state the fit (or one of its alternatives) left: the next edit, undo or another frame clears them.

export function setFitMarks(marks) {
  ui.fitMarks = marks ? { ...marks, active: null, fitVersion: marks.version } : null;
  syncFitMarks();
  drawFitMarks();
}

export function syncFitMarks() {
  const m = ui.fitMarks;
  if (m && (m.frame !== ui.frame || !ui.state || m.version !== ui.state.version)) setFitMarks(null);
}

export function flipLabel(a) {
  return a.flipped.startsWith("(") ? "the unflipped pose" : `${a.flipped} flipped in depth`;
}

export function drawFitMarks() {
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
export function drawAlternatives(m) {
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
export async function tryAlternative(a) {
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
