"""The draw-over job in a real headless Chromium, one behaviour per test, each as an animator's steps.

Open the demo shot, add a drawing frame, download the frame, load a drawing, pose a leg by dragging its foot,
fit the pose to the drawing (and undo it), change the ease range on the timeline, turn on the automatic
correspondence, place four anchors by clicking (they snap to the lines and to the ink), undo and redo one, look
at the preview and drag an anchor in it, save (leaving the page is held up until then), reload and find it all
again, export and download the glb. What a test does not take as its steps (a drawing frame with a drawing and
anchors) it sets up through the session. Screenshots go to each test's ``out`` folder; with
``DRAWOVER_DOC_IMAGES=docs/images`` three of them are also written there, 1000 px wide, for the user guide
(docs/editor.md).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.editor.conftest import CHROMIUM, serving

pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason="Chromium is not installed (apt-get install chromium)")


@pytest.fixture
def server(demo_shot):
    from drawover.editor.session import Session

    session = Session(demo_shot)
    with serving(session) as (url, _app):
        yield session, url
    session.close()


def _drawing_for(session, frame: int, path: Path) -> np.ndarray:
    """A draw-over of ``frame``: the posed character's lines as wobbly ink, shifted a few pixels."""
    from drawover.demo.drawing import ink_drawing
    from drawover.rig.skinning import pose_clip

    m = session.character.mesh
    V = pose_clip(session.character, session.edited(), [frame])[0]
    img = ink_drawing(session.camera, V, m.faces, m.colors, weld=session.weld, seed=5)
    img = np.roll(img, (2, 3), axis=(0, 1))  # the drawing sits 3 px right, 2 px down
    Image.fromarray(img).save(path)
    return img


def _spread(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` of ``points`` far apart (farthest-point order)."""
    chosen = [int(np.argmin(points[:, 1]))]
    d = np.linalg.norm(points - points[chosen[0]], axis=1)
    while len(chosen) < n:
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(points - points[k], axis=1))
    return points[chosen]


def _line_points(session, frame: int) -> np.ndarray:
    """The visible line points anchors snap to (the chains the correspondence stage uses)."""
    return np.asarray(session._example_frame(frame).chains.xy)


class Page:
    """One page of the editor on the ``server`` fixture's demo shot, and the steps an animator takes in it."""

    def __init__(self, chromium, server, out_dir: Path):
        self.session, self.base = server
        self.W, self.H = self.session.camera.width, self.session.camera.height
        self.out_dir = out_dir
        self.context = chromium.new_context(viewport={"width": 1280, "height": 800}, accept_downloads=True)
        self.page = self.context.new_page()
        self.errors: list[str] = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(self.base + "/")
        self.page.wait_for_selector("body[data-ready='1']", timeout=60_000)

    def status_has(self, text: str, timeout: float = 30_000) -> None:
        self.page.wait_for_function("t => document.querySelector('#status').textContent.includes(t)", arg=text,
                                    timeout=timeout)  # fmt: skip

    def to_page(self, xy) -> tuple[float, float]:
        box = self.page.locator("#stage").bounding_box()
        return box["x"] + xy[0] / self.W * box["width"], box["y"] + xy[1] / self.H * box["height"]

    def go_to(self, frame: int) -> None:
        self.page.fill("#frame", str(frame))
        self.page.press("#frame", "Enter")
        self.page.wait_for_function("f => document.querySelector('#add-frame').textContent === String(f)", arg=frame)

    def select(self, frame: int) -> None:
        self.page.locator(f"[data-testid='example-{frame}']").click()
        self.page.wait_for_function("f => document.querySelector('#frame').value === String(f)", arg=frame)

    def frame_png(self, frame: int) -> bytes:
        return self.page.request.get(f"{self.base}/api/frame.png?frame={frame}&mode=edited").body()

    def example(self, frame: int) -> dict:
        return next(e for e in self.session.doc["examples"] if e["frame"] == frame)

    def screenshot(self, name: str) -> Path:
        """A screenshot in the test's ``out`` folder; with ``DRAWOVER_DOC_IMAGES`` set, the user guide's picture
        ``DOC_IMAGES[name]`` too (1000 px wide)."""
        self.page.wait_for_timeout(150)
        path = self.out_dir / f"{name}.png"
        self.page.screenshot(path=str(path))
        if os.environ.get("DRAWOVER_DOC_IMAGES") and name in DOC_IMAGES:
            _doc_image(path, Path(os.environ["DRAWOVER_DOC_IMAGES"]) / DOC_IMAGES[name])
        return path

    def close(self) -> None:
        assert not self.errors, self.errors
        self.context.close()


@pytest.fixture
def editor(chromium, server, out_dir):
    e = Page(chromium, server, out_dir)
    yield e
    e.close()


F = 50  # the frame the animator draws at (the demo shot has drawings at 30 and 70)


def _with_drawing(editor, tmp_path) -> Path:
    """Frame 50 as a drawing frame with a draw-over loaded (set up through the session, not the page)."""
    s = editor.session
    s.add_example(F)
    drawing = tmp_path / "my_drawing.png"
    _drawing_for(s, F, drawing)
    s.set_drawing(F, drawing.read_bytes())
    editor.page.reload()
    editor.page.wait_for_selector("body[data-ready='1']", timeout=60_000)
    editor.select(F)
    return drawing


def _with_anchors(editor, tmp_path, n: int = 4) -> Path:
    """:func:`_with_drawing`, and ``n`` anchors placed through the session, each on a line point and the ink."""
    from drawover.editor.snap import load_ink

    drawing = _with_drawing(editor, tmp_path)
    s = editor.session
    ink = load_ink(drawing, (editor.W, editor.H))[0]
    rows, cols = np.nonzero(ink.ink)
    ink_xy = np.stack([cols + 0.5, rows + 0.5], axis=1)
    for pt in _spread(_line_points(s, F), n):
        q = ink_xy[np.argmin(np.linalg.norm(ink_xy - (pt + [3, 2]), axis=1))]
        s.add_anchor(F, pt.tolist(), q.tolist())
    editor.page.reload()
    editor.page.wait_for_selector("body[data-ready='1']", timeout=60_000)
    editor.select(F)
    return drawing


def test_the_opened_shot_lists_its_drawing_frames(editor):
    assert editor.page.locator("#examples li").count() == 2
    editor.status_has("Opened shot.json")
    editor.screenshot("opened")


def test_add_drawing_makes_a_drawing_frame_at_the_playhead(editor):
    editor.go_to(F)
    editor.page.click("#add-example")
    editor.status_has(f"Added a drawing frame at {F}")
    assert any(e["frame"] == F for e in editor.session.doc["examples"])
    assert editor.page.locator(f"[data-testid='example-{F}']").count() == 1


def test_the_downloaded_frame_is_the_pictures_size(editor, tmp_path):
    editor.go_to(F)
    with editor.page.expect_download() as dl:
        editor.page.click("#dl-frame")
    path = tmp_path / "frame.png"
    dl.value.save_as(path)
    assert Image.open(path).size == (editor.W, editor.H)
    assert path.read_bytes() != editor.frame_png(30)  # the frame under the playhead, not another


def test_a_drawing_loaded_with_the_file_picker_shows_over_the_frame(editor, tmp_path):
    editor.go_to(F)
    editor.page.click("#add-example")
    drawing = tmp_path / "my_drawing.png"
    _drawing_for(editor.session, F, drawing)
    editor.page.set_input_files("#upload", str(drawing))
    editor.status_has("Loaded my_drawing.png")
    editor.page.wait_for_selector("#drawing-img:not([hidden])")
    assert editor.session.drawing_file(F).read_bytes() == drawing.read_bytes()
    shown = editor.page.request.get(editor.base + editor.page.locator("#drawing-img").get_attribute("data-url")).body()
    assert shown == drawing.read_bytes()


def test_dragging_the_foot_turns_the_shin_about_the_knee(editor, tmp_path):
    _with_drawing(editor, tmp_path)
    editor.page.keyboard.press("2")
    editor.page.wait_for_selector("[data-testid='joint-foot_L']")
    before_png = editor.frame_png(F)
    sk = {j["name"]: j["xy"] for j in editor.session.skeleton_view(F)["joints"]}
    foot, knee = np.array(sk["foot_L"]), np.array(sk["shin_L"])
    r, a0 = np.linalg.norm(foot - knee), np.arctan2(*(foot - knee)[::-1])
    editor.page.mouse.move(*editor.to_page(foot))
    editor.page.mouse.down()
    for a in np.linspace(a0, a0 + 0.7, 8):
        editor.page.mouse.move(*editor.to_page(knee + r * np.array([np.cos(a), np.sin(a)])))
        editor.page.wait_for_timeout(40)
    editor.page.mouse.up()
    editor.status_has("Turned shin_L")
    assert "shin_L" in editor.example(F)["pose"]["joints"]
    sk2 = {j["name"]: j["xy"] for j in editor.session.skeleton_view(F)["joints"]}
    assert np.linalg.norm(np.subtract(sk2["foot_L"], sk["foot_L"])) > 5
    assert np.linalg.norm(np.subtract(sk2["shin_L"], sk["shin_L"])) < 0.5  # the knee stays where it was
    assert editor.frame_png(F) != before_png


def test_fit_pose_brings_a_moved_foot_back_to_the_drawing_and_ctrl_z_takes_the_fit_back(editor, tmp_path):
    _with_drawing(editor, tmp_path)
    sk = {j["name"]: j["xy"] for j in editor.session.skeleton_view(F)["joints"]}  # the pose the drawing was made on
    editor.session.pose_op(F, {"op": "rotate", "joint": "shin_L", "angles": {"view": 0.6}})
    moved = {j["name"]: j["xy"] for j in editor.session.skeleton_view(F)["joints"]}
    hand_pose = json.loads(json.dumps(editor.example(F)["pose"]))
    editor.page.keyboard.press("2")
    editor.page.wait_for_selector("[data-testid='joint-foot_L']")
    editor.page.click("#fit-pose")
    editor.status_has(f"Fitted the pose at frame {F}", timeout=90_000)
    editor.screenshot("fitted")
    fitted = {j["name"]: j["xy"] for j in editor.session.skeleton_view(F)["joints"]}
    away = np.linalg.norm(np.subtract(moved["foot_L"], sk["foot_L"]))
    assert np.linalg.norm(np.subtract(fitted["foot_L"], sk["foot_L"])) < 0.5 * away  # back towards the drawing
    editor.page.keyboard.press("Control+z")
    editor.status_has("Undone.")
    assert editor.example(F)["pose"] == hand_pose


def test_dragging_the_end_of_a_range_on_the_timeline_sets_its_ease_out(editor, tmp_path):
    _with_drawing(editor, tmp_path)
    after = editor.example(F)["after"]
    handle = editor.page.locator(f"[data-testid='handle-{F}-after']").bounding_box()
    tl = editor.page.locator("#timeline").bounding_box()
    a, b = editor.session.doc["frames"]
    per_frame = (tl["width"] - 20) / (b - a)
    x, y = handle["x"] + handle["width"] / 2, handle["y"] + handle["height"] / 2
    editor.page.mouse.move(x, y)
    editor.page.mouse.down()
    editor.page.mouse.move(x + 3 * per_frame, y + 5, steps=4)
    editor.page.mouse.up()
    editor.page.wait_for_function(f"() => document.querySelector('#after').value === '{after + 3}'")
    assert editor.example(F)["after"] == after + 3
    editor.page.keyboard.press("Control+z")  # the drag was one step
    editor.page.wait_for_function(f"() => document.querySelector('#after').value === '{after}'")


def test_the_automatic_correspondence_box_lets_drawover_match_the_lines(editor, tmp_path):
    _with_drawing(editor, tmp_path)
    editor.page.click("#auto-anchors")
    editor.status_has("matches the lines to the drawing itself")
    assert editor.example(F)["anchors"] == "auto"
    assert "automatic correspondence" in editor.page.locator(f"[data-testid='example-{F}']").inner_text()
    editor.page.click("#auto-anchors")
    editor.status_has("no correspondences")
    assert editor.example(F)["anchors"] == []


def test_four_anchors_placed_by_clicking_snap_to_the_lines_and_the_ink(editor, tmp_path):
    from drawover.editor.snap import load_ink

    drawing = _with_drawing(editor, tmp_path)
    editor.page.keyboard.press("3")
    editor.status_has("Anchors:")
    lines = _line_points(editor.session, F)
    ink = load_ink(drawing, (editor.W, editor.H))[0]
    rows, cols = np.nonzero(ink.ink)
    ink_xy = np.stack([cols + 0.5, rows + 0.5], axis=1)
    for k, pt in enumerate(_spread(lines, 4)):
        editor.page.mouse.click(*editor.to_page(pt + [1.5, -1.0]))  # near the line, not on it
        editor.status_has("Now click where this point is in the drawing")
        q = ink_xy[np.argmin(np.linalg.norm(ink_xy - (pt + [3, 2]), axis=1))]
        editor.page.mouse.click(*editor.to_page(q + [2.0, 1.5]))  # near the ink, not on it
        editor.status_has(f"Anchor {k + 1} placed")
    editor.page.wait_for_selector("#overlay polyline", timeout=30_000)  # the matched curves between them
    editor.screenshot("anchors")
    view = editor.session.anchors_view(F)
    assert len(view["anchors"]) == 4
    for a in view["anchors"]:
        assert np.min(np.linalg.norm(lines - a["mesh_at"], axis=1)) < 0.5, a  # on a visible line point
        assert ink.on_ink(a["xy"]), a  # on the ink


def test_ctrl_z_and_ctrl_shift_z_take_an_anchor_back_and_bring_it_back(editor, tmp_path):
    _with_anchors(editor, tmp_path)
    editor.page.keyboard.press("3")
    editor.page.wait_for_function("() => document.querySelector('#anchor-count').textContent === '4'")
    editor.page.keyboard.press("Control+z")
    editor.page.wait_for_function("() => document.querySelector('#anchor-count').textContent === '3'")
    assert len(editor.example(F)["anchors"]) == 3
    editor.page.keyboard.press("Control+Shift+z")
    editor.page.wait_for_function("() => document.querySelector('#anchor-count').textContent === '4'")


def test_the_preview_shows_the_stylized_frame_and_b_switches_before_and_after(editor, tmp_path):
    _with_anchors(editor, tmp_path)
    url = "() => document.querySelector('#frame-img').dataset.url || ''"
    editor.page.keyboard.press("4")
    editor.page.wait_for_function(f"() => ({url})().includes('preview.png')")
    editor.screenshot("preview")
    editor.page.keyboard.press("b")
    editor.page.wait_for_function(f"() => ({url})().includes('frame.png')")
    editor.page.keyboard.press("b")
    editor.page.wait_for_function(f"() => ({url})().includes('preview.png')")
    assert editor.page.request.get(f"{editor.base}/api/examples/{F}/preview.png").body() != editor.frame_png(F)


def test_dragging_an_anchors_ink_end_in_the_preview_updates_it(editor, tmp_path):
    _with_anchors(editor, tmp_path)
    editor.page.keyboard.press("4")
    editor.page.wait_for_selector("circle.anchor-ink")
    prev = editor.page.request.get(f"{editor.base}/api/examples/{F}/preview.png").body()
    box = editor.page.locator("circle.anchor-ink").first.bounding_box()
    x0, y0 = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    old_xy = editor.session.anchors_view(F, curves=False)["anchors"][0]["xy"]
    editor.page.mouse.move(x0, y0)
    editor.page.mouse.down()
    editor.page.mouse.move(x0 + 12, y0 + 6, steps=4)
    editor.page.mouse.up()
    editor.status_has("Preview updated")
    assert editor.session.anchors_view(F, curves=False)["anchors"][0]["xy"] != old_xy
    assert editor.page.request.get(f"{editor.base}/api/examples/{F}/preview.png").body() != prev


def test_leaving_the_page_with_unsaved_changes_is_held_up_until_saved(editor, tmp_path):
    _with_drawing(editor, tmp_path)
    held = ("() => { const e = new Event('beforeunload', {cancelable: true});"
            " window.dispatchEvent(e); return e.defaultPrevented; }")  # fmt: skip
    assert editor.page.evaluate(held) is True
    editor.page.click("#save")
    editor.status_has("Saved shot.json")
    assert editor.page.evaluate(held) is False


def test_what_was_saved_is_all_there_after_reloading_the_page(editor, tmp_path):
    from drawover.shot import load_shot

    drawing = _with_anchors(editor, tmp_path)
    editor.session.pose_op(F, {"op": "rotate", "joint": "shin_L", "angles": {"view": 0.3}})
    editor.page.click("#save")
    editor.status_has("Saved shot.json")
    assert (editor.session.folder / "drawings" / "f0050.png").read_bytes() == drawing.read_bytes()
    saved = next(e for e in load_shot(editor.session.path).examples if e.frame == F)
    assert len(saved.anchors) == 4 and "shin_L" in saved.pose.joints
    editor.page.reload()
    editor.page.wait_for_selector("body[data-ready='1']", timeout=60_000)
    item = editor.page.locator(f"[data-testid='example-{F}']")
    assert "4 anchors" in item.inner_text() and "f0050.png" in item.inner_text()
    editor.select(F)
    editor.page.keyboard.press("3")
    editor.page.wait_for_function("() => document.querySelectorAll('.anchor-mesh').length === 4")
    editor.page.wait_for_selector("#drawing-img:not([hidden])")


def test_save_and_export_offers_the_stylized_glb_to_download(editor, tmp_path):
    from drawover.io.gltf_read import load_gltf

    editor.page.click("#export")
    editor.page.wait_for_selector("#dl-glb:not([hidden])", timeout=240_000)
    with editor.page.expect_download() as dl:
        editor.page.click("#dl-glb")
    glb = tmp_path / "downloaded.glb"
    dl.value.save_as(glb)
    c = load_gltf(glb)
    assert c.mesh.n_morph == len(editor.session.doc["examples"]) and "stylized" in c.clip_names


def test_partly_fitted_pose_warns_and_offers_its_alternatives(chromium, server, partial_fit, out_dir):
    """A (made-up, ``partial_fit``) partly fitted pose: a warning, never "Fitted"; the flagged strokes boxed on the
    picture; a button per depth alternative that applies it; Undo clears the marks."""
    session, base = server
    fit, _ = partial_fit
    context = chromium.new_context(viewport={"width": 1280, "height": 800})
    try:
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))

        def status_has(text: str) -> None:
            page.wait_for_function("t => document.querySelector('#status').textContent.includes(t)", arg=text,
                                   timeout=30_000)  # fmt: skip

        page.goto(base + "/")
        page.wait_for_selector("body[data-ready='1']", timeout=60_000)
        page.keyboard.press("2")  # pose mode at the first drawing frame, 30
        page.wait_for_selector("[data-testid='joint-thigh_L']")
        page.click("#fit-pose")
        status_has("Partly fitted the pose at frame 30")
        st = page.locator("#status")
        assert st.get_attribute("class") == "warn" and "Fitted" not in st.inner_text()
        assert "not explained: " + fit.flags[0].describe() in st.inner_text()
        assert page.locator("[data-testid='flag-unexplained']").count() == 1
        assert page.locator("[data-testid='flag-stray']").count() == 1
        button = page.locator("[data-testid='alternative-0']")
        assert button.is_visible() and button.inner_text() == "Try thigh_L flipped in depth (1.3 px)"
        assert page.locator("[data-testid='alternative-1']").inner_text() == "Try the unflipped pose (1.3 px)"
        page.wait_for_timeout(300)
        page.screenshot(path=str(out_dir / "partial_fit.png"))
        fitted = json.loads(json.dumps(session.doc["examples"][0]["pose"]))

        button.click()
        status_has("Applied thigh_L flipped in depth at frame 30")
        assert st.get_attribute("class") == "warn" and "The fit left unexplained" in st.inner_text()
        pose = session.doc["examples"][0]["pose"]
        assert pose["joints"]["thigh_L"]["rotvec"] == pytest.approx(fit.alternatives[0].joints["thigh_L"].tolist())
        assert "active" in button.get_attribute("class")
        assert page.locator("[data-testid='flag-unexplained']").count() == 1  # the marks stay for the alternative
        page.screenshot(path=str(out_dir / "alternative_applied.png"))

        page.keyboard.press("Control+z")  # back to the fit: an edit clears the marks and the buttons
        status_has("Undone.")
        assert session.doc["examples"][0]["pose"] == fitted
        page.wait_for_function("() => !document.querySelector('#marks rect')")
        assert page.locator("#fit-alternatives").is_hidden()
        assert not errors, errors
    finally:
        context.close()
    print("screenshots:", out_dir / "partial_fit.png", out_dir / "alternative_applied.png")


DOC_IMAGES = {"fitted": "editor-pose.png", "anchors": "editor-anchors.png", "preview": "editor-preview.png"}
"""Screenshot -> the file name docs/editor.md shows it under."""


def _doc_image(path: Path, target: Path, width: int = 1000) -> None:
    """Copy the screenshot ``path`` to ``target``, ``width`` pixels wide (a small 256-colour PNG).

    ``DRAWOVER_DOC_IMAGES=docs/images pytest tests/editor/test_browser.py`` remakes the user guide's pictures.
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    with Image.open(path) as im:
        im = im.convert("RGB")
        im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
        im.quantize(256, method=Image.Quantize.MEDIANCUT).save(target, optimize=True)
