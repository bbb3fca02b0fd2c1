"""No lost work, in a real headless Chromium, as an animator meets it: one behaviour per test.

A second editor on the shot is read-only and says so; a shot file changed on disk is offered for reload (and
asks before it discards unsaved changes); unsaved changes of an editor that was killed are offered when the
shot is opened again; a drawing dropped while the playhead is at frame 10 goes to frame 10; replacing a
drawing that has anchors asks first. Screenshots go to the test's ``out`` folder.
"""

from __future__ import annotations

import base64
import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from drawover.editor.recovery import recovery_dir
from tests.editor.conftest import CHROMIUM, serving

pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason="Chromium is not installed (apt-get install chromium)")


@pytest.fixture
def editor(fixed_camera_shot):
    from drawover.editor.session import Session

    s = Session(fixed_camera_shot)
    with serving(s) as (base, _app):
        yield s, base
    s.close()


def open_page(browser, base: str, path: str = "/"):
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(base + path)
    page.wait_for_selector("body[data-ready='1']", timeout=60_000)
    page.errors = errors
    return page


def status_has(page, text: str, timeout: float = 30_000) -> None:
    page.wait_for_function("t => document.querySelector('#status').textContent.includes(t)", arg=text,
                           timeout=timeout)  # fmt: skip


def go_to_frame(page, frame: int) -> None:
    page.fill("#frame", str(frame))
    page.press("#frame", "Enter")
    page.wait_for_function("f => document.querySelector('#add-frame').textContent === String(f)", arg=frame)


def drop_file(page, data: bytes, name: str) -> None:
    """Drag a file from the desktop onto the picture and let go."""
    page.evaluate(
        """([b64, name]) => {
            const bytes = Uint8Array.from(atob(b64), c => c.charCodeAt(0));
            const dt = new DataTransfer();
            dt.items.add(new File([bytes], name, {type: "image/png"}));
            const stage = document.querySelector('#stage');
            stage.dispatchEvent(new DragEvent('dragover', {dataTransfer: dt, bubbles: true}));
            stage.dispatchEvent(new DragEvent('drop', {dataTransfer: dt, bubbles: true}));
        }""",
        [base64.b64encode(data).decode(), name],
    )


def a_drawing(path: Path, size=(320, 240)) -> bytes:
    img = np.full((size[1], size[0], 3), 255, np.uint8)
    img[100:104, 40:280] = 20
    Image.fromarray(img).save(path)
    return path.read_bytes()


def test_a_second_editor_is_read_only_and_says_so(editor, browser, fixed_camera_shot, out_dir):
    from drawover.editor.session import Session

    first, _ = editor
    second = Session(fixed_camera_shot)
    with serving(second) as (base2, _app2):
        page = open_page(browser, base2)
        page.wait_for_selector("#safety-banner:not([hidden])")
        banner = page.locator("#safety-banner").inner_text()
        assert "Read-only" in banner and "open in" in banner and f"process {os.getpid()}" in banner
        assert page.locator("#read-only-badge").is_visible()
        page.screenshot(path=str(out_dir / "read_only.png"))
        # the animator tries to edit anyway: the server refuses and the status line says why
        go_to_frame(page, 50)
        page.evaluate("() => document.querySelector('#add-example').click()")
        status_has(page, "Read-only")
        assert page.locator("#status").get_attribute("class") == "error"
        page.keyboard.press("Control+s")
        page.wait_for_timeout(300)
        assert second.doc == first.doc and not second.dirty
        assert page.errors == []
        page.close()
    second.close()


def test_a_changed_shot_file_is_offered_for_reload_and_asks_before_discarding(editor, browser, fixed_camera_shot,
                                                                               out_dir):  # fmt: skip
    session, base = editor
    page = open_page(browser, base)
    page.locator("[data-testid='example-30']").click()
    page.fill("#after", "3")
    page.press("#after", "Enter")
    page.wait_for_selector("#dirty:not([hidden])")
    data = json.loads(fixed_camera_shot.read_text())
    data["examples"][0]["before"] = 2  # another program saves the shot
    fixed_camera_shot.write_text(json.dumps(data))
    page.wait_for_selector("#safety-banner:not([hidden]) button[data-action='reload']", timeout=10_000)
    assert "changed on disk" in page.locator("#safety-banner").inner_text()
    page.screenshot(path=str(out_dir / "changed_on_disk.png"))
    page.click("#safety-banner button[data-action='reload']")
    page.wait_for_selector("dialog#ask[open]")
    assert "unsaved changes" in page.locator("dialog#ask").inner_text()
    page.screenshot(path=str(out_dir / "reload_asks.png"))
    page.click("dialog#ask button[data-value='reload']")
    status_has(page, "Re-read shot.json")
    assert page.input_value("#before") == "2" and page.input_value("#after") == "12"
    assert session.doc["examples"][0]["before"] == 2 and not session.dirty
    assert page.locator("#safety-banner").is_hidden()
    assert page.errors == []
    page.close()


def test_unsaved_changes_are_offered_after_the_editor_was_killed(fixed_camera_shot, browser, out_dir):

    from .test_server_process import _start

    proc, ed = _start(fixed_camera_shot)
    try:
        assert ed.patch("/api/examples/30", json={"before": 3}).status_code == 200
        state = recovery_dir(fixed_camera_shot) / "state.json"
        deadline = time.time() + 30
        while not state.exists() and time.time() < deadline:  # the autosave, a few seconds after the edit
            time.sleep(0.2)
        assert state.exists()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(20)
    finally:
        if proc.poll() is None:
            proc.kill()
    proc, ed = _start(fixed_camera_shot)  # its lock is stale: the process is gone
    try:
        page = open_page(browser, ed.base, f"/?token={ed.token}")  # the address it printed
        page.wait_for_selector("dialog#ask[open]")
        text = page.locator("dialog#ask").inner_text()
        assert "Recover unsaved changes from" in text
        page.screenshot(path=str(out_dir / "recover.png"))
        page.click("dialog#ask button[data-value='recover']")
        status_has(page, "Recovered the unsaved changes")
        page.wait_for_selector("#dirty:not([hidden])")
        assert "ease 3 in" in page.locator("[data-testid='example-30']").inner_text()
        assert page.errors == []
        page.close()
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=30)
    assert "unsaved changes kept in" in out  # recovered, not saved yet: kept again at the stop


def test_ctrl_c_with_unsaved_changes_keeps_them_says_where_and_the_page_offers_them(fixed_camera_shot, browser):
    """The animator changes an ease in the page and presses Ctrl+C in the terminal at once (before any autosave):
    the terminal says where the changes are kept, the shot file is untouched, and the page opened on the next
    start offers them; recovered, the ease is back."""
    from .test_server_process import _start

    shot_before = fixed_camera_shot.read_bytes()
    proc, ed = _start(fixed_camera_shot)
    try:
        page = open_page(browser, ed.base, f"/?token={ed.token}")
        page.locator("[data-testid='example-30']").click()
        page.wait_for_function("() => document.querySelector('#add-frame').textContent === '30'")
        page.fill("#before", "2")
        page.press("#before", "Enter")
        page.wait_for_selector("#dirty:not([hidden])")
        page.close()
        proc.send_signal(signal.SIGINT)  # Ctrl+C
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    folder = recovery_dir(fixed_camera_shot)
    assert f"unsaved changes kept in {folder}" in out, out
    assert fixed_camera_shot.read_bytes() == shot_before
    proc, ed = _start(fixed_camera_shot)
    try:
        page = open_page(browser, ed.base, f"/?token={ed.token}")
        page.wait_for_selector("dialog#ask[open]")
        page.click("dialog#ask button[data-value='recover']")
        status_has(page, "Recovered the unsaved changes")
        assert "ease 2 in" in page.locator("[data-testid='example-30']").inner_text()
        assert page.errors == []
        page.close()
    finally:
        proc.terminate()
        proc.communicate(timeout=30)


def test_undo_after_recovering_takes_back_the_last_change_made_before_the_kill(fixed_camera_shot, browser):
    """Two ease changes, autosaved, the editor killed; reopened and recovered, Ctrl+Z in the page takes back the
    second change (ease 3 -> the first change's 5), and a second Ctrl+Z the first one (the file's ease again)."""
    from drawover.shot import load_shot

    from .test_server_process import _start

    ease0 = load_shot(fixed_camera_shot).examples[0].before
    proc, ed = _start(fixed_camera_shot)
    try:
        assert ed.patch("/api/examples/30", json={"before": 5}).status_code == 200
        assert ed.patch("/api/examples/30", json={"before": 3}).status_code == 200
        state = recovery_dir(fixed_camera_shot) / "state.json"
        deadline = time.time() + 30
        while time.time() < deadline:  # the autosave of both changes, a few seconds after the last one
            if state.exists() and '"before":3' in state.read_text():
                break
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(20)
    finally:
        if proc.poll() is None:
            proc.kill()
    proc, ed = _start(fixed_camera_shot)
    try:
        page = open_page(browser, ed.base, f"/?token={ed.token}")
        page.wait_for_selector("dialog#ask[open]")
        page.click("dialog#ask button[data-value='recover']")
        status_has(page, "Recovered the unsaved changes")
        item = page.locator("[data-testid='example-30']")
        assert "ease 3 in" in item.inner_text()
        page.locator("#stage").focus()
        page.keyboard.press("Control+z")
        page.wait_for_function("() => document.querySelector(\"[data-testid='example-30']\").innerText"
                               ".includes('ease 5 in')")  # fmt: skip
        page.keyboard.press("Control+z")
        page.wait_for_function("t => document.querySelector(\"[data-testid='example-30']\").innerText.includes(t)",
                               arg=f"ease {ease0} in")  # fmt: skip
        assert page.errors == []
        page.close()
    finally:
        proc.terminate()
        proc.communicate(timeout=30)


def test_a_drawing_dropped_at_frame_10_goes_to_frame_10(editor, browser, tmp_path, out_dir):
    session, base = editor
    page = open_page(browser, base)
    page.locator("[data-testid='example-30']").click()  # frame 30 is selected ...
    go_to_frame(page, 10)  # ... and the animator scrubs to frame 10
    old30 = json.dumps(session.doc["examples"][0], sort_keys=True)
    drop_file(page, a_drawing(tmp_path / "ten.png"), "ten.png")
    status_has(page, "Loaded ten.png as the drawing of frame 10 (a new drawing frame)")
    page.wait_for_selector("[data-testid='example-10']")
    assert "f0010.png (not saved yet)" in page.locator("[data-testid='example-10']").inner_text()
    assert [e["frame"] for e in session.doc["examples"]] == [10, 30, 70]
    assert json.dumps(session.doc["examples"][1], sort_keys=True) == old30  # frame 30 keeps its drawing and anchors
    page.screenshot(path=str(out_dir / "dropped_at_10.png"))
    assert page.errors == []
    page.close()


def test_replacing_a_drawing_that_has_anchors_asks_first(editor, browser, tmp_path, out_dir):
    session, base = editor
    page = open_page(browser, base)
    page.locator("[data-testid='example-30']").click()
    page.wait_for_function("() => document.querySelector('#add-frame').textContent === '30'")
    data = a_drawing(tmp_path / "redo.png")
    drop_file(page, data, "redo.png")
    page.wait_for_selector("dialog#ask[open]")
    assert "12 anchors" in page.locator("dialog#ask").inner_text()
    page.screenshot(path=str(out_dir / "replace_asks.png"))
    page.click("dialog#ask button[data-value='cancel']")
    status_has(page, "Kept the drawing of frame 30")
    assert session.doc["examples"][0]["drawing"] == "drawings/f0030.png" and not session.dirty
    drop_file(page, data, "redo.png")
    page.wait_for_selector("dialog#ask[open]")
    page.click("dialog#ask button[data-value='clear']")
    status_has(page, "removed its 12 anchors")
    assert "0 anchors" in page.locator("[data-testid='example-30']").inner_text()
    assert session.doc["examples"][0]["anchors"] == [] and session.drawing_file(30).read_bytes() == data
    assert session.doc["examples"][0]["drawing"] == "drawings/f0030.png"  # the frame's one file, replaced on Save
    assert page.errors == []
    page.close()


def test_a_drawing_saved_again_on_disk_is_reloaded_with_a_note(editor, browser, fixed_camera_shot):
    session, base = editor
    page = open_page(browser, base)
    page.locator("[data-testid='example-30']").click()
    page.wait_for_selector("#drawing-img:not([hidden])")
    old_url = page.get_attribute("#drawing-img", "src")
    a_drawing(fixed_camera_shot.parent / "drawings" / "f0030.png")  # saved again from the paint program
    status_has(page, "Reloaded f0030.png (frame 30)", timeout=10_000)
    page.wait_for_function("u => document.querySelector('#drawing-img').getAttribute('src') !== u", arg=old_url)
    shown = page.evaluate("""async () => {
        const img = document.querySelector('#drawing-img');
        const r = await fetch(img.src); return Array.from(new Uint8Array(await r.arrayBuffer()));
    }""")  # fmt: skip
    assert bytes(shown) == (fixed_camera_shot.parent / "drawings" / "f0030.png").read_bytes()
    assert page.errors == []
    page.close()
