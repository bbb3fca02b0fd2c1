"""The whole draw-over job in a real headless Chromium, as an animator does it, with a screenshot of each step.

Open the demo shot, add a drawing frame, load a drawing (file picker and drag-and-drop), pose a leg by
dragging its foot, fit the pose to the drawing (and undo it), change the ease range on the timeline, place
four anchors by clicking (they snap to the lines and to the ink), look at the preview, save, reload and find
it all again, export and download the glb.
Screenshots go to the test's ``out`` folder; with ``DRAWOVER_DOC_IMAGES=docs/images`` three of them are also
written there, 1000 px wide, for the user guide (docs/editor.md).
"""

from __future__ import annotations

import base64
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.editor.conftest import CHROMIUM, FLAGS, serving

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


def test_draw_over_workflow_in_chromium(server, out_dir, tmp_path):
    from playwright.sync_api import sync_playwright

    from drawover.editor.snap import load_ink
    from drawover.io.gltf_read import load_gltf
    from drawover.shot import load_shot

    session, base = server
    W, H = session.camera.width, session.camera.height
    F = 50
    shots: list[Path] = []

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS,
                                    headless=True)  # fmt: skip
        page = browser.new_page(viewport={"width": 1280, "height": 800}, accept_downloads=True)
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))

        def snap(name: str) -> None:
            page.wait_for_timeout(150)
            path = out_dir / f"{len(shots) + 1:02d}_{name}.png"
            page.screenshot(path=str(path))
            shots.append(path)

        def status_has(text: str, timeout: float = 30_000) -> None:
            page.wait_for_function("t => document.querySelector('#status').textContent.includes(t)", arg=text,
                                   timeout=timeout)  # fmt: skip

        def to_page(xy) -> tuple[float, float]:
            box = page.locator("#stage").bounding_box()
            return box["x"] + xy[0] / W * box["width"], box["y"] + xy[1] / H * box["height"]

        def frame_png() -> bytes:
            return page.request.get(f"{base}/api/frame.png?frame={F}&mode=edited").body()

        # 1. open the demo shot
        page.goto(base + "/")
        page.wait_for_selector("body[data-ready='1']", timeout=60_000)
        assert page.locator("#examples li").count() == 2
        status_has("Opened shot.json")
        snap("opened")

        # 2. add a drawing frame at frame 50
        page.fill("#frame", str(F))
        page.press("#frame", "Enter")
        page.wait_for_function("() => document.querySelector('#add-frame').textContent === '50'")
        page.click("#add-example")
        status_has(f"Added a drawing frame at {F}")
        assert any(e["frame"] == F for e in session.doc["examples"])
        snap("example_added")

        # 3. download R(t) to draw over, then load the drawing with the file picker ...
        with page.expect_download() as dl:
            page.click("#dl-frame")
        frame_file = tmp_path / "frame.png"
        dl.value.save_as(frame_file)
        assert Image.open(frame_file).size == (W, H)
        drawing = tmp_path / "my_drawing.png"
        _drawing_for(session, F, drawing)
        page.set_input_files("#upload", str(drawing))
        status_has("Loaded my_drawing.png")
        page.wait_for_selector("#drawing-img:not([hidden])")
        assert session.drawing_file_exists(F)
        snap("drawing_loaded")
        # ... and once more by drag and drop onto the picture
        data = base64.b64encode(drawing.read_bytes()).decode()
        page.evaluate(
            """async (b64) => {
                const bytes = Uint8Array.from(atob(b64), c => c.charCodeAt(0));
                const dt = new DataTransfer();
                dt.items.add(new File([bytes], "dropped.png", {type: "image/png"}));
                const stage = document.querySelector('#stage');
                stage.dispatchEvent(new DragEvent('dragover', {dataTransfer: dt, bubbles: true}));
                stage.dispatchEvent(new DragEvent('drop', {dataTransfer: dt, bubbles: true}));
            }""",
            data,
        )
        status_has("Loaded dropped.png")
        ex = next(e for e in session.doc["examples"] if e["frame"] == F)
        assert ex["drawing"] == "drawings/f0050.png"  # the frame's one drawing file, replaced

        # 4. pose mode: drag the left foot; the shin swings about the knee and the served frame changes
        page.keyboard.press("2")
        page.wait_for_selector("[data-testid='joint-foot_L']")
        before_png = frame_png()
        sk = {j["name"]: j["xy"] for j in session.skeleton_view(F)["joints"]}
        hand, elbow = np.array(sk["foot_L"]), np.array(sk["shin_L"])
        page.mouse.move(*to_page(hand))
        page.mouse.down()
        r = np.linalg.norm(hand - elbow)
        a0 = np.arctan2(*(hand - elbow)[::-1])
        for a in np.linspace(a0, a0 + 0.7, 8):
            page.mouse.move(*to_page(elbow + r * np.array([np.cos(a), np.sin(a)])))
            page.wait_for_timeout(40)
        page.mouse.up()
        status_has("Turned shin_L")
        ex = next(e for e in session.doc["examples"] if e["frame"] == F)
        assert "shin_L" in ex["pose"]["joints"]
        sk2 = {j["name"]: j["xy"] for j in session.skeleton_view(F)["joints"]}
        assert np.linalg.norm(np.subtract(sk2["foot_L"], sk["foot_L"])) > 5
        assert frame_png() != before_png
        snap("posed")

        # 4b. fit the pose to the drawing (made before the drag): the shin goes back; Ctrl+Z takes the fit back
        hand_pose = json.loads(json.dumps(ex["pose"]))
        posed_png = frame_png()
        page.click("#fit-pose")
        status_has("Fitted the pose at frame 50", timeout=60_000)
        ex = next(e for e in session.doc["examples"] if e["frame"] == F)
        assert ex["pose"] != hand_pose and frame_png() != posed_png
        sk3 = {j["name"]: j["xy"] for j in session.skeleton_view(F)["joints"]}
        assert np.linalg.norm(np.subtract(sk3["foot_L"], sk["foot_L"])) < np.linalg.norm(
            np.subtract(sk2["foot_L"], sk["foot_L"])
        )  # the foot went back towards the drawing
        snap("fitted")
        page.keyboard.press("Control+z")
        status_has("Undone.")
        ex = next(e for e in session.doc["examples"] if e["frame"] == F)
        assert ex["pose"] == hand_pose

        # 5. the timeline: drag the end of frame 50's range three frames later
        handle = page.locator("[data-testid='handle-50-after']").bounding_box()
        tl = page.locator("#timeline").bounding_box()
        a, b = session.doc["frames"]
        per_frame = (tl["width"] - 20) / (b - a)
        page.mouse.move(handle["x"] + handle["width"] / 2, handle["y"] + handle["height"] / 2)
        page.mouse.down()
        page.mouse.move(handle["x"] + handle["width"] / 2 + 3 * per_frame, handle["y"] + 5, steps=4)
        page.mouse.up()
        page.wait_for_timeout(500)
        ex = next(e for e in session.doc["examples"] if e["frame"] == F)
        assert ex["after"] == 9, ex["after"]
        snap("range_dragged")

        # 5b. automatic correspondence for this drawing: the box sets anchors "auto", the list says so
        page.click("#auto-anchors")
        status_has("matches the lines to the drawing itself")
        ex = next(e for e in session.doc["examples"] if e["frame"] == F)
        assert ex["anchors"] == "auto"
        assert "automatic correspondence" in page.locator(f"[data-testid='example-{F}']").inner_text()
        snap("auto_correspondence")
        page.click("#auto-anchors")
        status_has("no correspondences")
        assert next(e for e in session.doc["examples"] if e["frame"] == F)["anchors"] == []

        # 6. anchor mode: four anchors by clicking, each snapping to a line and to the ink
        page.keyboard.press("3")
        status_has("Anchors:")
        lines = _line_points(session, F)
        ink = load_ink(drawing, (W, H))[0]
        rows, cols = np.nonzero(ink.ink)
        ink_xy = np.stack([cols + 0.5, rows + 0.5], axis=1)
        for k, pt in enumerate(_spread(lines, 4)):
            page.mouse.click(*to_page(pt + [1.5, -1.0]))  # near the line, not on it
            status_has("Now click where this point is in the drawing")
            q = ink_xy[np.argmin(np.linalg.norm(ink_xy - (pt + [3, 2]), axis=1))]
            page.mouse.click(*to_page(q + [2.0, 1.5]))  # near the ink, not on it
            status_has(f"Anchor {k + 1} placed")
        page.wait_for_selector("#overlay polyline", timeout=30_000)  # the matched curves between them, in colour
        snap("anchors")
        view = session.anchors_view(F)
        assert len(view["anchors"]) == 4
        for a in view["anchors"]:
            assert np.min(np.linalg.norm(lines - a["mesh_at"], axis=1)) < 0.5, a  # on a visible line point
            assert ink.on_ink(a["xy"]), a  # on the ink
        # undo and redo from the keyboard
        page.keyboard.press("Control+z")
        page.wait_for_function("() => document.querySelector('#anchor-count').textContent === '3'")
        page.keyboard.press("Control+Shift+z")
        page.wait_for_function("() => document.querySelector('#anchor-count').textContent === '4'")

        # 7. the preview: the stylized frame over the drawing, and before/after
        page.keyboard.press("4")
        page.wait_for_function("() => (document.querySelector('#frame-img').dataset.url || '').includes('preview.png')")
        snap("preview")
        page.keyboard.press("b")
        page.wait_for_function("() => (document.querySelector('#frame-img').dataset.url || '').includes('frame.png')")
        page.keyboard.press("b")
        page.wait_for_function("() => (document.querySelector('#frame-img').dataset.url || '').includes('preview.png')")
        prev = page.request.get(f"{base}/api/examples/{F}/preview.png").body()
        assert prev != frame_png()
        # drag an anchor's drawing end in the preview: the stylized frame follows (quick, then refined)
        dot = page.locator("circle.anchor-ink").first
        page.wait_for_selector("circle.anchor-ink")
        box = dot.bounding_box()
        x0, y0 = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        old_xy = session.anchors_view(F, curves=False)["anchors"][0]["xy"]
        page.mouse.move(x0, y0)
        page.mouse.down()
        page.mouse.move(x0 + 12, y0 + 6, steps=4)
        page.mouse.up()
        status_has("Preview updated")
        assert session.anchors_view(F, curves=False)["anchors"][0]["xy"] != old_xy
        assert page.request.get(f"{base}/api/examples/{F}/preview.png").body() != prev
        snap("preview_dragged")

        # unsaved changes: leaving the page is held up
        held = page.evaluate("() => { const e = new Event('beforeunload', {cancelable: true});"
                             " window.dispatchEvent(e); return e.defaultPrevented; }")  # fmt: skip
        assert held is True

        # 8. save
        page.click("#save")
        status_has("Saved shot.json")
        assert (session.folder / "drawings" / "f0050.png").read_bytes() == drawing.read_bytes()
        saved = load_shot(session.path)
        ex = next(e for e in saved.examples if e.frame == F)
        assert len(ex.anchors) == 4 and "shin_L" in ex.pose.joints and ex.after == 9
        assert list(ex.anchors[0].xy) != old_xy
        held = page.evaluate("() => { const e = new Event('beforeunload', {cancelable: true});"
                             " window.dispatchEvent(e); return e.defaultPrevented; }")  # fmt: skip
        assert held is False

        # 9. reload: everything is still there
        page.reload()
        page.wait_for_selector("body[data-ready='1']", timeout=60_000)
        item = page.locator(f"[data-testid='example-{F}']")
        assert "4 anchors" in item.inner_text() and "f0050.png" in item.inner_text()
        item.click()
        page.wait_for_function("() => document.querySelector('#frame').value === '50'")
        page.keyboard.press("3")
        page.wait_for_function("() => document.querySelectorAll('.anchor-mesh').length === 4")
        page.wait_for_selector("#drawing-img:not([hidden])")
        page.wait_for_selector("#overlay polyline", timeout=30_000)
        snap("reloaded")

        # 10. export, and download the glb
        page.click("#export")
        page.wait_for_selector("#dl-glb:not([hidden])", timeout=240_000)
        snap("exported")
        with page.expect_download() as dl:
            page.click("#dl-glb")
        glb = tmp_path / "downloaded.glb"
        dl.value.save_as(glb)
        assert not errors, errors
        browser.close()

    c = load_gltf(glb)
    assert c.mesh.n_morph == 3 and "stylized" in c.clip_names
    print("screenshots:", *shots, sep="\n  ")
    assert all(p.stat().st_size > 10_000 for p in shots)
    shutil.copytree(out_dir, tmp_path / "screenshots", dirs_exist_ok=True)
    if os.environ.get("DRAWOVER_DOC_IMAGES"):  # the user guide's pictures: docs/editor.md
        _doc_images(shots, Path(os.environ["DRAWOVER_DOC_IMAGES"]))


def test_partly_fitted_pose_warns_and_offers_its_alternatives(server, partial_fit, out_dir):
    """A (made-up, ``partial_fit``) partly fitted pose: a warning, never "Fitted"; the flagged strokes boxed on the
    picture; a button per depth alternative that applies it; Undo clears the marks."""
    from playwright.sync_api import sync_playwright

    session, base = server
    fit, _ = partial_fit
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS, headless=True)
        page = browser.new_page(viewport={"width": 1280, "height": 800})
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
        browser.close()
    print("screenshots:", out_dir / "partial_fit.png", out_dir / "alternative_applied.png")


DOC_IMAGES = {"fitted": "editor-pose.png", "anchors": "editor-anchors.png", "preview": "editor-preview.png"}
"""Screenshot step -> the file name docs/editor.md shows it under."""


def _doc_images(shots: list[Path], folder: Path, width: int = 1000) -> None:
    """Copy the steps the user guide shows into ``folder``, ``width`` pixels wide.

    ``DRAWOVER_DOC_IMAGES=docs/images pytest tests/editor/test_browser.py`` remakes them.
    """
    folder.mkdir(parents=True, exist_ok=True)
    for path in shots:
        name = DOC_IMAGES.get(path.stem.split("_", 1)[1])
        if name is None:
            continue
        with Image.open(path) as im:
            im = im.convert("RGB")
            im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
            im.quantize(256, method=Image.Quantize.MEDIANCUT).save(folder / name, optimize=True)  # small files
