"""Drawing in the editor, the onion skin, zoom and pan, the layout at 1280x720 and the pose alternatives'
thumbnails, in a real headless Chromium, each as an animator's steps.

The truths are the server's: the drawing the pen saved, read back by :func:`drawover.io.drawing.load_drawing`
as the pipeline reads it; the image coordinates the server received; the shot's state. Screenshots go to each
test's ``out`` folder; with ``DRAWOVER_DOC_IMAGES=docs/images`` the drawing one is also written there for the
user guide (docs/editor.md).
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.editor.conftest import CHROMIUM
from tests.editor.test_browser import server  # noqa: F401 - the server fixture

pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason="Chromium is not installed (apt-get install chromium)")


class Editor:
    """One page of the editor and the steps an animator takes in it."""

    def __init__(self, chromium, server, size=(1280, 800)):  # noqa: F811 - the fixture's value
        self.session, self.base = server
        self.W, self.H = self.session.camera.width, self.session.camera.height
        self.context = chromium.new_context(viewport={"width": size[0], "height": size[1]})
        self.page = self.context.new_page()
        self.errors: list[str] = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(self.base + "/")
        self.page.wait_for_selector("body[data-ready='1']", timeout=60_000)

    def go_to(self, frame: int) -> None:
        self.page.fill("#frame", str(frame))
        self.page.press("#frame", "Enter")
        self.page.wait_for_function("f => document.querySelector('#add-frame').textContent === String(f)", arg=frame)
        self.page.locator("#stage").focus()

    def key(self, key: str) -> None:
        self.page.keyboard.press(key)

    def status_has(self, text: str, timeout: float = 30_000) -> None:
        self.page.wait_for_function("t => document.querySelector('#status').textContent.includes(t)", arg=text,
                                    timeout=timeout)  # fmt: skip

    def box(self) -> dict:
        return self.page.locator("#stage").bounding_box()

    def to_page(self, xy) -> tuple[float, float]:
        b = self.box()
        return b["x"] + xy[0] / self.W * b["width"], b["y"] + xy[1] / self.H * b["height"]

    def draw_mode(self) -> None:
        self.key("5")
        self.page.wait_for_selector("#pen-layer:not([hidden])")
        self.page.wait_for_timeout(200)  # the layer loads the frame's drawing

    def stroke(self, points) -> None:
        """One mouse stroke through image points ``points``; waits until the server has it."""
        n = self.answered()
        self.page.mouse.move(*self.to_page(points[0]))
        self.page.mouse.down()
        for a, b in zip(points[:-1], points[1:], strict=True):
            for t in np.linspace(0, 1, 8)[1:]:
                self.page.mouse.move(*self.to_page(np.add(a, t * np.subtract(b, a))))
        self.page.mouse.up()
        self.wait_answered(n + 1)

    def answered(self) -> int:
        return int(self.page.evaluate("() => Number(document.querySelector('#pen-layer').dataset.answered || 0)"))

    def wait_answered(self, n: int) -> None:
        self.page.wait_for_function("n => Number(document.querySelector('#pen-layer').dataset.answered || 0) >= n",
                                    arg=n, timeout=30_000)  # fmt: skip

    def drawing(self, frame: int):
        """The drawing of ``frame`` as the pipeline reads it."""
        from drawover.io.drawing import load_drawing

        return load_drawing(self.session.drawing_file(frame), (self.W, self.H), allow_empty=True)

    def close(self) -> None:
        assert not self.errors, self.errors
        self.context.close()


@pytest.fixture
def editor(chromium, server):  # noqa: F811
    e = Editor(chromium, server)
    yield e
    e.close()


def _segment_distance(xy: np.ndarray, a, b) -> np.ndarray:
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = np.clip(((xy - a) @ (b - a)) / max((b - a) @ (b - a), 1e-12), 0, 1)
    return np.linalg.norm(xy - (a + t[:, None] * (b - a)), axis=1)


def _mask_xy(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return np.stack([cols + 0.5, rows + 0.5], axis=1)


def _thickness(mask: np.ndarray, x: int) -> int:
    """How many rows of column ``x`` are ink (a horizontal stroke's width there)."""
    return int(mask[:, x].sum())


def test_a_pen_stroke_is_saved_as_ink_where_it_was_drawn(editor):
    """Frame 50 has no drawing: in Draw mode a mouse stroke adds a drawing frame there whose PNG (transparent, the
    shot's size) the pipeline reads as ink along the stroke, at the same image pixels, of even width."""
    editor.go_to(50)
    editor.draw_mode()
    a, b = (60.0, 80.0), (250.0, 150.0)
    editor.stroke([a, b])
    editor.status_has("Stroke added to the drawing of frame 50")
    assert any(e["frame"] == 50 for e in editor.session.doc["examples"])
    with Image.open(editor.session.drawing_file(50)) as im:
        assert im.size == (editor.W, editor.H) and im.mode == "RGBA"
        alpha = np.asarray(im)[..., 3]
    assert alpha[0, 0] == 0 and alpha[-1, -1] == 0  # transparent around the stroke
    d = editor.drawing(50)
    ink = _mask_xy(d.mask)
    assert len(ink) > 100
    assert _segment_distance(ink, a, b).max() < 3.5  # every ink pixel lies on the stroke (3 px wide) ...
    for t in np.linspace(0, 1, 25):  # ... and the stroke is ink from end to end
        p = np.add(a, t * np.subtract(b, a))
        assert np.min(np.linalg.norm(ink - p, axis=1)) < 1.0, p
    widths = [_thickness(d.mask, x) for x in (90, 155, 220)]
    assert max(widths) - min(widths) <= 1, widths  # a mouse has no pressure: one width
    # the new drawing frame and its first stroke are one step: one Undo takes both back
    editor.key("Control+z")
    editor.status_has("Undone.")
    assert not any(e["frame"] == 50 for e in editor.session.doc["examples"])
    assert not editor.session.history.can_undo


def test_pen_pressure_makes_the_line_thicker(editor):
    """A stylus (pointerType pen) pressing harder along the stroke: the saved line widens with the pressure."""
    editor.go_to(50)
    editor.draw_mode()
    for _ in range(7):
        editor.key("]")  # 3 px -> 12 px
    assert editor.page.locator("#pen-size-v").inner_text() == "12 px"
    cdp = editor.context.new_cdp_session(editor.page)
    y = 120.0
    xs = np.linspace(40, 280, 40)
    force = np.linspace(0.1, 1.0, len(xs))

    def pen(kind, x, f, buttons=1):
        px, py = editor.to_page((x, y))
        cdp.send("Input.dispatchMouseEvent", {"type": kind, "x": px, "y": py, "button": "left", "buttons": buttons,
                                              "clickCount": 1, "pointerType": "pen", "force": f})  # fmt: skip

    n = editor.answered()
    pen("mousePressed", xs[0], force[0])
    for x, f in zip(xs[1:], force[1:], strict=True):
        pen("mouseMoved", x, f)
    pen("mouseReleased", xs[-1], force[-1], buttons=0)
    editor.wait_answered(n + 1)
    d = editor.drawing(50)
    thin, thick = _thickness(d.mask, 70), _thickness(d.mask, 260)
    assert thick >= 9 and thin <= 5 and thick > 2 * thin, (thin, thick)


def test_smoothing_steadies_a_shaky_line(editor):
    """The same shaky stroke (a zigzag 5 px either side of row 120) drawn with smoothing off and at 0.9: with it
    off the ink follows the shake, with smoothing the ink's centre line wavers far less about row 120."""
    editor.go_to(50)
    editor.draw_mode()
    shaky = [(40.0 + 8 * i, 120.0 + (5.0 if i % 2 else -5.0)) for i in range(31)]

    def waver(smoothing: str) -> float:
        editor.page.evaluate("v => { const s = document.querySelector('#pen-smoothing'); s.value = v;"
                             " s.dispatchEvent(new Event('input', {bubbles: true})); }", smoothing)  # fmt: skip
        editor.stroke(shaky)
        mask = editor.drawing(50).mask
        rows = np.arange(mask.shape[0])[:, None]
        cols = mask[:, 80:240]
        centre = (rows * cols).sum(0) / np.maximum(cols.sum(0), 1)  # the ink's centre row of each column
        return float(np.abs(centre[cols.any(0)] - 120.0).mean())

    raw = waver("0")
    editor.key("Control+z")
    editor.status_has("Undone.")
    smooth = waver("0.9")
    assert raw > 2.0, raw  # smoothing off: the ink shakes as the hand did (the control)
    # 0.7: on a loaded machine Chromium delivers fewer of the moves, and the average has fewer samples to smooth
    # (0.53 seen under CI load); without smoothing the ratio is about 1
    assert smooth < 0.7 * raw, (raw, smooth)


def test_the_eraser_removes_ink_across_its_path(editor):
    """A stroke, then E and a wide eraser pass across its middle: the middle is gone, the ends stay."""
    editor.go_to(50)
    editor.draw_mode()
    editor.stroke([(40.0, 120.0), (280.0, 120.0)])
    editor.key("e")
    assert editor.page.locator("input[name='pen-tool'][value='eraser']").is_checked()
    editor.stroke([(160.0, 60.0), (160.0, 180.0)])  # 14 px wide
    mask = editor.drawing(50).mask
    assert mask[100:141, 155:166].sum() == 0  # erased where the eraser went
    assert mask[112:129, 50:100].sum() > 50 and mask[112:129, 220:270].sum() > 50  # not elsewhere
    editor.key("b")
    assert editor.page.locator("input[name='pen-tool'][value='brush']").is_checked()


def test_undo_takes_back_the_last_stroke_and_redo_brings_it_back(editor):
    editor.go_to(50)
    editor.draw_mode()
    editor.stroke([(40.0, 60.0), (280.0, 60.0)])
    editor.stroke([(40.0, 180.0), (280.0, 180.0)])
    both = json.loads(json.dumps(editor.session.doc["examples"]))
    assert editor.drawing(50).mask[175:186].sum() > 100
    # inked pixels of the pen layer (what the animator sees) along row y
    layer_ink = """y => { const c = document.querySelector('#pen-layer');
        const d = c.getContext('2d').getImageData(0, y, c.width, 1).data;
        let n = 0; for (let i = 3; i < d.length; i += 4) n += d[i] > 128; return n; }"""

    editor.key("Control+z")
    editor.status_has("Undone.")
    mask = editor.drawing(50).mask
    assert mask[175:186].sum() == 0 and mask[55:66].sum() > 100  # the second stroke is gone, the first stays
    editor.page.wait_for_function(f"() => ({layer_ink})(180) === 0 && ({layer_ink})(60) > 100")  # the layer too
    editor.key("Control+Shift+z")
    editor.status_has("Redone.")
    assert editor.drawing(50).mask[175:186].sum() > 100
    editor.page.wait_for_function(f"() => ({layer_ink})(180) > 100")
    assert editor.session.doc["examples"] == both


def test_three_strokes_and_save_write_one_drawing_file(editor):
    """Three pen strokes at frame 50, then Save: the drawing frame has one file, drawings/f0050.png (not f0050-2,
    -3), holding all three strokes as the pipeline reads it; no other file was added beside the shot."""
    folder = editor.session.folder / "drawings"
    before = {p.name for p in folder.iterdir()}
    editor.go_to(50)
    editor.draw_mode()
    rows = (50.0, 120.0, 190.0)
    for y in rows:
        editor.stroke([(40.0, y), (280.0, y)])
    ex = next(e for e in editor.session.doc["examples"] if e["frame"] == 50)
    assert ex["drawing"] == "drawings/f0050.png"
    editor.page.click("#save")
    editor.status_has("Saved")
    assert {p.name for p in folder.iterdir()} - before == {"f0050.png"}
    from drawover.io.drawing import load_drawing

    mask = load_drawing(folder / "f0050.png", (editor.W, editor.H), allow_empty=True).mask
    for y in rows:
        assert mask[int(y) - 3 : int(y) + 4, 60:260].any(axis=0).all(), f"the stroke at row {y} is not all there"


def test_drawing_over_a_loaded_drawing_keeps_it(editor):
    """Frame 30 has the demo's drawing (a file): a pen stroke is added to it, the drawing's ink stays."""
    editor.key("5")  # frame 30, the first drawing frame, is where the editor opens
    editor.page.wait_for_selector("#pen-layer:not([hidden])")
    old = editor.drawing(30).mask
    editor.stroke([(20.0, 30.0), (60.0, 22.0), (100.0, 34.0)])
    new = editor.drawing(30).mask
    kept = (new & old).sum() / old.sum()
    assert kept > 0.98, kept
    added = new & ~old
    assert _segment_distance(_mask_xy(added), (20, 30), (60, 22)).min() < 1 and added.sum() > 60


def test_zoomed_in_an_anchor_gets_the_image_point_under_the_pointer(editor):
    """Wheel-zoom about the cursor keeps the image point under it; a click at 6x then sends the server the image
    pixel under the pointer, and the anchor snaps to the line there."""
    from tests.editor.test_browser import _line_points

    s = editor.session
    editor.key("3")  # anchors at frame 30
    editor.status_has("Anchors:")
    target = _spread_far_from_anchors(s, 30)
    b0 = editor.box()
    cx, cy = np.round(editor.to_page(target + [6.0, -4.0]))  # zoom about a point near it (wheel events: whole px)
    q0 = ((cx - b0["x"]) / b0["width"] * editor.W, (cy - b0["y"]) / b0["height"] * editor.H)
    editor.page.mouse.move(cx, cy)
    for _ in range(6):
        editor.page.mouse.wheel(0, -100)
        editor.page.wait_for_timeout(30)
    editor.page.wait_for_timeout(200)
    b1 = editor.box()
    zoom = b1["width"] / b0["width"]
    assert zoom > 2.5
    # the image point under the cursor did not move
    q1 = ((cx - b1["x"]) / b1["width"] * editor.W, (cy - b1["y"]) / b1["height"] * editor.H)
    assert np.allclose(q1, q0, atol=0.05), (q0, q1)
    per_px = b1["width"] / editor.W  # screen px per image px now
    sent: list[dict] = []
    editor.page.on("request", lambda r: sent.append(json.loads(r.post_data)) if r.url.endswith("/snap") else None)
    aim = target + [0.6, -0.4]
    editor.page.mouse.click(cx + (aim[0] - q0[0]) * per_px, cy + (aim[1] - q0[1]) * per_px)
    editor.status_has("Now click where this point is in the drawing")
    assert len(sent) == 1 and np.allclose(sent[0]["xy"], aim, atol=0.5 / per_px + 0.01), (sent, aim)
    ring = editor.page.locator("#overlay circle.pending")
    pending = np.array([float(ring.get_attribute("cx")), float(ring.get_attribute("cy"))])
    lines = _line_points(s, 30)
    nearest = lines[np.argmin(np.linalg.norm(lines - aim, axis=1))]
    assert np.linalg.norm(pending - nearest) < 0.75  # snapped to the line point nearest the aimed pixel
    editor.key("Escape")


def _spread_far_from_anchors(session, frame: int) -> np.ndarray:
    """A visible line point at ``frame`` far from the example's anchors (a click there starts a new anchor)."""
    from tests.editor.test_browser import _line_points

    lines = _line_points(session, frame)
    placed = np.array([a["mesh_at"] for a in session.anchors_view(frame, curves=False)["anchors"]] or [[-1e3, -1e3]])
    far = np.min(np.linalg.norm(lines[:, None] - placed[None], axis=2), axis=1)
    return lines[int(np.argmax(far))]


def test_space_drag_and_middle_drag_pan_and_0_fits_again(editor):
    """Zoomed in, the picture follows a Space+drag and a middle-drag exactly; 0 fits it again; a Space tap plays."""
    b0 = editor.box()
    editor.page.mouse.move(b0["x"] + 200, b0["y"] + 200)
    editor.page.mouse.wheel(0, -300)
    editor.page.wait_for_timeout(100)
    b1 = editor.box()
    x, y = b1["x"] + 300, b1["y"] + 250
    editor.page.mouse.move(x, y)
    editor.page.keyboard.down(" ")
    editor.page.mouse.down()
    editor.page.mouse.move(x - 120, y - 70, steps=5)
    editor.page.mouse.up()
    editor.page.keyboard.up(" ")
    b2 = editor.box()
    assert (b2["x"] - b1["x"], b2["y"] - b1["y"]) == pytest.approx((-120, -70), abs=0.5)
    assert "Pause" not in editor.page.locator("#play").inner_text()  # a Space held for a drag does not play
    editor.page.mouse.move(x, y)
    editor.page.mouse.down(button="middle")
    editor.page.mouse.move(x + 50, y + 30, steps=5)
    editor.page.mouse.up(button="middle")
    b3 = editor.box()
    assert (b3["x"] - b2["x"], b3["y"] - b2["y"]) == pytest.approx((50, 30), abs=0.5)
    assert editor.session.version == 0  # panning edits nothing
    editor.key("0")
    editor.page.wait_for_timeout(100)
    assert editor.box() == pytest.approx(b0)
    editor.key(" ")  # a tap of Space still plays and pauses
    editor.page.wait_for_function("() => document.querySelector('#play').textContent.includes('Pause')")
    editor.key(" ")
    editor.page.wait_for_function("() => document.querySelector('#play').textContent.includes('Play')")


def test_a_two_finger_pinch_zooms_about_its_centre_and_draws_nothing(editor):
    """On a touch screen in Draw mode: one finger down starts a stroke, the second makes it a pinch; the
    picture zooms about the fingers' midpoint and no stroke is left or sent."""
    editor.go_to(50)
    editor.draw_mode()
    cdp = editor.context.new_cdp_session(editor.page)
    b0 = editor.box()
    mid = np.round(editor.to_page((160.0, 120.0)))
    q0 = ((mid[0] - b0["x"]) / b0["width"] * editor.W, (mid[1] - b0["y"]) / b0["height"] * editor.H)

    def touch(kind, spread):
        points = [] if spread is None else [{"x": mid[0] - spread, "y": mid[1], "id": 1},
                                            {"x": mid[0] + spread, "y": mid[1], "id": 2}]  # fmt: skip
        if kind == "touchStart":  # the fingers land one after the other
            cdp.send("Input.dispatchTouchEvent", {"type": kind, "touchPoints": points[:1]})
        cdp.send("Input.dispatchTouchEvent", {"type": kind, "touchPoints": points})

    touch("touchStart", 40)
    for spread in np.linspace(40, 120, 9)[1:]:
        touch("touchMove", spread)
    touch("touchEnd", None)
    editor.page.wait_for_timeout(300)
    b1 = editor.box()
    assert b1["width"] / b0["width"] == pytest.approx(3.0, rel=0.05)  # fingers 80 -> 240 px apart
    q1 = ((mid[0] - b1["x"]) / b1["width"] * editor.W, (mid[1] - b1["y"]) / b1["height"] * editor.H)
    assert np.allclose(q1, q0, atol=0.1), (q0, q1)
    assert editor.answered() == 0 and not any(e["frame"] == 50 for e in editor.session.doc["examples"])
    ink = editor.page.evaluate("""() => { const c = document.querySelector('#pen-layer');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0; for (let i = 3; i < d.length; i += 4) n += d[i] > 0; return n; }""")  # fmt: skip
    assert ink == 0


def test_the_onion_skin_shows_the_frames_around_tinted_before_and_after(editor, out_dir):
    """O at frame 50 with ±1 every 4 frames: frame 46's lines show green and frame 54's blue where only they are."""
    from drawover.rig.skinning import pose_clip
    from drawover.view.render import RenderStyle, render_buffers

    s = editor.session
    editor.go_to(50)
    editor.page.select_option("#onion-count", "1")
    editor.page.select_option("#onion-step", "4")
    editor.page.locator("#stage").focus()
    editor.key("o")
    editor.page.wait_for_selector("#onion .onion.after")
    layers = editor.page.evaluate("() => [...document.querySelectorAll('#onion .onion')].map(d => [d.dataset.frame, "
                                  "d.className])")  # fmt: skip
    assert sorted(layers) == [["46", "onion before"], ["54", "onion after"]]
    editor.page.wait_for_timeout(300)
    shot = out_dir / "onion.png"
    editor.page.screenshot(path=str(shot))
    m = s.character.mesh

    def lines(f):  # the character's lines at frame f, dark on white, as an independent render
        V = pose_clip(s.character, s.edited(), [f])[0]
        img = render_buffers(s.camera, V, m.faces, m.colors, RenderStyle(lines_only=True, background=(1, 1, 1, 1)),
                             weld=s.weld, topology=s.topology).image  # fmt: skip
        return img[..., :3].min(axis=2) < 100

    V = pose_clip(s.character, s.edited(), [50])[0]
    body = render_buffers(s.camera, V, m.faces, m.colors, RenderStyle(), weld=s.weld).image[..., 3] > 0
    only = {46: lines(46) & ~lines(54) & ~body, 54: lines(54) & ~lines(46) & ~body}
    screen = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    b = editor.box()
    for f, (kind, channel) in {46: ("before", 1), 54: ("after", 2)}.items():
        rows, cols = np.nonzero(only[f])
        assert len(rows) > 20, f
        sx = (b["x"] + (cols + 0.5) / editor.W * b["width"]).astype(int)
        sy = (b["y"] + (rows + 0.5) / editor.H * b["height"]).astype(int)
        rgb = np.median(screen[sy, sx], axis=0)
        others = [c for c in range(3) if c != channel]
        assert all(rgb[channel] > rgb[c] + 25 for c in others), (kind, rgb)  # green before, blue after
    editor.key("o")
    editor.page.wait_for_selector("#onion", state="hidden")


def test_at_1280x720_the_main_tools_are_on_screen(chromium, server, out_dir):  # noqa: F811
    e = Editor(chromium, server, size=(1280, 720))
    page = e.page

    def on_screen(sel: str) -> None:
        b = page.locator(sel).bounding_box()
        assert b is not None and page.locator(sel).is_visible(), sel
        assert b["x"] >= 0 and b["y"] >= 0 and b["x"] + b["width"] <= 1280 and b["y"] + b["height"] <= 720, (sel, b)
        hit = page.evaluate("([x, y]) => document.elementFromPoint(x, y).closest('button, input, select, a, div')"
                            "?.id || ''", [b["x"] + b["width"] / 2, b["y"] + b["height"] / 2])  # fmt: skip
        assert hit is not None, sel

    for sel in ("#save", "#undo", "#timeline", "#play", "#frame", "#zoom-fit", "[data-mode='draw']"):
        on_screen(sel)
    e.key("2")
    page.wait_for_selector("[data-testid='joint-thigh_L']")
    on_screen("#fit-pose")
    assert page.evaluate("() => document.querySelector('#panel').scrollTop") == 0  # without scrolling the panel
    page.screenshot(path=str(out_dir / "pose_1280x720.png"))
    e.key("5")
    for sel in ("input[name='pen-tool'][value='eraser']", "#pen-size", "#onion-on"):
        on_screen(sel)
    page.screenshot(path=str(out_dir / "draw_1280x720.png"))
    e.close()


def test_depth_alternatives_show_as_thumbnails_and_a_click_applies_one(editor, partial_fit, out_dir):
    fit, _ = partial_fit
    page = editor.page
    editor.key("2")
    page.wait_for_selector("[data-testid='joint-thigh_L']")
    page.click("#fit-pose")
    editor.status_has("Partly fitted the pose at frame 30")
    loaded = "i => { const im = document.querySelector(`[data-testid='alternative-thumb-${i}']`); " \
             "return im && im.complete && im.naturalWidth > 0; }"  # fmt: skip
    page.wait_for_function(f"() => [0, 1].every({loaded})")
    srcs = [page.get_attribute(f"[data-testid='alternative-thumb-{i}']", "src") for i in (0, 1)]
    pngs = [page.request.get(editor.base + src).body() for src in srcs]
    assert pngs[0] != pngs[1]  # two poses, two pictures
    assert Image.open(io.BytesIO(pngs[0])).size == Image.open(io.BytesIO(pngs[1])).size
    page.screenshot(path=str(out_dir / "thumbnails.png"))
    page.click("[data-testid='alternative-thumb-1']")
    editor.status_has("Applied the unflipped pose at frame 30")
    pose = editor.session.doc["examples"][0]["pose"]
    assert pose["joints"]["thigh_L"]["rotvec"] == pytest.approx(fit.alternatives[1].joints["thigh_L"].tolist())
    assert "active" in page.get_attribute("[data-testid='alternative-1']", "class")
    assert "active" not in (page.get_attribute("[data-testid='alternative-0']", "class") or "")


def _doc_image(path: Path, target: Path, width: int = 1000) -> None:
    """``path`` resized to ``width`` pixels, as the user guide's picture ``target``."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with Image.open(path) as im:
        im = im.convert("RGB")
        im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
        im.quantize(256, method=Image.Quantize.MEDIANCUT).save(target, optimize=True)


def test_a_draw_over_made_with_the_pen_is_read_where_it_was_drawn(editor, out_dir):
    """A draw-over made in the editor: the character's outline at frame 50 redrawn squashed (wider, lower), in
    strokes of a hand's length, with the onion skin on. The pipeline reads its ink on the drawn lines, all of
    them. The picture is the user guide's."""
    from drawover.rig.skinning import pose_clip
    from drawover.view.render import RenderStyle, render_buffers
    from drawover.view.silhouettes import extract_chains

    s = editor.session
    m = s.character.mesh
    V = pose_clip(s.character, s.edited(), [50])[0]
    frame = render_buffers(s.camera, V, m.faces, m.colors, RenderStyle(), weld=s.weld, topology=s.topology)
    chains = extract_chains(s.camera, V, m.faces, frame.buffers, topology=s.topology)
    lengths = np.diff(chains.start)
    longest = np.argsort(lengths)[::-1][:6]
    editor.go_to(50)
    editor.page.select_option("#onion-step", "4")
    editor.page.locator("#stage").focus()
    editor.key("o")
    editor.page.fill("#opacity", "0.9")  # the ink solid while drawing
    editor.draw_mode()
    outline = chains.xy[np.concatenate([np.arange(chains.start[c], chains.start[c + 1]) for c in longest])]
    feet = np.array([outline[:, 0].mean(), outline[:, 1].max()])
    traced = []
    for c in longest:
        xy = feet + (chains.xy[chains.start[c] : chains.start[c + 1]] - feet) * [1.1, 0.92]  # squashed
        xy = xy[np.r_[0 : len(xy) : 3, len(xy) - 1]]  # a point every ~3 px, as a hand's samples
        for part in np.array_split(xy, max(1, len(xy) // 60)):  # strokes of up to ~180 px
            editor.stroke([tuple(p) for p in part])
            traced.append(part)
    editor.page.mouse.move(*editor.to_page(traced[len(traced) // 2][0] + [25.0, 0.0]))
    editor.page.wait_for_timeout(300)
    shot = out_dir / "draw.png"
    editor.page.screenshot(path=str(shot))
    if os.environ.get("DRAWOVER_DOC_IMAGES"):
        _doc_image(shot, Path(os.environ["DRAWOVER_DOC_IMAGES"]) / "editor-draw.png")
    ink = _mask_xy(editor.drawing(50).mask)
    on_line = np.min([_polyline_distance(ink, part) for part in traced], axis=0)
    assert np.mean(on_line < 2.5) > 0.95, np.mean(on_line < 2.5)  # the ink is on the traced lines ...
    points = np.concatenate(traced)
    covered = np.min(np.linalg.norm(points[:, None] - ink[None, ::2], axis=2), axis=1)
    assert np.mean(covered < 2.0) > 0.95, np.mean(covered < 2.0)  # ... and all of them are inked


def _polyline_distance(xy: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each point of ``xy`` to the polyline ``line``."""
    if len(line) == 1:
        return np.linalg.norm(xy - line[0], axis=1)
    return np.min([_segment_distance(xy, a, b) for a, b in zip(line[:-1], line[1:], strict=True)], axis=0)
