"""In a real headless Chromium: the page opened at the printed address works (its requests and ``<img>`` frames
carry the token cookie), opened without it says which address to open, and a page of another origin in the
same browser (the cookie is there) cannot change the shot."""

from __future__ import annotations

import contextlib
import functools
import hashlib
import http.server
import json
import threading

import pytest

from tests.editor.conftest import CHROMIUM, serving

pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason="Chromium is not installed (apt-get install chromium)")

TOKEN = "browser-test-token-0123456789abcdefghijklmnopq"


@pytest.fixture
def editor(fixed_camera_shot):
    from drawover.editor.session import Session

    s = Session(fixed_camera_shot)
    with serving(s, token=TOKEN) as (base, _app):
        yield s, base
    s.close()


def _ready(page) -> None:
    page.wait_for_selector("body[data-ready='1']", timeout=60_000)


def test_the_page_at_the_printed_address_works_and_keeps_the_token_from_scripts(editor, browser):
    s, base = editor
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{base}/?token={TOKEN}")
    _ready(page)
    page.wait_for_function("() => document.querySelector('#frame-img').naturalWidth > 0")  # an <img> frame
    assert page.evaluate("() => document.querySelector('#frame-img').naturalWidth") == s.camera.width
    assert TOKEN not in page.evaluate("() => document.cookie")  # HttpOnly: no script of the page can read it
    assert page.evaluate("async () => (await fetch('/api/state')).status") == 200
    assert page.locator("#no-access").is_hidden() and errors == []
    page.close()


def test_the_page_without_the_token_says_which_address_to_open(editor, browser):
    s, base = editor
    page = browser.new_page()
    page.goto(f"{base}/")
    page.wait_for_selector("#no-access:not([hidden])", timeout=30_000)
    text = page.locator("#no-access").inner_text()
    assert "open the address the editor printed" in text and "?token=" in text
    assert page.get_attribute("body", "data-ready") is None
    page.close()


EVIL = """<!doctype html><html><body><form id="f" method="POST" enctype="multipart/form-data"
 action="EDITOR/api/examples/30/drawing"><input name="name" value="evil.png"></form><script>
const E = "EDITOR";
window.result = {};
(async () => {
  const tries = [
    ["save", () => fetch(E + "/api/save?force=1", {method: "POST", mode: "no-cors", credentials: "include"})],
    ["add", () => fetch(E + "/api/examples", {method: "POST", mode: "no-cors", credentials: "include",
                                              headers: {"content-type": "text/plain"}, body: '{"frame": 40}'})],
    ["json", () => fetch(E + "/api/examples", {method: "POST", credentials: "include",
                                               headers: {"content-type": "application/json"}, body: '{"frame": 41}'})],
    ["undo", () => fetch(E + "/api/undo", {method: "POST", mode: "no-cors", credentials: "include"})],
    ["read", async () => (await fetch(E + "/api/state", {credentials: "include"})).text()],
  ];
  for (const [name, f] of tries) {
    try { const r = await f(); window.result[name] = typeof r === "string" ? r : "sent"; }
    catch (e) { window.result[name] = "blocked"; }
  }
  window.result.done = true;
})();
</script></body></html>"""


@contextlib.contextmanager
def _evil_site(folder, editor_base: str):
    (folder / "evil.html").write_text(EVIL.replace("EDITOR", editor_base))

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

    handler = functools.partial(Quiet, directory=str(folder))
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    try:
        yield f"http://127.0.0.1:{srv.server_address[1]}"
    finally:
        srv.shutdown()
        th.join(5)


def _disk(folder) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*"))
            if p.is_file()}  # fmt: skip


@pytest.mark.parametrize("evil_host", ["127.0.0.1", "localhost"])
def test_a_page_of_another_origin_in_the_same_browser_cannot_change_the_shot(editor, browser, fixed_camera_shot,
                                                                             tmp_path, evil_host):  # fmt: skip
    s, base = editor
    folder = fixed_camera_shot.parent
    ctx = browser.new_context()
    page = ctx.new_page()
    page.goto(f"{base}/?token={TOKEN}")  # the user has the editor open: the browser holds its cookie
    _ready(page)
    assert ctx.cookies()[0]["httpOnly"] and ctx.cookies()[0]["sameSite"] == "Strict"
    s.set_range(30, 2, 2)  # an unsaved change a forced save would write, and something to undo
    before, on_disk = json.dumps(s.doc, sort_keys=True), _disk(folder)
    site_dir = tmp_path / "site"
    site_dir.mkdir()
    with _evil_site(site_dir, base) as site:
        evil = ctx.new_page()
        evil.goto(site.replace("127.0.0.1", evil_host) + "/evil.html")
        evil.wait_for_function("() => window.result && window.result.done", timeout=30_000)
        result = evil.evaluate("() => window.result")
        with evil.expect_navigation():
            evil.evaluate("() => document.getElementById('f').submit()")  # a cross-site multipart form post
        body = evil.content()
    assert result["read"] == "blocked" and result["json"] == "blocked"  # no reading, no JSON without asking
    assert "another page" in body or "token" in body  # the form's answer: refused
    assert json.dumps(s.doc, sort_keys=True) == before
    assert _disk(folder) == on_disk and not list(folder.rglob("evil*"))
    assert page.evaluate("async () => (await fetch('/api/save', {method: 'POST'})).status") == 200  # its own page
    assert _disk(folder) != on_disk
    ctx.close()
