"""Fixtures of the viewer tests: a stylized CesiumMan (one drawing at frame 20, anchors drawn 12 px right and 8 px
up of where the clip shows them) built once; the viewer served in a thread; a headless Chromium with WebGL."""

from __future__ import annotations

import contextlib
import json
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

CAM = {"eye": [0.6, 0.9, 3.2], "target": [0.0, 0.75, 0.0], "up": [0, 1, 0], "yfov_deg": 40, "width": 320, "height": 240}
DRAWING_FRAME = 20
SHIFT_PX = (12.0, -8.0)
INK_LINE = (60, 40, 120, 200)  # the drawing's one stroke, (x0, y0, x1, y1) in its pixels

# Debian's Chromium draws WebGL headless only on its software GPU (SwiftShader through ANGLE)
CHROMIUM = Path("/usr/bin/chromium")
FLAGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]  # fmt: skip


@pytest.fixture(scope="session")
def stylized(tmp_path_factory) -> Path:
    """``stylized.glb`` and ``report.json`` of a CesiumMan shot (``shot.json`` beside the output folder)."""
    from tests.conftest import ASSETS

    if not ASSETS.is_dir():
        pytest.skip(f"{ASSETS} is absent: the real glTF assets live beside the repository in CI")
    from PIL import Image, ImageDraw

    from drawover.io.load import load_character
    from drawover.rig.skinning import pose_clip
    from drawover.stylize.run import run_shot
    from drawover.view.camera import look_at_camera

    folder = tmp_path_factory.mktemp("cesium")
    src = ASSETS / "CesiumMan" / "CesiumMan.glb"
    character = load_character(src)
    cam = look_at_camera(CAM["eye"], CAM["target"], CAM["up"], CAM["yfov_deg"], CAM["width"], CAM["height"])
    V = pose_clip(character, character.clip(0, 24), [DRAWING_FRAME])[0]
    verts = np.arange(0, character.mesh.n_vertices, 97)[:30]
    xy = cam.project(V[verts])[0] + np.asarray(SHIFT_PX)
    Image.new("RGB", (CAM["width"], CAM["height"]), "white").save(folder / "d20.png")
    anchors = [{"vertex": int(v), "xy": [float(a), float(b)]} for v, (a, b) in zip(verts, xy, strict=True)]
    shot = {"format": "drawover.shot/1", "character": {"path": str(src), "clip": 0}, "fps": 24, "frames": [10, 36],
            "camera": CAM, "examples": [{"frame": DRAWING_FRAME, "drawing": "d20.png", "before": 8, "after": 10,
                                         "anchors": anchors}]}  # fmt: skip
    (folder / "shot.json").write_text(json.dumps(shot))
    glb = run_shot(folder / "shot.json", folder / "out", render=False, progress=False).glb
    # the viewer shows the drawing as it is now: a stroke it can be found by (stylize used the blank one)
    ink = Image.new("RGB", (CAM["width"], CAM["height"]), "white")
    ImageDraw.Draw(ink).line([INK_LINE[:2], INK_LINE[2:]], fill="black", width=4)
    ink.save(folder / "d20.png")
    return glb


@pytest.fixture
def result_copy(stylized, tmp_path) -> Path:
    """A fresh copy of the shot folder (shot, drawing, out/); returns its ``out/stylized.glb``.

    Its report names the shot as ``drawover stylize shot.json --out out`` run in that folder does: ``shot.json``."""
    folder = tmp_path / "shot"
    shutil.copytree(stylized.parent.parent, folder)
    report = folder / "out" / "report.json"
    report.write_text(json.dumps({**json.loads(report.read_text()), "shot": "shot.json"}))
    return folder / "out" / "stylized.glb"


@contextlib.contextmanager
def serving(app):
    """``app`` on a free port of 127.0.0.1 in a thread; yields its address."""
    import uvicorn

    from drawover.viewer.server import listen

    sock = listen("127.0.0.1", 0)
    srv = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
    th = threading.Thread(target=srv.run, kwargs={"sockets": [sock]}, daemon=True)
    th.start()
    deadline = time.time() + 30
    while not srv.started and time.time() < deadline:
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        srv.should_exit = True
        th.join(10)
        sock.close()


@pytest.fixture(scope="module")
def browser():
    """A headless Chromium (Debian's) that draws WebGL."""
    from playwright.sync_api import sync_playwright

    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is absent (apt-get install chromium)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS, headless=True)
        yield b
        b.close()
