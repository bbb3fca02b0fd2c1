"""Each attack of issue 14's "Security of the editor" is refused (403/413/a clear error) and changes nothing on disk.

The app is made as ``drawover edit`` makes it: the session token asked for, only 127.0.0.1:8765 answered. What
is on disk (every file of the shot folder and its bytes) is compared before and after each attack.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import struct
import warnings
import zlib

import numpy as np
import pytest
from PIL import Image

from drawover.editor.access import allowed_hosts
from drawover.editor.server import create_app
from drawover.editor.session import Session

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note about httpx2
    from fastapi.testclient import TestClient

PORT = 8765
BASE = f"http://127.0.0.1:{PORT}"
TOKEN = "t0ken-of-this-session-only-0123456789abcdefgh"
OK = {"X-Drawover-Token": TOKEN}
W, H = 320, 240


def disk(folder) -> dict[str, str]:
    """Every file and folder under ``folder``, files with a hash of their bytes."""
    out = {}
    for p in sorted(folder.rglob("*")):
        out[str(p.relative_to(folder))] = hashlib.sha1(p.read_bytes()).hexdigest() if p.is_file() else "dir"
    return out


def png_bytes(size=(W, H)) -> bytes:
    img = np.full((size[1], size[0], 3), 255, np.uint8)
    img[100:104, 40:280] = 20
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


@pytest.fixture
def editor(fixed_camera_shot):
    s = Session(fixed_camera_shot)
    app = create_app(s, TOKEN, allowed_hosts("127.0.0.1", PORT))
    with TestClient(app, base_url=BASE) as c:
        yield s, c
    app.state.jobs.shutdown()
    s.close()


def _unchanged(s: Session, doc_before: str, folder, disk_before: dict[str, str]) -> None:
    assert json.dumps(s.doc, sort_keys=True) == doc_before and not s.history.can_undo
    assert disk(folder) == disk_before


# ----------------------------------------------------------------------------------------------- DNS rebinding


@pytest.mark.parametrize("host", ["evil.example:8765", "127.0.0.1.nip.io:8765", "evil.example"])
def test_a_rebound_host_reads_nothing(editor, fixed_camera_shot, host):
    """A page whose name was made to resolve to 127.0.0.1 cannot download the state, the frames or the export."""
    s, c = editor
    folder = fixed_camera_shot.parent
    before, on_disk = json.dumps(s.doc, sort_keys=True), disk(folder)
    for path in ("/api/state", "/api/frame.png?frame=30", "/api/examples/30/drawing", "/api/export/files/stylized.glb"):
        for headers in ({"host": host}, {"host": host, **OK}):  # even with the token (it could not know it)
            r = c.get(path, headers=headers)
            assert r.status_code == 403 and "answers only at http://127.0.0.1:8765/" in r.json()["error"], path
    _unchanged(s, before, folder, on_disk)
    assert c.get("/api/state", headers=OK).status_code == 200  # the right address and token: answered


# ----------------------------------------------------------------------------------------------- cross-site writes


def _writes(c, headers: dict[str, str], kind: str):
    """Every write of the issue's list, sent as a page of another site can send it."""
    if kind == "text":  # what a form can send without asking first: the same requests as text/plain
        text = {**headers, "content-type": "text/plain"}
        for path, body in (("/api/examples", b'{"frame": 40}'), ("/api/examples/30/pose", b'{"op": "reset"}'),
                           ("/api/examples/30/drawing", png_bytes()), ("/api/frames/50/drawing", png_bytes()),
                           ("/api/undo", b"x"), ("/api/export", b"x"), ("/api/save?force=1", b"x")):  # fmt: skip
            yield c.post(path, content=body, headers=text)
        return
    evil = {"file": ("evil.png", png_bytes(), "image/png")}
    yield c.post("/api/examples", json={"frame": 40}, headers=headers)
    yield c.post("/api/examples/30/pose", json={"op": "rotate", "joint": "forearm_L", "angles": {"view": 0.5}},
                 headers=headers)  # fmt: skip
    yield c.post("/api/examples/30/drawing", files=evil, data={"name": "evil.png"}, headers=headers)
    yield c.post("/api/frames/50/drawing", files=evil, headers=headers)
    yield c.post("/api/undo", headers=headers)
    yield c.post("/api/export", headers=headers)
    yield c.post("/api/save?force=1", headers=headers)


@pytest.mark.parametrize("how", ["another origin", "no token", "a wrong token", "text/plain"])
def test_a_page_of_another_site_cannot_change_the_shot(editor, fixed_camera_shot, how):
    """Add examples, rotate joints, upload a drawing, undo, export, save: each refused, the shot file as it was."""
    s, c = editor
    folder = fixed_camera_shot.parent
    s.remove_example(70)  # something to undo, and a state that Save would write
    before, on_disk = json.dumps(s.doc, sort_keys=True), disk(folder)
    headers, kind, status, words = {
        "another origin": ({"origin": "http://evil.example", **OK}, "json", 403, "another page"),
        "no token": ({}, "json", 403, "open the address the editor printed"),
        "a wrong token": ({"X-Drawover-Token": TOKEN[:-1] + "x"}, "json", 403, "wrong token"),
        "text/plain": (OK, "text", 415, "send JSON"),
    }[how]  # fmt: skip
    answers = list(_writes(c, headers, kind))
    assert len(answers) == 7
    for r in answers:
        assert r.status_code == status and words in r.json()["error"], (r.request.url, r.text)
    assert json.dumps(s.doc, sort_keys=True) == before and s.history.can_undo  # the undo was refused too
    assert disk(folder) == on_disk  # the shot file's bytes, the drawings folder: as they were
    assert not list(folder.rglob("evil*"))
    assert c.post("/api/save", headers=OK).status_code == 200  # negative control: the editor's own page saves
    assert disk(folder) != on_disk


def test_the_shot_file_is_not_rewritten_by_a_request_from_elsewhere(editor, fixed_camera_shot):
    s, c = editor
    s.set_range(30, 1, 1)  # unsaved
    old = fixed_camera_shot.read_bytes()
    for headers in ({"origin": "http://evil.example", **OK}, {"origin": "null"}, {}, {"X-Drawover-Token": ""}):
        assert c.post("/api/save", headers=headers).status_code == 403
    assert fixed_camera_shot.read_bytes() == old


# ----------------------------------------------------------------------------------------------- files outside


def _point_drawing_at(shot_path, rel: str) -> None:
    data = json.loads(shot_path.read_text())
    data["examples"][0]["drawing"] = rel
    shot_path.write_text(json.dumps(data))


@pytest.mark.parametrize("how", ["dot-dot", "absolute", "symbolic link"])
def test_a_drawing_outside_the_shot_folder_is_not_served(fixed_camera_shot, tmp_path, how):
    """A shot naming a private file as its drawing does not make the editor serve it, or read it into a preview."""
    folder = fixed_camera_shot.parent
    private = tmp_path / "private" / "secret.png"
    private.parent.mkdir()
    private.write_bytes(png_bytes())  # a valid drawing: only where it is makes it refused
    if how == "dot-dot":
        rel = "../" * len(folder.parts) + str(private).lstrip("/")  # as "../../../../etc/passwd"
    elif how == "absolute":
        rel = str(private)
    else:
        (folder / "drawings" / "link.png").symlink_to(private)
        rel = "drawings/link.png"
    _point_drawing_at(fixed_camera_shot, rel)
    on_disk = disk(folder)
    s = Session(fixed_camera_shot)
    app = create_app(s, TOKEN, allowed_hosts("127.0.0.1", PORT))
    try:
        with TestClient(app, base_url=BASE, headers=OK) as c:
            for path in ("/api/examples/30/drawing", "/api/examples/30/preview.png?quick=1"):
                r = c.get(path)
                assert r.status_code == 403, (path, r.status_code)
                assert "outside the shot folder" in r.json()["error"] and "frame 30" in r.json()["error"]
                assert private.read_bytes() not in r.content
            r = c.post("/api/examples/30/snap", json={"xy": [100, 100], "side": "ink"})  # reads the ink: refused too
            assert r.status_code == 403
            assert c.get("/api/examples/70/drawing").status_code == 200  # the shot's own drawing: served
    finally:
        app.state.jobs.shutdown()
        s.close()
    assert disk(folder) == on_disk


def test_the_password_file_is_not_served(fixed_camera_shot):
    if not os.path.isfile("/etc/passwd"):
        pytest.skip("no /etc/passwd on this system")
    folder = fixed_camera_shot.parent
    _point_drawing_at(fixed_camera_shot, "../" * len(folder.parts) + "etc/passwd")
    s = Session(fixed_camera_shot)
    try:
        with TestClient(create_app(s, TOKEN, allowed_hosts("127.0.0.1", PORT)), base_url=BASE, headers=OK) as c:
            r = c.get("/api/examples/30/drawing")
            assert r.status_code == 403 and b"root:" not in r.content
    finally:
        s.close()


# ----------------------------------------------------------------------------------------------- sizes


def _bomb_png(side: int) -> bytes:
    """A real PNG of ``side`` x ``side`` black gray pixels: small on disk, ``side**2`` bytes decoded."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    z = zlib.compressobj(9)
    row = b"\x00" * (side + 1)
    idat = b"".join(z.compress(row) for _ in range(side)) + z.flush()
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", idat) + chunk(b"IEND", b""))  # fmt: skip


@pytest.mark.filterwarnings("ignore::PIL.Image.DecompressionBombWarning")
def test_a_small_png_that_decodes_huge_is_refused_from_its_header(editor, fixed_camera_shot, monkeypatch):
    from PIL import ImageFile

    s, c = editor
    bomb = _bomb_png(13000)
    assert len(bomb) < 400_000 and Image.open(io.BytesIO(bomb)).size == (13000, 13000)
    decoded = []
    real_load = ImageFile.ImageFile.load
    monkeypatch.setattr(ImageFile.ImageFile, "load", lambda im: decoded.append(im.size) or real_load(im))
    folder = fixed_camera_shot.parent
    before, on_disk = json.dumps(s.doc, sort_keys=True), disk(folder)
    for path in ("/api/examples/30/drawing", "/api/frames/50/drawing"):
        r = c.post(path, files={"file": ("big.png", bomb, "image/png")}, headers=OK)
        assert r.status_code == 422 and "13000x13000 pixels but the frames are 320x240" in r.json()["error"]
    assert decoded == []  # refused before a pixel was decoded
    _unchanged(s, before, folder, on_disk)
    r = c.post("/api/examples/30/drawing", files={"file": ("ok.png", png_bytes(), "image/png")}, headers=OK)
    assert r.status_code == 200 and decoded == [(W, H)]  # a drawing of the frame's size is decoded and taken


async def _asgi(app, method: str, path: str, headers: list, chunks, limit_chunks: int | None = None):
    """Send one request straight to the ASGI ``app``; returns (status, body, bytes the app read)."""
    sent = {"read": 0, "status": None, "body": b""}
    it = iter(chunks)

    async def receive():
        chunk = next(it, None)
        if chunk is None:
            return {"type": "http.request", "body": b"", "more_body": False}
        sent["read"] += len(chunk)
        return {"type": "http.request", "body": chunk, "more_body": True}

    async def send(message):
        if message["type"] == "http.response.start":
            sent["status"] = message["status"]
        elif message["type"] == "http.response.body":
            sent["body"] += message.get("body", b"")

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": method, "scheme": "http",
             "path": path, "raw_path": path.encode(), "query_string": b"", "root_path": "",
             "headers": [(k.encode(), v.encode()) for k, v in headers], "client": ("127.0.0.1", 5000),
             "server": ("127.0.0.1", PORT)}  # fmt: skip
    await app(scope, receive, send)
    return sent["status"], sent["body"], sent["read"]


def test_a_2_gb_chunked_upload_is_stopped_as_it_streams(editor, fixed_camera_shot):
    """No Content-Length: the body is counted as it arrives and refused past 50 MB, not spooled to its end."""
    import anyio

    s, c = editor
    folder = fixed_camera_shot.parent
    before, on_disk = json.dumps(s.doc, sort_keys=True), disk(folder)
    mb = b"\x89PNG" + b"\x00" * (2**20 - 4)
    head = b'--b\r\nContent-Disposition: form-data; name="file"; filename="big.png"\r\nContent-Type: image/png\r\n\r\n'
    chunks = (head if i == 0 else mb for i in range(2048))  # 2 GB
    headers = [("host", f"127.0.0.1:{PORT}"), ("content-type", "multipart/form-data; boundary=b"),
               ("transfer-encoding", "chunked"), ("x-drawover-token", TOKEN)]  # fmt: skip
    status, body, read = anyio.run(_asgi, c.app, "POST", "/api/examples/30/drawing", headers, chunks)
    assert status == 413 and "drawings up to 50 MB" in json.loads(body)["error"]
    assert read < 52 * 2**20  # stopped within a chunk of the limit
    # a JSON route's limit is 1 MB
    status, body, read = anyio.run(_asgi, c.app, "POST", "/api/examples",
                                   [("host", f"127.0.0.1:{PORT}"), ("content-type", "application/json"),
                                    ("x-drawover-token", TOKEN)], (mb for _ in range(100)))  # fmt: skip
    assert status == 413 and "JSON of at most 1 MB" in json.loads(body)["error"] and read <= 2 * 2**20
    _unchanged(s, before, folder, on_disk)


def test_a_declared_2_gb_body_is_refused_before_a_byte_is_read(editor):
    import anyio

    s, c = editor
    headers = [("host", f"127.0.0.1:{PORT}"), ("content-type", "multipart/form-data; boundary=b"),
               ("content-length", str(2 * 2**30)), ("x-drawover-token", TOKEN)]  # fmt: skip
    status, body, read = anyio.run(_asgi, c.app, "POST", "/api/examples/30/drawing", headers, iter([b"x" * 100]))
    assert status == 413 and "2048.0 MB" in json.loads(body)["error"] and read == 0
    status, _body, read = anyio.run(_asgi, c.app, "POST", "/api/examples/30/drawing",
                                    headers[:2] + [("content-length", "12x"), headers[3]], iter([]))  # fmt: skip
    assert status == 400
    r = c.post("/api/examples/30/drawing", files={"file": ("ok.png", png_bytes(), "image/png")}, headers=OK)
    assert r.status_code == 200  # a drawing within the limit: taken
