"""The editor's 3D pane: the last export in the same viewer, with the shot's camera."""

from __future__ import annotations

import shutil

import numpy as np

from drawover.editor.session import Session
from drawover.viewer.scene import camera_json
from tests.editor.conftest import serving
from tests.viewer.test_browser import _box, _canvas, _drawn, _projected


def test_the_3d_pane_shows_the_last_export_through_the_shots_camera(browser, result_copy, out_dir):
    shot = result_copy.parent.parent / "shot.json"
    session = Session(shot)
    with serving(session) as (url, _app):
        pg = browser.new_page(viewport={"width": 1200, "height": 760})
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(url + "/")
        pg.locator("#view3d").click()
        # nothing exported yet: the pane says what to do
        pg.wait_for_function("document.getElementById('pane3d').textContent.includes('Save & Export')")
        pg.locator("#view3d").click()
        assert pg.locator("#pane3d").is_hidden()
        export = session.export.out_dir
        export.mkdir()
        for name in ("stylized.glb", "report.json"):  # as the editor's Export leaves them
            shutil.copy(result_copy.parent / name, export / name)
        pg.locator("#view3d").click()
        pg.wait_for_function("window.drawoverViewer && window.drawoverViewer.framesDrawn > 1", timeout=30000)
        assert pg.evaluate("window.drawoverViewer.frame") == int(pg.locator("#frame").input_value())  # the stage's
        assert pg.evaluate("fetch('/api/camera3d').then((r) => r.json())") == camera_json(session.camera)
        assert pg.locator("#pane3d select.v3d-clip option").all_inner_texts() == ["animation_0", "stylized"]
        assert pg.locator("#pane3d input[data-target]").get_attribute("data-target") == "drawover_f0020"
        _canvas(pg)
        pg.screenshot(path=str(out_dir / "editor_pane.png"))
        rect = pg.evaluate("""() => { const v = window.drawoverViewer; v.showGrid(false); v.showDrawings(false);
            v.setFrame(20); v.setThrough(true); return v.throughRect(); }""")
        shown = _canvas(pg, out_dir / "editor_pane_through.png")
        xy = _projected(export / "stylized.glb", 20, rect)
        assert np.abs(_box(_drawn(shown, rect)) - [*xy.min(axis=0), *xy.max(axis=0)]).max() <= 2.5
        pg.keyboard.press("Escape")
        assert pg.locator("#pane3d").is_hidden() and errors == []
        pg.close()
    session.close()
