"""The viewer page in a real browser (Debian's Chromium, WebGL on SwiftShader): what it draws is checked against
drawover's own skinning of the same file, projected by the shot's camera."""

from __future__ import annotations

import dataclasses
import io
import json
import shutil
import struct

import numpy as np
import pytest
from PIL import Image

from drawover.io.gltf_read import load_gltf
from drawover.rig.skinning import pose_clip
from drawover.view.camera import look_at_camera
from drawover.viewer.scene import open_result
from drawover.viewer.server import create_app
from tests.viewer.conftest import CAM, DRAWING_FRAME, INK_LINE, serving

BACKGROUND = np.array([228, 221, 207])  # scene3d.js BACKGROUND, 0xe4ddcf
TARGET = "drawover_f0020"
FIRST = 10  # the shot's first frame: key 0 of the stylized clip


@pytest.fixture(scope="module")
def page(browser, stylized):
    with serving(create_app(open_result(stylized))) as url:
        pg = browser.new_page(viewport={"width": 900, "height": 600})
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(url + "/")
        pg.wait_for_function("window.drawoverViewer && window.drawoverViewer.framesDrawn > 1", timeout=30000)
        pg.errors = errors
        yield pg
        pg.close()


@pytest.fixture
def fresh(page):
    """The page as a test starts it: stylized clip, frame 20, every target on, grid and drawing off, orbiting."""
    page.evaluate("""() => { const v = window.drawoverViewer; v.pause(); v.setClip('stylized'); v.showGrid(false);
        v.showFrustum(true); v.resetView(); for (const t of v.targets) v.setTarget(t, true); v.setFrame(20); }""")
    for box in page.locator("input[data-target]").all():
        box.check()
    page.locator("input.v3d-drawings").uncheck()
    yield page
    assert page.errors == []


def _canvas(pg, save=None) -> np.ndarray:
    """The canvas as an ``(H, W, 3)`` uint8 image, after two more frames were drawn."""
    pg.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
    png = pg.locator("canvas.v3d-canvas").screenshot()
    if save is not None:
        save.write_bytes(png)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)


def _drawn(img: np.ndarray, rect: dict | None = None) -> np.ndarray:
    """Pixels that are not the background (inside ``rect``, the drawing camera's image, when given)."""
    mask = np.abs(img - BACKGROUND).max(axis=2) > 6
    if rect is not None:
        keep = np.zeros_like(mask)
        x0, y0 = int(np.ceil(rect["x"])), int(np.ceil(rect["y"]))
        keep[y0 + 1 : int(rect["y"] + rect["height"]) - 1, x0 + 1 : int(rect["x"] + rect["width"]) - 1] = True
        mask &= keep
    return mask


def _box(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], dtype=float)


def _projected(glb, frame: int, rect: dict, target_off: bool = False) -> np.ndarray:
    """drawover's vertices of the stylized clip at shot ``frame`` in canvas pixels (CSS px, through the shot camera)."""
    character = load_gltf(glb)
    clip = character.clip("stylized", 24)
    if target_off:
        w = clip.morph_weights.copy()
        w[:, list(character.mesh.morph_names).index(TARGET)] = 0.0
        clip = dataclasses.replace(clip, morph_weights=w)
    V = pose_clip(character, clip, [frame - FIRST])[0]
    cam = look_at_camera(CAM["eye"], CAM["target"], CAM["up"], CAM["yfov_deg"], CAM["width"], CAM["height"])
    xy = cam.project(V)[0]
    s = rect["width"] / CAM["width"]
    return np.stack([rect["x"] + s * xy[:, 0], rect["y"] + s * xy[:, 1]], axis=1)


def _through(pg) -> dict:
    pg.evaluate("() => window.drawoverViewer.setThrough(true)")
    return pg.evaluate("() => window.drawoverViewer.throughRect()")


def test_the_clip_menu_lists_the_files_clips_and_starts_on_stylized(fresh, stylized):
    data = stylized.read_bytes()
    doc = json.loads(data[20 : 20 + struct.unpack_from("<I", data, 12)[0]])
    # three.js names an unnamed glTF animation animation_<index>
    want = [a.get("name") or f"animation_{i}" for i, a in enumerate(doc["animations"])]
    assert fresh.locator("select.v3d-clip option").all_inner_texts() == want and "stylized" in want
    assert fresh.locator("select.v3d-clip").input_value() == "stylized"
    fresh.locator("select.v3d-clip").select_option(want[0])
    assert fresh.evaluate("window.drawoverViewer.clip") == want[0]


def test_the_canvas_draws_the_character_where_drawover_puts_it(fresh, stylized, out_dir):
    rect = _through(fresh)
    img = _canvas(fresh, out_dir / "through_f0020.png")
    xy = _projected(stylized, DRAWING_FRAME, rect)
    drawn = _drawn(img, rect)
    box = _box(drawn)
    assert np.abs(box - [*xy.min(axis=0), *xy.max(axis=0)]).max() <= 2.5, (box, xy.min(axis=0), xy.max(axis=0))
    # nearly every vertex falls on a drawn pixel (or next to one: the silhouette's own vertices)
    near = drawn.copy()
    near[1:] |= drawn[:-1]
    near[:-1] |= drawn[1:]
    near[:, 1:] |= near[:, :-1].copy()
    near[:, :-1] |= near[:, 1:].copy()
    ij = np.clip(np.round(xy).astype(int), 0, [img.shape[1] - 1, img.shape[0] - 1])
    assert near[ij[:, 1], ij[:, 0]].mean() > 0.99
    # negative control: drawover's character ten frames later is not what the page drew
    later = _projected(stylized, DRAWING_FRAME + 10, rect)
    assert np.abs(box - [*later.min(axis=0), *later.max(axis=0)]).max() > 5


def test_toggling_the_drawing_forces_its_weight_to_zero_and_back(fresh, stylized, out_dir):
    rect = _through(fresh)
    character = load_gltf(stylized)
    column = list(character.mesh.morph_names).index(TARGET)
    weight = character.clip("stylized", 24).morph_weights[DRAWING_FRAME - FIRST, column]
    assert weight > 0.99 and float(fresh.locator(".v3d-weight").inner_text()) == pytest.approx(weight, abs=0.005)
    on = _canvas(fresh, out_dir / "target_on.png")
    box = fresh.locator(f"input[data-target='{TARGET}']")
    box.uncheck()
    off = _canvas(fresh, out_dir / "target_off.png")
    assert fresh.locator(".v3d-weight").inner_text() == "0.00"
    assert (np.abs(off - on).max(axis=2) > 30).sum() > 200  # the edit's change shows
    # what is drawn now is drawover's character with that target's weight at 0, not with it at 1
    want_off = _projected(stylized, DRAWING_FRAME, rect, target_off=True)
    want_on = _projected(stylized, DRAWING_FRAME, rect)
    b_off = _box(_drawn(off, rect))
    assert np.abs(b_off - [*want_off.min(axis=0), *want_off.max(axis=0)]).max() <= 2.5
    assert np.abs(b_off - [*want_on.min(axis=0), *want_on.max(axis=0)]).max() > 5
    box.check()
    back = _canvas(fresh)
    assert np.abs(back - on).max() <= 2  # negative control: on again is the first image
    # and outside the drawing's range (frame 10; it eases in from 12) the toggle changes nothing
    fresh.evaluate("() => window.drawoverViewer.setFrame(10)")
    before = _canvas(fresh)
    box.uncheck()
    assert np.abs(_canvas(fresh) - before).max() <= 2


def _orange(img: np.ndarray) -> int:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > 200) & (g > 60) & (g < 170) & (b < 90)).sum())


def test_the_drawing_camera_shows_as_a_frustum_from_the_side(fresh, out_dir):
    shown = _canvas(fresh, out_dir / "side_view.png")
    assert _orange(shown) > 300
    fresh.locator("input.v3d-frustum").uncheck()
    assert _orange(_canvas(fresh)) == 0  # negative control: the orange lines are the frustum's
    fresh.locator("input.v3d-frustum").check()


def test_play_pause_and_the_slider(fresh):
    fresh.locator("button.v3d-play").click()
    fresh.wait_for_function("window.drawoverViewer.frame !== 20", timeout=5000)
    fresh.locator("button.v3d-play").click()
    assert fresh.evaluate("window.drawoverViewer.playing") is False
    slider = fresh.locator("input.v3d-frame")
    slider.focus()
    slider.press("Home")
    for _ in range(5):
        slider.press("ArrowRight")  # key 5 of the stylized clip is shot frame 15
    assert fresh.evaluate("window.drawoverViewer.frame") == 15
    assert fresh.locator(".v3d-label").inner_text() == "frame 15"
    fresh.locator("button.v3d-go").click()
    assert fresh.locator(".v3d-label").inner_text() == "frame 20 (drawing)"


def _dark(img: np.ndarray) -> np.ndarray:
    return img.max(axis=2) < 60  # the drawing's black ink (nothing else drawn is that dark)


def test_the_drawing_shows_in_the_camera_at_its_frame_where_it_was_drawn(fresh, out_dir):
    drawing = fresh.locator("input.v3d-drawings")
    without = _canvas(fresh)
    drawing.check()
    side = _canvas(fresh, out_dir / "side_with_drawing.png")
    assert ((without - side).min(axis=2) > 40).sum() > 100  # seen from the side, inside the frustum: darker
    fresh.evaluate("() => window.drawoverViewer.setFrame(21)")
    assert fresh.evaluate("window.drawoverViewer.drawingsShown") is False  # only at the drawing's frame
    fresh.evaluate("() => window.drawoverViewer.setFrame(20)")
    rect = _through(fresh)
    ink = _dark(_canvas(fresh, out_dir / "through_with_drawing.png"))
    # through the camera the stroke lies where it was drawn in the drawing's pixels
    ys, xs = np.nonzero(ink)
    s = rect["width"] / CAM["width"]
    p = np.stack([(xs + 0.5 - rect["x"]) / s, (ys + 0.5 - rect["y"]) / s], axis=1)  # drawing pixels
    a, b = np.array(INK_LINE[:2], float), np.array(INK_LINE[2:], float)
    t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
    dist = np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)
    assert len(dist) > 200 and np.quantile(dist, 0.99) <= 3.0 and t.min() < 0.05 and t.max() > 0.95
    drawing.uncheck()
    assert _dark(_canvas(fresh)).sum() == 0  # negative control: the dark pixels were the drawing's


def _renamed_clips(glb, out, names):
    """A copy of ``glb`` whose animations are named ``names`` (the GLB's JSON chunk rewritten, the rest as is)."""
    data = glb.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20 : 20 + n])
    for a, name in zip(doc["animations"], names, strict=True):
        a["name"] = name
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    rest = data[20 + n :]
    out.write_bytes(b"glTF" + struct.pack("<II", 2, 20 + len(text) + len(rest)) + struct.pack("<I", len(text))
                    + b"JSON" + text + rest)  # fmt: skip
    return out


def test_a_file_stylized_twice_opens_on_its_newest_stylized_clip(browser, result_copy):
    # re-stylizing a stylized file adds 'stylized_2' after 'stylized' (io/gltf_export.py _unique_name); the report
    # beside it is about the newest
    folder = result_copy.parent / "again"
    folder.mkdir()
    shutil.copy(result_copy.with_name("report.json"), folder / "report.json")
    glb = _renamed_clips(result_copy, folder / "stylized.glb", ["stylized", "stylized_2"])
    with serving(create_app(open_result(glb))) as url:
        pg = browser.new_page(viewport={"width": 900, "height": 600})
        pg.goto(url + "/")
        pg.wait_for_function("window.drawoverViewer && window.drawoverViewer.framesDrawn > 1", timeout=30000)
        assert pg.locator("select.v3d-clip").input_value() == "stylized_2"
        assert pg.evaluate("window.drawoverViewer.firstFrame") == FIRST  # its key 0 is the shot's first frame
        pg.locator("select.v3d-clip").select_option("stylized")
        assert pg.evaluate("window.drawoverViewer.firstFrame") == 0  # the older one counts from its first key
        pg.locator("button.v3d-go").click()  # the drawing's button goes to the newest stylized clip
        assert pg.evaluate("[window.drawoverViewer.clip, window.drawoverViewer.frame]") == ["stylized_2", 20]
        pg.close()


@pytest.mark.parametrize("ortho", [False, True])
def test_the_drawing_camera_projects_as_drawovers_camera(page, ortho):
    """scene3d.js builds the three.js camera from drawover's intrinsics: a point lands on the pixel drawover's
    Camera.project gives, an off-centre principal point and an orthographic camera included."""
    from drawover.geometry.transforms import look_at
    from drawover.view.camera import Camera
    from drawover.viewer.scene import camera_json

    T = look_at([0.7, 1.1, 2.9], [0.1, 0.8, 0.0], [0, 1, 0])
    fx = 160.0 if ortho else 410.0  # pixels per world unit / focal length
    cam = Camera(T, 320, 240, fx, fx * 1.1, 141.0, 131.0, ortho, 0.05, 1e5)
    rng = np.random.default_rng(3)
    pts = rng.uniform([-0.5, 0.2, -0.5], [0.6, 1.6, 0.5], (40, 3))
    want, _ = cam.project(pts)
    got = np.array(page.evaluate(
        """async ([c, pts]) => {
            const THREE = await import('three');
            const { drawingCamera } = await import('/static/scene3d.js');
            const cam = drawingCamera(c, 10);
            return pts.map(([x, y, z]) => {
                const p = new THREE.Vector3(x, y, z).applyMatrix4(cam.matrixWorldInverse)
                    .applyMatrix4(cam.projectionMatrix);
                return [(p.x + 1) / 2 * c.width, (1 - p.y) / 2 * c.height];
            });
        }""", [camera_json(cam), pts.tolist()]))  # fmt: skip
    np.testing.assert_allclose(got, want, atol=1e-3)
    # negative control: a camera with the principal point in the middle (what a plain fov would give) is off
    centred = Camera(T, 320, 240, fx, fx * 1.1, 160.0, 120.0, ortho, 0.05, 1e5)
    assert np.abs(got - centred.project(pts)[0]).max() > 10
