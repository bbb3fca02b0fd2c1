"""The causes of the HTTP 500s and leftovers issue 14 found, one test each: a 4xx naming the field (or a clean
507 for a full disk), the port free after a crash, no upload folders left behind."""

from __future__ import annotations

import errno
import io
import json
import os
import socket
import subprocess
import sys
import warnings

import numpy as np
import pytest
from PIL import Image

from drawover.editor.server import create_app, probe_port
from drawover.editor.session import Session
from drawover.editor.uploads import PREFIX, remove_stale_folders

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note about httpx2
    from fastapi.testclient import TestClient

W, H = 320, 240


@pytest.fixture
def editor(fixed_camera_shot):
    s = Session(fixed_camera_shot)
    with TestClient(create_app(s), raise_server_exceptions=True) as c:
        yield s, c
    s.close()


def png_bytes() -> bytes:
    img = np.full((H, W, 3), 255, np.uint8)
    img[100:104, 40:280] = 20
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def raw(c, method: str, path: str, text: str):
    """Send ``text`` as the JSON body as it is (NaN, 400-digit integers: what json.dumps would not write)."""
    return c.request(method, path, content=text.encode(), headers={"content-type": "application/json"})


BAD_POINTS = ['"ab"', '["a", 1]', "[true, 1]", '{"a": 1}', "[1, 2, 3]", "[NaN, 1]", "[1e999, 1]",
              "[1" + "0" * 400 + ", 1]", "null", "[[1, 2]]"]  # fmt: skip


@pytest.mark.parametrize("value", BAD_POINTS)
def test_a_point_that_is_not_two_numbers_is_refused_naming_it(editor, value):
    s, c = editor
    before = s.version
    anchors = "/api/examples/30/anchors"
    cases = [("POST", "/api/examples/30/snap", f'{{"xy": {value}}}', "the click"),
             ("POST", "/api/examples/30/snap", f'{{"xy": {value}, "side": "ink"}}', "the click"),
             ("POST", anchors, f'{{"mesh_xy": {value}, "xy": [100, 100]}}', "the point on the rendering"),
             ("POST", anchors, f'{{"mesh_xy": [100, 100], "xy": {value}}}', "the point on the drawing"),
             ("PATCH", "/api/examples/30/anchors/0", f'{{"xy": {value}}}', "the dragged end"),
             ("PATCH", "/api/examples/30/anchors/0", f'{{"mesh_xy": {value}}}', "the dragged end"),
             ("POST", "/api/examples/30/pose", f'{{"op": "ik", "joint": "hand_L", "target": {value}}}', "target"),
             ("POST", "/api/examples/30/pose", f'{{"op": "root", "delta": {value}}}', "delta")]  # fmt: skip
    for method, path, body, field in cases:
        if value == "null" and field in ("the dragged end", "delta"):
            continue  # no value there means "not moved": taken
        r = raw(c, method, path, body)
        assert r.status_code == 422, (path, body, r.text)
        assert r.json()["error"].startswith(f"{field} must be [") and "pixels" in r.json()["error"], r.text
    assert s.version == before


def test_a_good_point_is_taken(editor):
    s, c = editor
    assert raw(c, "POST", "/api/examples/30/snap", '{"xy": [104, 95], "side": "ink"}').status_code == 200
    assert raw(c, "POST", "/api/examples/30/pose", '{"op": "root", "delta": [3, -2]}').status_code == 200
    r = raw(c, "POST", "/api/examples/30/pose", '{"op": "ik", "joint": "hand_L", "target": [200, 90]}')
    assert r.status_code == 200
    assert s.version == 2


@pytest.mark.parametrize("angles", ['"ab"', "[1, 2, 3]", '{"view": "x"}', '{"right": NaN}', '{"up": true}',
                                    '{"view": 1' + "0" * 400 + "}", '{"view": 1e999}', '{"view": 1e300}'])  # fmt: skip
def test_angles_that_are_not_numbers_are_refused_naming_them(editor, angles):
    s, c = editor
    r = raw(c, "POST", "/api/examples/30/pose", f'{{"op": "rotate", "joint": "forearm_L", "angles": {angles}}}')
    assert r.status_code == 422 and r.json()["error"].startswith("angles must be"), r.text
    assert s.version == 0
    r = raw(c, "POST", "/api/examples/30/pose", '{"op": "rotate", "joint": "forearm_L", "angles": {"view": 0.3}}')
    assert r.status_code == 200 and s.version == 1


@pytest.mark.parametrize("name", ["a" * 300 + ".png", "é" * 120 + ".png", "a\x00b.png", "a\nb.png"])
def test_an_upload_name_too_long_or_with_control_characters_is_refused(editor, fixed_camera_shot, name):
    s, c = editor
    before = sorted(os.listdir(fixed_camera_shot.parent / "drawings"))
    doc = json.dumps(s.doc, sort_keys=True)
    for path in ("/api/examples/30/drawing", "/api/frames/50/drawing"):
        r = c.post(path, files={"file": ("d.png", png_bytes(), "image/png")}, data={"name": name})
        assert r.status_code == 400 and r.json()["error"].startswith("drawing name "), r.text
        assert "at most 200 bytes" in r.json()["error"]
    assert json.dumps(s.doc, sort_keys=True) == doc and not s.history.can_undo and not s.pending
    r = c.post("/api/examples/30/drawing", files={"file": ("d.png", png_bytes(), "image/png")},
               data={"name": "é" * 90 + ".png"})  # fmt: skip
    assert r.status_code == 200 and r.json()["drawing"] == "drawings/" + "é" * 90 + ".png"
    c.post("/api/save")
    assert sorted(os.listdir(fixed_camera_shot.parent / "drawings")) == sorted(before + ["é" * 90 + ".png"])


def test_json_nested_thousands_deep_is_refused(editor):
    s, c = editor
    r = raw(c, "POST", "/api/examples", "[" * 100_000 + "]" * 100_000)
    assert r.status_code == 400 and "not valid JSON" in r.json()["error"]


def test_a_save_on_a_full_disk_answers_507_and_keeps_the_shot(editor, fixed_camera_shot, monkeypatch):
    import drawover.io.files as files

    s, c = editor
    folder = fixed_camera_shot.parent
    assert c.post("/api/examples/30/drawing", files={"file": ("n.png", png_bytes(), "image/png")}).status_code == 200
    assert c.patch("/api/examples/70", json={"before": 2}).status_code == 200
    old = fixed_camera_shot.read_bytes()
    listing = sorted(os.listdir(folder)), sorted(os.listdir(folder / "drawings"))
    real_replace = files.os.replace

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(files.os, "replace", full)
    r = c.post("/api/save")
    assert r.status_code == 507, r.text
    msg = r.json()["error"]
    assert "No space left on device" in msg and "shot.json on disk is unchanged" in msg and "free some disk" in msg
    assert str(folder / "drawings") in msg  # the first file it could not write: the new drawing
    assert fixed_camera_shot.read_bytes() == old
    assert (sorted(os.listdir(folder)), sorted(os.listdir(folder / "drawings"))) == listing  # no .part left
    assert s.dirty and s.pending  # the changes are still there to save
    monkeypatch.setattr(files.os, "replace", real_replace)
    assert c.post("/api/save").status_code == 200 and fixed_camera_shot.read_bytes() != old


def test_an_upload_that_cannot_be_kept_answers_507(editor, monkeypatch):
    from pathlib import Path

    s, c = editor

    def full(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", full)
    r = c.post("/api/examples/30/drawing", files={"file": ("n.png", png_bytes(), "image/png")})
    assert r.status_code == 507 and "could not keep the upload" in r.json()["error"] and "nothing changed" in r.text
    assert s.version == 0 and not s.pending


def test_a_port_left_in_time_wait_by_a_killed_editor_is_free(fixed_camera_shot):
    """The connections of a server that was stopped wait in TIME_WAIT for a minute; the port is free for another."""
    listener = socket.socket()
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn's
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    port = listener.getsockname()[1]
    client = socket.create_connection(("127.0.0.1", port))
    conn, _ = listener.accept()
    conn.close()  # the server side closes first: its end waits in TIME_WAIT
    client.recv(1)
    client.close()
    listener.close()
    plain = socket.socket()
    try:
        with pytest.raises(OSError) as e:  # negative control: without SO_REUSEADDR the port looks taken
            plain.bind(("127.0.0.1", port))
        assert e.value.errno == errno.EADDRINUSE
    finally:
        plain.close()
    probe_port("127.0.0.1", port)  # the editor's probe: free
    with socket.socket() as taken:  # a port another program listens on is still refused
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        with pytest.raises(OSError):
            probe_port("127.0.0.1", taken.getsockname()[1])


def test_upload_folders_of_editors_that_are_gone_are_removed(tmp_path, fixed_camera_shot):
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = int(gone.stdout)
    stale = tmp_path / f"{PREFIX}{dead}-abc"
    live = tmp_path / f"{PREFIX}{os.getpid()}-def"
    other = tmp_path / "drawover-editor-notapid"
    for d in (stale, live, other):
        d.mkdir()
        (d / "0_1.png").write_bytes(b"x")
    assert remove_stale_folders(tmp_path) == 1
    assert not stale.exists() and live.exists() and other.exists()
    s = Session(fixed_camera_shot)  # the session's own folder is named after this process, and goes at close
    own = s._pending_dir.path
    assert own.name.startswith(f"{PREFIX}{os.getpid()}-") and own.is_dir()
    s.close()
    assert not own.exists()
