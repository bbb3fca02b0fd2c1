"""``drawover view`` on the demo's own result (issue 16: "loads the demo's result"): ``drawover demo`` end to end at
320x240, then the page in Debian's Chromium. At the first drawing's frame the canvas draws the creature where
drawover's skinning of the same file puts it (through the drawing camera), and turning that drawing's morph target
off changes the picture where the drawing changed the creature, and on again gives the first picture back.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from drawover.cli import main
from drawover.demo.run import EXAMPLES
from drawover.io.gltf_read import load_gltf
from drawover.rig.skinning import pose_clip
from drawover.shot import open_shot, resolve_camera
from drawover.viewer.scene import open_result
from drawover.viewer.server import create_app
from tests.viewer.conftest import serving

BACKGROUND = np.array([228, 221, 207])  # scene3d.js BACKGROUND, 0xe4ddcf


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    assert main(["demo", "--out", str(out), "--size", "320x240", "--no-progress"]) == 0
    return out


def _canvas(pg) -> np.ndarray:
    pg.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
    png = pg.locator("canvas.v3d-canvas").screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)


def test_the_demos_result_draws_the_creature_and_its_drawing_toggles(browser, demo):
    glb = demo / "stylized.glb"
    frame = EXAMPLES[0]["frame"]
    target = f"drawover_f{frame:04d}"
    with serving(create_app(open_result(glb))) as url:
        pg = browser.new_page(viewport={"width": 900, "height": 600})
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(url + "/")
        pg.wait_for_function("window.drawoverViewer && window.drawoverViewer.framesDrawn > 1", timeout=60000)
        pg.evaluate(f"""() => {{ const v = window.drawoverViewer; v.pause(); v.setClip('stylized'); v.showGrid(false);
            v.showFrustum(false); v.setFrame({frame}); v.setThrough(true); }}""")
        pg.locator("input.v3d-drawings").uncheck()
        rect = pg.evaluate("() => window.drawoverViewer.throughRect()")
        on = _canvas(pg)
        box = pg.locator(f"input[data-target='{target}']")
        box.uncheck()
        off = _canvas(pg)
        box.check()
        back = _canvas(pg)
        pg.close()
    assert errors == []
    # drawover's creature at that frame, through the shot's camera, in canvas pixels
    shot, character, clip = open_shot(demo / "shot.json", check_drawings=False)
    cam = resolve_camera(shot, character, clip)
    c = load_gltf(glb)
    drawn = np.abs(on - BACKGROUND).max(axis=2) > 6
    near = drawn.copy()  # or next to a drawn pixel: the silhouette's own vertices
    near[1:] |= drawn[:-1]
    near[:-1] |= drawn[1:]
    near[:, 1:] |= near[:, :-1].copy()
    near[:, :-1] |= near[:, 1:].copy()

    def on_drawn(f: int) -> float:
        V = pose_clip(c, c.clip("stylized", 24), [f - shot.frames[0]])[0]
        xy = cam.project(V)[0] * (rect["width"] / cam.width) + [rect["x"], rect["y"]]
        ij = np.clip(np.round(xy).astype(int), 0, [on.shape[1] - 1, on.shape[0] - 1])
        return float(near[ij[:, 1], ij[:, 0]].mean())

    here, later = on_drawn(frame), on_drawn(frame + 25)
    print(f"vertices on drawn pixels: {here:.3f} at frame {frame}, {later:.3f} at frame {frame + 25}")
    assert here > 0.99  # the creature is drawn where drawover puts it
    assert later < here - 0.02  # negative control: not where it is 25 frames later
    assert (np.abs(off - on).max(axis=2) > 30).sum() > 200  # the drawing's change shows, and goes
    assert np.abs(back - on).max() <= 2  # negative control: on again is the first picture
