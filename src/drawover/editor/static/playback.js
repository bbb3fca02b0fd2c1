// Playback of the shot (or an example's range) at its frame rate, from the frames already fetched.
import { showOnion } from "./draw.js";
import { syncFitMarks } from "./fitmarks.js";
import { frameURL, setFrame, showImage, timeline } from "./frames.js";
import { clearOverlay } from "./overlay.js";
import { $, status, ui } from "./state.js";

// ------------------------------------------------------------------------------------------ playback

export async function play(range) {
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
