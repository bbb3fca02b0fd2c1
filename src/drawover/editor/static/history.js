// Undo and redo, save, and the export with its progress.
import { get, send } from "./api.js";
import { saveChecked } from "./recovery.js";
import { pen } from "./draw.js";
import { showFrame } from "./frames.js";
import { refreshOverlay } from "./overlay.js";
import { $, applyState, busy, guarded, refreshState, status } from "./state.js";

// ------------------------------------------------------------------------------------------ history, save, export

export async function undoRedo(which) {
  if (pen.stroke) return; // not in the middle of a stroke (as in a paint program)
  await pen.idle(); // a stroke still being sent is the last edit: undo takes that one
  const s = await guarded(() => send("POST", `/api/${which}`));
  if (!s) return;
  applyState(s);
  status(which === "undo" ? "Undone." : "Redone.", "ok");
  await showFrame();
  await refreshOverlay();
}

export async function save() {
  await pen.idle();
  const res = await guarded(() => busy.track("Saving", saveChecked()));
  if (!res) return;
  applyState(res);
  const missing = res.missing_drawings || [];
  status(`Saved ${res.name}` + (missing.length ? ` — frame(s) ${missing.join(", ")} still need a drawing.` : "."), missing.length ? "" : "ok");
}

export let exportTimer = null;

export async function exportShot() {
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

export async function pollExport() {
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
