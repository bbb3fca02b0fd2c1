"""The editor never makes the animator wait blind: ``python benchmarks/bench_editor.py [--repeats N] [--no-browser]``.

Also the section ``6. editor`` of ``python -m benchmarks --only editor``. Builds the demo creature's shot at
640x480 in a temporary folder with its drawings' dense pairs dropped (so, as for anchors placed by hand, the
correspondence stage traces the lines between the anchors), opens it in the editor and times, against the
targets of issue 13:

* **click -> anchor shown** (Chromium, the real page): from the ``pointerdown`` of an anchor click on the
  picture to the first animation frame with its dot in the overlay. Target <= 50 ms. Beside it the click
  -> the line point snapped by the server (the dot moves there).
* **anchor placed -> traced preview** (HTTP, FastAPI TestClient: the browser's request handling without the
  network): ``POST /api/examples/30/anchors`` on a new line point, then ``GET preview.png`` (every curve
  between anchors traced as the pipeline does, the frame bent and drawn at 640x480). Target: median <= 300 ms.
* **anchor drag -> quick preview** and **pose drag -> frame.png** (earlier targets 150 and 60 ms).
* **first stylized frame after export**: ``POST /api/export``, wait until it is done, then the first
  ``GET frame.png?mode=stylized``. Target <= 1 s.
* **playback on cached frames** (Chromium): the interval between frames shown while playing the shot a
  second time. Target: the shot's frame interval (1 / fps). Noted beside it: how many frames the first
  press of "Play stylized range" showed, of the range's.

Every timed request does real work (a new anchor, a new pose). Wall-clock times on a shared machine: the
load average is printed. Not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np

try:
    from benchmarks._util import Row, timed_row
except ImportError:  # run as a script from benchmarks/
    from _util import Row, timed_row  # type: ignore[no-redef]

SECTION = "6. editor"
F = 30  # the demo's first drawing frame
CHROMIUM = Path("/usr/bin/chromium")
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]  # fmt: skip


def _demo(folder: Path) -> Path:
    """The demo shot at 640x480, its dense pairs dropped (the anchors are traced)."""
    from drawover.demo.creature import build_creature
    from drawover.demo.dance import dance_animation
    from drawover.demo.run import make_demo_shot
    from drawover.io.gltf_read import load_gltf
    from drawover.io.gltf_write import write_glb

    creature = build_creature()
    creature = dataclasses.replace(creature, animations=(dance_animation(creature.skeleton),))
    write_glb(creature, folder / "creature.glb")
    shot = make_demo_shot(load_gltf(folder / "creature.glb"), folder / "creature.glb", folder, (640, 480))
    data = json.loads(shot.read_text())
    for e in data["examples"]:
        e.pop("pairs", None)
    shot.write_text(json.dumps(data))
    return shot


def _client(session):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient

    from drawover.editor.server import create_app

    return TestClient(create_app(session))


def _free_line_points(session, n: int) -> np.ndarray:
    """``n`` visible line points at F, spread out and at least 12 px from both ends of every anchor."""
    pts = np.asarray(session._example_frame(F).chains.xy)
    view = session.anchors_view(F, curves=False)["anchors"]
    taken = np.array([a["xy"] for a in view] + [a["mesh_at"] for a in view])
    pts = pts[np.min(np.linalg.norm(pts[:, None] - taken[None], axis=2), axis=1) > 12]
    return pts[np.linspace(0, len(pts) - 1, n).astype(int)]


def http_timings(folder: Path, repeats: int) -> dict[str, list[float]]:
    """Server round trips (ms lists): placing an anchor, dragging one, posing, the first stylized frame after export."""
    from drawover.editor.session import Session

    session = Session(_demo(folder))
    client = _client(session)

    def get(url: str) -> bytes:
        r = client.get(url)
        assert r.status_code == 200, r.text
        return r.content

    get(f"/api/examples/{F}/preview.png")  # warm: kernels, the lines at F, the drawing's ink
    get(f"/api/frame.png?frame={F}&scale=0.5")
    client.post(f"/api/examples/{F}/pose", json={"op": "rotate", "joint": "neck", "angles": {"view": 0.01}})
    out: dict[str, list[float]] = {"placed": [], "drag": [], "pose": [], "export_first": [], "export_next": []}
    for p in _free_line_points(session, 2 * repeats):
        if len(out["placed"]) == repeats:
            break
        t0 = time.perf_counter()
        r = client.post(f"/api/examples/{F}/anchors", json={"mesh_xy": p.tolist(), "xy": p.tolist()})
        if r.status_code != 200:
            continue
        ok = client.get(f"/api/examples/{F}/preview.png?v={session.version}").status_code == 200
        if ok:  # (a line point whose stored edge point is hidden is refused by the stage: not timed)
            out["placed"].append(1000 * (time.perf_counter() - t0))
        client.delete(f"/api/examples/{F}/anchors/{r.json()['index']}")
    rng = np.random.default_rng(0)
    for k in range(repeats):
        i = k % len(session.doc["examples"][0]["anchors"])
        x, y = session.doc["examples"][0]["anchors"][i]["xy"]
        new = [float(np.clip(x + rng.uniform(-12, 12), 1, 639)), float(np.clip(y + rng.uniform(-12, 12), 1, 479))]
        t0 = time.perf_counter()
        client.patch(f"/api/examples/{F}/anchors/{i}", json={"xy": new, "gesture": f"bench-{k}"})
        get(f"/api/examples/{F}/preview.png?quick=1&v={session.version}")
        out["drag"].append(1000 * (time.perf_counter() - t0))
    for k in range(repeats):  # after the drags: a new pose makes the lines at F anew (the next drag retraces all)
        t0 = time.perf_counter()
        turn = {"op": "rotate", "joint": "upper_arm_L", "angles": {"view": 0.02 * (k + 1)}, "gesture": "bench-pose"}
        client.post(f"/api/examples/{F}/pose", json=turn)
        get(f"/api/frame.png?frame={F}&scale=0.5&v={session.version}")
        out["pose"].append(1000 * (time.perf_counter() - t0))
    r = client.post("/api/export")
    assert r.status_code == 200, r.text
    session.export.wait(900)
    t0 = time.perf_counter()
    get(f"/api/frame.png?frame={F}&mode=stylized")
    out["export_first"].append(1000 * (time.perf_counter() - t0))
    t0 = time.perf_counter()
    get(f"/api/frame.png?frame={F + 1}&mode=stylized")
    out["export_next"].append(1000 * (time.perf_counter() - t0))
    session.close()
    return out


_CLICK_PROBE = """() => {
  window.__marks = [];
  window.addEventListener('pointerdown', () => {
    const t0 = performance.now();
    const dots = () => document.querySelectorAll('#overlay .provisional, #overlay .pending').length;
    const n0 = dots();
    const rec = { shown: null, snapped: null, pending0: !!document.querySelector('#overlay .pending') };
    window.__marks.push(rec);
    const poll = () => {
      if (rec.shown === null && dots() > n0) rec.shown = performance.now() - t0;
      if (rec.snapped === null && document.querySelector('#overlay .pending')) rec.snapped = performance.now() - t0;
      if ((rec.shown === null || rec.snapped === null) && performance.now() - t0 < 30000) requestAnimationFrame(poll);
    };
    requestAnimationFrame(poll);
  }, true);
}"""

_FRAME_PROBE = """() => {
  window.__shown = [];
  new MutationObserver(() => {
    const src = document.querySelector('#frame-img').src;
    const last = window.__shown[window.__shown.length - 1];
    if (!last || last[1] !== src) window.__shown.push([performance.now(), src]);  // a new picture, not the same again
  }).observe(document.querySelector('#frame-img'), { attributes: true, attributeFilter: ['src'] });
}"""


def _serve(session):
    import uvicorn

    from drawover.editor.server import create_app, free_port

    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(create_app(session), host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=srv.run, daemon=True).start()
    while not srv.started:
        time.sleep(0.05)
    return srv, f"http://127.0.0.1:{port}"


def browser_timings(folder: Path, repeats: int) -> dict[str, object]:
    """In Chromium: click -> dot shown / snapped (ms lists), the playback frame interval, Play stylized range."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout
    from playwright.sync_api import sync_playwright

    from drawover.editor.session import Session

    session = Session(_demo(folder))
    session.preview_png(F)  # warm, as the editor's warm-up does
    srv, base = _serve(session)
    W, H = session.camera.width, session.camera.height
    out: dict[str, object] = {"shown": [], "snapped": []}
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS, headless=True)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(base + "/")
            page.wait_for_selector("body[data-ready='1']", timeout=300_000)
            box = page.locator("#stage").bounding_box()

            def at(xy):
                return box["x"] + xy[0] / W * box["width"], box["y"] + xy[1] / H * box["height"]

            page.keyboard.press("3")  # Anchors mode at the drawing frame
            page.wait_for_function("document.querySelectorAll('#overlay .anchor-mesh').length > 0")
            page.evaluate(_CLICK_PROBE)
            n0 = int(page.locator("#anchor-count").text_content())
            out["lost"] = 0
            count_is = "n => Number(document.querySelector('#anchor-count').textContent) === n"
            for q in _free_line_points(session, repeats):
                page.mouse.click(*at(q))
                page.mouse.click(*at(q + 2.0))  # the ink end, right away: queued behind the first
                try:
                    page.wait_for_function(count_is, arg=n0 + 1, timeout=20_000)
                except PlaywrightTimeout:  # the two clicks did not make an anchor
                    out["lost"] += 1
                    page.keyboard.press("Escape")
                    continue
                page.keyboard.press("Delete")  # the new anchor is selected
                page.wait_for_function(count_is, arg=n0, timeout=60_000)
            marks = page.evaluate("window.__marks")
            mesh = [m for m in marks if not m["pending0"]]  # the first click of each pair
            out["shown"] = [m["shown"] for m in marks if m["shown"] is not None]
            out["snapped"] = [m["snapped"] for m in mesh if m["snapped"] is not None]
            out.update(_playback(page, session))
            browser.close()
    finally:
        srv.should_exit = True
        session.close()
    return out


def _playback(page, session) -> dict[str, object]:
    """Play the shot twice (the second time on cached frames), then press Play stylized range once."""
    fps = session.clip.fps
    n = len(session.shot.frame_indices)
    page.keyboard.press("1")
    page.keyboard.press("Home")
    page.evaluate(_FRAME_PROBE)
    page.keyboard.press("Space")
    page.wait_for_timeout(1000 * n / fps + 1500)  # the first pass (frames made and cached)
    page.evaluate("window.__shown = []")
    page.wait_for_timeout(2500)
    page.keyboard.press("Space")
    t = np.array([s[0] for s in page.evaluate("window.__shown")])
    page.wait_for_function("document.querySelector('#play').textContent.includes('Play')")
    ex = session.doc["examples"][0]
    page.keyboard.press("4")  # Preview mode at the drawing frame
    page.evaluate("window.__shown = []")
    page.click("#play-range")
    page.wait_for_function("document.querySelector('#play').textContent.includes('Pause')", timeout=10_000)
    page.wait_for_function("document.querySelector('#play').textContent.includes('Play')", timeout=300_000)
    shown = {s[1] for s in page.evaluate("window.__shown") if "mode=stylized" in s[1]}
    return {"interval": list(np.diff(t)) if len(t) > 1 else [], "fps": fps,
            "range_shown": len(shown), "range_len": ex["before"] + ex["after"] + 1}  # fmt: skip


def _row(name: str, ms: list, target_ms: float | None = None, target: str = "", **kw) -> Row:
    """A timed row, with its target met or not; a row saying why when nothing was measured."""
    if not len(ms):
        return Row(SECTION, name, status="failed: nothing measured", target=target, **kw)
    if target_ms is not None:
        kw["met"] = bool(np.median(ms) <= target_ms)
        target = target or f"<= {target_ms:g} ms"
    return timed_row(SECTION, name, ms, target=target, **kw)


def run(quick: bool = False, repeats: int | None = None, browser: bool = True) -> list[Row]:
    """The section's rows (``python -m benchmarks --only editor``)."""
    reps = repeats or (3 if quick else 12)
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="bench_editor_") as tmp:
        if browser and CHROMIUM.exists():
            b = browser_timings(Path(tmp) / "browser", reps)
            frame_ms = 1000 / b["fps"]
            played = f"first press of Play stylized range: {b['range_shown']} of its {b['range_len']} frames shown"
            rows += [
                _row("click -> anchor shown (Chromium)", b["shown"], 50),
                _row("  click -> line point snapped by the server", b["snapped"],
                     notes=f"{b['lost']} of {reps} anchors lost (two quick clicks that made none)"),
                _row("playback on cached frames: interval between frames", b["interval"], frame_ms * 1.05,
                     target=f"<= {frame_ms * 1.05:.1f} ms ({b['fps']:g} fps, within 5 %)",
                     notes=played),
            ]  # fmt: skip
        else:
            rows.append(Row(SECTION, "click -> anchor shown (Chromium)", status="skipped: no Chromium"))
        (Path(tmp) / "http").mkdir()
        h = http_timings(Path(tmp) / "http", reps)
    rows += [
        _row("anchor placed -> traced preview (640x480)", h["placed"], 300),
        _row("anchor drag -> quick preview (640x480)", h["drag"], 150),
        _row("pose drag -> frame.png (320x240)", h["pose"], 60),
        _row("first stylized frame after export", h["export_first"], 1000,
             notes=f"the next: {h['export_next'][0]:.0f} ms"),
    ]
    return rows


def main() -> list[Row]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=12)
    ap.add_argument("--no-browser", action="store_true", help="only the HTTP timings")
    args = ap.parse_args()
    rows = run(repeats=args.repeats, browser=not args.no_browser)
    print(f"demo creature, 640x480, anchors traced, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    for r in rows:
        if r.status != "ok":
            print(f"{r.name:<52} {r.status}")
            continue
        line = f"{r.name:<52} median {r.value:7.1f} ms   min {r.value_spread[0]:7.1f}   max {r.value_spread[1]:7.1f}"
        line += f"   (n={r.n})" + (f"   target {r.target}: {'met' if r.met else 'MISSED'}" if r.target else "")
        print(line + (f"   {r.notes}" if r.notes else ""))
    return rows


if __name__ == "__main__":
    main()
