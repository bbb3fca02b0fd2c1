// The editor's 3D pane: the last exported stylized.glb in the viewer of `drawover view` (served by the editor at
// /viewer/, the page's import map names its three.js). The "3D" button opens it over the 2D stage, loading the
// export afresh each time; the drawing camera is the shot's (/api/camera3d), the drawings' names and frames the
// export's report.json. While it is open the editor's keyboard shortcuts stay with the pane (Escape closes it).

const button = document.getElementById("view3d");
const pane = document.getElementById("pane3d");
let viewer = null;

async function json(url) {
  const r = await fetch(url, { credentials: "same-origin" });
  const body = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(body.error || `${url} answered ${r.status}`);
  return body;
}

async function open() {
  pane.hidden = false;
  button.classList.add("active");
  pane.textContent = "loading the last export…";
  try {
    const [camera, report] = await Promise.all([json("/api/camera3d"), json("/api/export/files/report.json")]);
    const { mountViewer } = await import("/viewer/panel3d.js"); // three.js loads the first time the pane opens
    const scene = {
      camera,
      first_frame: (report.frames || [0])[0],
      fps: report.fps,
      drawings: (report.examples || []).map((e) => ({ frame: e.frame, name: e.name, image: true })),
      notes: [`the export of ${report.shot}`],
    };
    viewer = await mountViewer(pane, {
      url: `/api/export/files/stylized.glb?t=${Date.now()}`,
      scene,
      drawingUrl: (_i, d) => `/api/examples/${d.frame}/drawing`,
    });
    const frame = Number(document.getElementById("frame").value); // start where the 2D stage is
    if (Number.isFinite(frame)) viewer.setFrame(frame);
    window.drawoverViewer = viewer;
  } catch (err) {
    pane.textContent = `${err.message}. The 3D view shows the last export: press Save & Export first.`;
  }
}

function close() {
  if (viewer) viewer.dispose();
  viewer = null;
  window.drawoverViewer = undefined;
  pane.replaceChildren();
  pane.classList.remove("v3d"); // its display would override [hidden]
  pane.hidden = true;
  button.classList.remove("active");
}

button.addEventListener("click", () => (pane.hidden ? open() : close()));
window.addEventListener("keydown", (ev) => {
  if (pane.hidden || ((ev.ctrlKey || ev.metaKey) && "szy".includes(ev.key.toLowerCase()))) return;
  ev.stopPropagation(); // captured first: the 2D stage's shortcuts do not act behind the pane
  if (ev.key === "Escape") close();
  const onControl = ev.target instanceof HTMLButtonElement || ev.target instanceof HTMLSelectElement;
  if (ev.key === " " && viewer && !onControl) {
    ev.preventDefault();
    if (viewer.playing) viewer.pause();
    else viewer.play();
  }
}, true);
