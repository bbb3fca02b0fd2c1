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
