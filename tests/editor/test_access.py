"""Only this computer's browser, at the printed address, may drive the editor: DNS rebinding and cross-site
requests are refused and change nothing."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from drawover.editor.access import add_access_checks, allowed_hosts
from drawover.editor.server import create_app
from drawover.editor.session import Session

PORT = 8765
BASE = f"http://127.0.0.1:{PORT}"


@pytest.fixture
def guarded(fixed_camera_shot):
    s = Session(fixed_camera_shot)
    app = create_app(s)
    add_access_checks(app, allowed_hosts("127.0.0.1", PORT))
    with TestClient(app, base_url=BASE) as c:
        yield s, c
    app.state.jobs.shutdown()
    s.close()


def _unchanged(s: Session, before: str, folder) -> None:
    assert json.dumps(s.doc, sort_keys=True) == before and not s.history.can_undo
    assert not list(folder.glob("*.recovery"))


def test_the_editors_own_page_is_answered(guarded):
    s, c = guarded
    assert c.get("/api/state").status_code == 200
    for host in (f"localhost:{PORT}", f"[::1]:{PORT}"):
        assert c.get("/api/state", headers={"host": host}).status_code == 200
    r = c.patch("/api/examples/30", json={"before": 3}, headers={"origin": BASE})
    assert r.status_code == 200 and s.doc["examples"][0]["before"] == 3


@pytest.mark.parametrize("host", ["evil.example:8765", "127.0.0.1.nip.io:8765", "127.0.0.1:9999", ""])
def test_a_rebound_host_is_refused(guarded, fixed_camera_shot, host):
    s, c = guarded
    before = json.dumps(s.doc, sort_keys=True)
    for r in (c.get("/api/state", headers={"host": host}),
              c.get("/api/export/files/stylized.glb", headers={"host": host}),
              c.patch("/api/examples/30", json={"before": 3}, headers={"host": host})):  # fmt: skip
        assert r.status_code == 403 and "answers only at http://127.0.0.1:8765/" in r.json()["error"]
    _unchanged(s, before, fixed_camera_shot.parent)


def test_a_request_from_another_page_is_refused(guarded, fixed_camera_shot):
    s, c = guarded
    before = json.dumps(s.doc, sort_keys=True)
    for origin in ("http://evil.example", "null", "http://127.0.0.1:9999"):
        r = c.patch("/api/examples/30", json={"before": 3}, headers={"origin": origin})
        assert r.status_code == 403 and "another page" in r.json()["error"]
        assert c.post("/api/save", headers={"origin": origin}).status_code == 403
    _unchanged(s, before, fixed_camera_shot.parent)


def test_a_form_body_is_refused(guarded, fixed_camera_shot):
    """What a cross-site form can send without asking first: text/plain or a urlencoded form."""
    s, c = guarded
    before = json.dumps(s.doc, sort_keys=True)
    r = c.post("/api/examples", content=b'{"frame": 40}', headers={"content-type": "text/plain"})
    assert r.status_code == 415 and "send JSON" in r.json()["error"]
    r = c.post("/api/examples", content=b"frame=40", headers={"content-type": "application/x-www-form-urlencoded"})
    assert r.status_code == 415
    _unchanged(s, before, fixed_camera_shot.parent)
    assert c.post("/api/examples", json={"frame": 40}).status_code == 200  # the same as JSON: taken


def test_a_linked_drawings_folder_cannot_take_an_upload_outside_the_shot(guarded, fixed_camera_shot, tmp_path):
    import io

    import numpy as np
    from PIL import Image

    s, c = guarded
    folder = fixed_camera_shot.parent
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    moved = folder / "drawings_real"
    (folder / "drawings").rename(moved)
    (folder / "drawings").symlink_to(outside, target_is_directory=True)
    buf = io.BytesIO()
    Image.fromarray(np.zeros((s.camera.height, s.camera.width, 4), np.uint8)).save(buf, format="PNG")
    r = c.post("/api/examples/30/drawing", files={"file": ("new.png", buf.getvalue(), "image/png")},
               data={"name": "new.png"})  # fmt: skip
    assert r.status_code == 400 and "leaves the shot folder" in r.json()["error"]
    c.post("/api/save")
    assert not list(outside.iterdir())


# ----------------------------------------------------------------------------------------------- the session token

TOKEN = "a-session-token-for-the-tests-0123456789abcdef"


def _api_routes(app) -> list[tuple[str, str]]:
    """(method, path) of every API route of ``app``, its path parameters filled with values no example has."""
    import re

    fill = {"frame": "99999", "index": "0", "job_id": "12345", "name": "nothing.txt"}
    out = []
    for route in app.routes:
        path = getattr(route, "path", "")
        if not path.startswith("/api/"):
            continue
        concrete = re.sub(r"\{(\w+)(:\w+)?\}", lambda m: fill[m.group(1)], path)
        out += [(m, concrete) for m in sorted(route.methods - {"HEAD"})]
    return out


def test_every_api_route_asks_for_the_token(fixed_camera_shot):
    """Without the token (or with another) every /api/ route is refused and nothing changes; with it, each is
    answered by the route itself (a missing example or a bad parameter, never the token refusal)."""
    s = Session(fixed_camera_shot)
    app = create_app(s, TOKEN, allowed_hosts("127.0.0.1", PORT))
    folder = fixed_camera_shot.parent
    routes = _api_routes(app)
    assert len(routes) >= 30 and ("POST", "/api/save") in routes and ("GET", "/api/openapi.json") in routes
    before = json.dumps(s.doc, sort_keys=True)
    files = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    with TestClient(app, base_url=BASE) as c:
        for method, path in routes:
            for headers, params in (({}, {}), ({"X-Drawover-Token": "nope"}, {}), ({}, {"token": TOKEN[:-1]}),
                                    ({"cookie": f"drawover-token-{PORT}=nope"}, {})):  # fmt: skip
                r = c.request(method, path, headers=headers, params=params)
                assert r.status_code == 403 and r.json()["token"] is True, (method, path, r.text)
                assert "open the address the editor printed" in r.json()["error"]
        _unchanged(s, before, folder)
        assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == files
        s.add_example(40)  # no drawing there: Export answers 409 at once instead of starting
        for method, path in routes:
            for how in ({"headers": {"X-Drawover-Token": TOKEN}}, {"params": {"token": TOKEN}},
                        {"headers": {"cookie": f"drawover-token-{PORT}={TOKEN}"}}):  # fmt: skip
                r = c.request(method, path, **how)
                assert r.status_code < 500, (method, path, r.text)
                assert r.status_code != 403 or "token" not in r.json(), (method, path, r.text)
    app.state.jobs.shutdown()
    s.close()


def test_the_page_loads_without_the_token_and_gets_it_at_the_printed_address(fixed_camera_shot):
    s = Session(fixed_camera_shot)
    app = create_app(s, TOKEN, allowed_hosts("127.0.0.1", PORT))
    with TestClient(app, base_url=BASE) as c:
        r = c.get("/")  # the page and its scripts: no token needed (it then says which address to open)
        assert r.status_code == 200 and "set-cookie" not in r.headers
        assert c.get("/static/app.js").status_code == 200
        assert "set-cookie" not in c.get("/", params={"token": "wrong"}).headers
        assert c.get("/api/state").status_code == 403  # no cookie was set
        r = c.get("/", params={"token": TOKEN})
        cookie = r.headers["set-cookie"].lower()
        assert f"drawover-token-{PORT}={TOKEN}".lower() in cookie and "httponly" in cookie
        assert "samesite=strict" in cookie and "path=/" in cookie
        assert c.get("/api/state").status_code == 200  # the client keeps the cookie, as the browser does
        assert c.get("/api/frame.png", params={"frame": 30}).status_code == 200  # what an <img> asks
    app.state.jobs.shutdown()
    s.close()


def test_create_app_without_a_token_asks_for_none(fixed_camera_shot):
    """In-process tests and benchmarks make the app without a token: nothing is asked for."""
    s = Session(fixed_camera_shot)
    with TestClient(create_app(s)) as c:
        assert c.get("/api/state").status_code == 200
    s.close()
