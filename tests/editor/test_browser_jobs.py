"""Never waiting blind, and saying what the server did, in a real headless Chromium: one behaviour per test.

Each test is a user's steps on the demo shot. Where a behaviour is about a wait, the server is made slow on
purpose (the step sleeps), so the test does not depend on this machine's speed. Screenshots go to the test's
``out`` folder.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from tests.editor.conftest import CHROMIUM, serving
from tests.editor.test_browser import _line_points

pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason="Chromium is not installed (apt-get install chromium)")

F = 30


@pytest.fixture
def served(demo_shot):
    """The editor on the demo shot, served in a thread: ``(session, base URL, app)``."""
    from drawover.editor.session import Session

    session = Session(demo_shot)
    with serving(session) as (url, app):
        yield session, url, app
    session.close()


class User:
    """The page as the animator sees it: clicks in image pixels, the status line, screenshots."""

    def __init__(self, browser, session, base: str, out_dir, ready: bool = True) -> None:
        self.session, self.out_dir = session, out_dir
        self.page = browser.new_page(viewport={"width": 1280, "height": 800})
        self.errors: list[str] = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(base + "/")
        if ready:
            self.page.wait_for_selector("body[data-ready='1']", timeout=120_000)

    def at(self, xy) -> tuple[float, float]:
        box = self.page.locator("#stage").bounding_box()
        W, H = self.session.camera.width, self.session.camera.height
        return box["x"] + xy[0] / W * box["width"], box["y"] + xy[1] / H * box["height"]

    def status(self) -> tuple[str, str]:
        el = self.page.locator("#status")
        return el.text_content(), el.get_attribute("class") or ""

    def wait_status(self, text: str, timeout: float = 60_000) -> None:
        self.page.wait_for_function("t => document.querySelector('#status').textContent.includes(t)", arg=text,
                                    timeout=timeout)  # fmt: skip

    def shot(self, name: str) -> None:
        self.page.screenshot(path=str(self.out_dir / f"{name}.png"))

    def anchors(self) -> int:
        return int(self.page.locator("#anchor-count").text_content())

    def drag(self, a, b, steps: int = 6) -> None:
        self.page.mouse.move(*self.at(a))
        self.page.mouse.down()
        for t in np.linspace(0, 1, steps)[1:]:
            self.page.mouse.move(*self.at(np.asarray(a) + t * (np.asarray(b) - np.asarray(a))))
        self.page.mouse.up()


def _slow(monkeypatch, session, name: str, seconds: float) -> list[float]:
    """Make ``session.name`` take ``seconds`` longer; returns the times each call ended."""
    real = getattr(session, name)
    ended: list[float] = []

    def slow(*args, **kw):
        time.sleep(seconds)
        try:
            return real(*args, **kw)
        finally:
            ended.append(time.time())

    monkeypatch.setattr(session, name, slow)
    return ended


def _free_line_point(session) -> np.ndarray:
    pts = _line_points(session, F)
    taken = np.array([a["xy"] for a in session.doc["examples"][0]["anchors"]])
    far = pts[np.min(np.linalg.norm(pts[:, None] - taken[None], axis=2), axis=1) > 15]
    return far[len(far) // 2]


def test_two_quick_clicks_during_a_wait_make_one_anchor(served, browser, out_dir, monkeypatch):
    session, base, app = served
    u = User(browser, session, base, out_dir)
    u.page.keyboard.press("3")
    u.page.wait_for_selector("#overlay .anchor-mesh")
    n = u.anchors()
    _slow(monkeypatch, session, "snap_mesh", 1.0)  # the server is busy: the line click waits a second
    p = _free_line_point(session)
    u.page.mouse.click(*u.at(p))
    u.page.mouse.click(*u.at(p + [4.0, 3.0]))  # the ink end, while the first still waits
    u.wait_status("placed")
    assert u.anchors() == n + 1
    a = session.doc["examples"][0]["anchors"][-1]
    mesh_at = np.array(session.anchors_view(F, curves=False)["anchors"][-1]["mesh_at"])
    assert np.linalg.norm(mesh_at - p) < 2.0  # the first click is the mesh end ...
    assert session._ink(F).on_ink(a["xy"])  # ... the second the ink end, snapped to the ink
    u.shot("two_quick_clicks")
    assert not u.errors


def test_the_second_click_of_an_anchor_on_a_dot_is_its_ink_end(served, browser, out_dir):
    session, base, app = served
    u = User(browser, session, base, out_dir)
    u.page.keyboard.press("3")
    u.page.wait_for_selector("#overlay .anchor-mesh")
    n = u.anchors()
    target = np.array(session.doc["examples"][0]["anchors"][4]["xy"])  # an existing anchor's blue dot
    u.page.mouse.click(*u.at(_free_line_point(session)))
    u.page.mouse.click(*u.at(target))
    u.wait_status("placed")
    assert u.anchors() == n + 1 and "selected" not in u.status()[0]
    assert np.linalg.norm(np.array(session.doc["examples"][0]["anchors"][-1]["xy"]) - target) < 3.0


def test_a_click_shows_its_dot_before_the_server_answers(served, browser, out_dir, monkeypatch):
    session, base, app = served
    u = User(browser, session, base, out_dir)
    u.page.keyboard.press("3")
    u.page.wait_for_selector("#overlay .anchor-mesh")
    ended = _slow(monkeypatch, session, "snap_mesh", 1.5)
    p = _free_line_point(session)
    u.page.mouse.click(*u.at(p))
    u.page.wait_for_selector("[data-testid='provisional-mesh']", timeout=1000)
    assert ended == []  # shown while the server is still snapping it
    cx = float(u.page.locator("[data-testid='provisional-mesh']").get_attribute("cx"))
    assert abs(cx - p[0]) < 1.5  # where the click was
    u.shot("dot_before_the_server")
    u.page.wait_for_selector("#overlay .pending", timeout=10_000)  # then the snapped one replaces it
    assert u.page.locator("[data-testid='provisional-mesh']").count() == 0


def test_a_slow_preview_shows_what_it_is_doing_and_dims_the_old_picture(served, browser, out_dir, monkeypatch):
    session, base, app = served
    u = User(browser, session, base, out_dir)
    _slow(monkeypatch, session, "preview_png", 2.0)
    u.page.keyboard.press("4")
    u.page.wait_for_selector("#busy:not([hidden])", timeout=2000)
    u.page.wait_for_function("document.querySelector('#busy .busy-time').textContent.startsWith('1.')",
                             timeout=3000)  # fmt: skip
    label = u.page.locator("#busy .busy-label").text_content()
    assert "drawing" in label.lower()
    assert "stale" in u.page.locator("#stage").get_attribute("class")
    assert "coming" in u.page.locator("#view-caption").text_content()
    u.shot("busy_preview")
    u.page.wait_for_selector("#busy", state="hidden", timeout=20_000)
    assert "stale" not in (u.page.locator("#stage").get_attribute("class") or "")
    assert "stylized to the drawing" in u.page.locator("#view-caption").text_content()


def test_dragging_an_anchor_off_the_picture_shows_the_refusal(served, browser, out_dir):
    session, base, app = served
    u = User(browser, session, base, out_dir)
    u.page.keyboard.press("3")
    u.page.wait_for_selector("#overlay .anchor-ink")
    before = [dict(a) for a in session.doc["examples"][0]["anchors"]]
    start = np.array(before[0]["xy"])
    W = session.camera.width
    u.drag(start, [W + 60, start[1]])
    u.wait_status("outside")
    text, kind = u.status()
    assert kind == "error" and "moved" not in text.lower()
    assert session.doc["examples"][0]["anchors"] == before
    dot = u.page.locator("#overlay .anchor-ink[data-anchor='0']")
    u.page.wait_for_function(f"Math.abs(document.querySelector(\"#overlay .anchor-ink[data-anchor='0']\")"
                             f".getAttribute('cx') - {start[0]}) < 0.01")  # fmt: skip
    assert abs(float(dot.get_attribute("cy")) - start[1]) < 0.01  # the dot is back where the server has it
    u.shot("refused_drag")


def test_dragging_a_dot_that_snaps_back_says_it_did_not_change(served, browser, out_dir):
    session, base, app = served
    u = User(browser, session, base, out_dir)
    u.page.keyboard.press("3")
    u.page.wait_for_selector("#overlay .anchor-ink")
    a = np.array(session.doc["examples"][0]["anchors"][0]["xy"])
    u.drag(a, a + [-20, 14])  # first a real move (the negative control)
    u.wait_status("moved (snapped to the ink)")
    placed = np.array(session.doc["examples"][0]["anchors"][0]["xy"])
    v = session.version
    u.drag(placed, placed + [0.4, 0.2], steps=3)  # a fraction of a pixel: it snaps to the same ink
    u.wait_status("did not change")
    assert session.version == v and "ok" not in u.status()[1]


def test_play_stylized_range_plays_the_whole_range_on_its_first_press(served, browser, out_dir):
    session, base, app = served
    u = User(browser, session, base, out_dir)
    ex = session.doc["examples"][0]
    u.page.keyboard.press("4")
    u.page.wait_for_selector("#play-range")
    u.page.evaluate("""() => { window.__shown = new Set();
      new MutationObserver(() => window.__shown.add(document.querySelector('#frame-img').src))
        .observe(document.querySelector('#frame-img'), { attributes: true, attributeFilter: ['src'] }); }""")
    u.page.click("#play-range")  # the first press: the drawings of the whole shot are solved first
    u.page.wait_for_function("document.querySelector('#play').textContent.includes('Pause')")
    u.page.wait_for_function("document.querySelector('#play').textContent.includes('Play')", timeout=180_000)
    shown = u.page.evaluate("[...window.__shown].filter(s => s.includes('mode=stylized'))")
    frames = {int(s.split("frame=")[1].split("&")[0]) for s in shown}
    lo, hi = ex["frame"] - ex["before"], ex["frame"] + ex["after"]
    assert frames <= set(range(lo, hi + 1))
    assert frames == set(range(lo, hi + 1)), sorted(frames)  # every frame of the range, not one frame and stop


def test_esc_during_a_fit_cancels_it_and_the_pose_stays(served, browser, out_dir, monkeypatch, partial_fit):
    import drawover.stylize.pose_fit as pose_fit

    session, base, app = served
    fake = pose_fit.fit_pose

    def slow_fit(*args, **kw):
        time.sleep(3.0)
        return fake(*args, **kw)

    monkeypatch.setattr(pose_fit, "fit_pose", slow_fit)
    pose = session.doc["examples"][0].get("pose")
    u = User(browser, session, base, out_dir)
    u.page.keyboard.press("2")
    u.page.wait_for_selector("[data-testid='joint-foot_L']")
    u.page.click("#fit-pose")
    u.wait_status("Esc cancels")
    u.page.wait_for_selector("#busy:not([hidden])")
    assert "fitting" in u.page.locator("#busy .busy-label").text_content().lower()
    u.page.keyboard.press("Escape")
    u.wait_status("Fit cancelled")
    u.page.wait_for_timeout(3500)  # the fit's own work ends meanwhile: it must not write its pose
    assert session.doc["examples"][0].get("pose") == pose and session.fitting is None
    assert not session.history.can_undo and "Fit cancelled" in u.status()[0]


def test_first_launch_shows_its_progress_instead_of_a_broken_picture(served, browser, out_dir, monkeypatch):
    from drawover.editor.warmup import Warmup

    session, base, app = served
    app_warmup = app.state.warmup
    assert isinstance(app_warmup, Warmup)
    app_warmup.steps = [(label, _slowed(step, 1.0)) for label, step in app_warmup.steps]
    app_warmup.start()
    u = User(browser, session, base, out_dir, ready=False)
    u.page.wait_for_selector("#preparing:not([hidden])", timeout=5000)
    u.page.wait_for_function("document.querySelector('#prep-step').textContent.includes('step 2/')", timeout=10_000)
    img = u.page.locator("#frame-img")
    assert img.get_attribute("src") is None and not img.is_visible()  # no broken image meanwhile
    u.shot("first_launch")
    u.page.wait_for_selector("body[data-ready='1']", timeout=120_000)
    assert u.page.locator("#preparing").is_hidden()
    assert u.page.evaluate("document.querySelector('#frame-img').naturalWidth") == session.camera.width
    assert app_warmup.status()["state"] == "done"


def _slowed(step, seconds: float):
    def run():
        time.sleep(seconds)
        return step()

    return run
