"""Fuzz kind ``api``: mutated requests to every route of the editor, in process.

Each case is one HTTP request: a route of the editor's table (:data:`ROUTES`, every route of
:func:`drawover.editor.server.create_app`, checked by the tests) with a valid request mutated — a JSON field
given a wrong type, a huge or non-finite number, a deep or huge value, an odd string; a field removed; a body
that is not an object, not JSON, truncated, too large or of another type; path and query values out of range or
not numbers; uploads of the wrong size, of a decompression bomb, broken, or with hostile names; multipart bodies
broken; the token, ``Host`` or ``Origin`` wrong. Some requests are left valid, so the session changes as a
user's would (examples added and removed, poses edited, saves).

The target sends the request to one editor app per worker (made on first use: a
:class:`~drawover.editor.session.Session` on the demo creature shot, in its own temporary folder, with the
token and host checks :func:`~drawover.editor.server.serve` sets), rebuilt every :data:`RESET_EVERY` cases. An
answer 2xx or 3xx is *accepted*; 4xx is *refused* (raised as an :class:`~drawover.editor.errors.EditorError`),
and must carry a JSON ``error`` message; a 5xx, an exception out of the app, or a 4xx without a message is a
:class:`~benchmarks.fuzz.Crash`. The export's background run (the CLI's pipeline, fuzzed by the shot kind) is
not started: the route's checks and its save are.
"""

from __future__ import annotations

import base64
import io
import json
import struct
import zlib
from collections.abc import Iterator
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.fuzz import Case, Crash

KIND = "api"
RESET_EVERY = 250
"""Cases between two fresh sessions (the state drifts as mutations are accepted, as a user's would)."""

W, H = 320, 240
PORT = 8765
BASE = f"http://127.0.0.1:{PORT}"
TOKEN = "fuzz-token-0123456789abcdefghijklmnopqrstuvwxyzABC"

# (method, path template, base query, base body: "json" dict | "upload" | None)
ROUTES: list[tuple[str, str, dict[str, Any], Any]] = [
    ("GET", "/", {}, None),
    ("GET", "/static/app.js", {}, None),
    ("GET", "/api/state", {}, None),
    ("GET", "/api/frame.png", {"frame": 30, "mode": "edited", "style": "toon", "scale": 0.5}, None),
    ("GET", "/api/skeleton", {"frame": 30}, None),
    ("POST", "/api/examples", {}, {"frame": 40, "before": 3, "after": 3}),
    ("PATCH", "/api/examples/{frame}", {}, {"before": 2, "after": 4, "gesture": "g1"}),
    ("DELETE", "/api/examples/{frame}", {}, None),
    ("GET", "/api/examples/{frame}/drawing", {}, None),
    ("POST", "/api/examples/{frame}/drawing", {}, "upload"),
    ("POST", "/api/examples/{frame}/pose", {}, {"op": "rotate", "joint": "forearm_L", "angles": {"view": 0.2}}),
    ("GET", "/api/examples/{frame}/alternatives/{index}.png", {"scale": 0.3}, None),
    ("POST", "/api/examples/{frame}/snap", {}, {"xy": [160, 100], "side": "mesh"}),
    ("GET", "/api/examples/{frame}/anchors", {"curves": 0}, None),
    ("POST", "/api/examples/{frame}/anchors", {}, {"mesh_xy": [160, 100], "xy": [160, 100]}),
    ("PATCH", "/api/examples/{frame}/anchors/{index}", {}, {"xy": [150, 90], "gesture": "g2"}),
    ("DELETE", "/api/examples/{frame}/anchors/{index}", {}, None),
    ("GET", "/api/examples/{frame}/preview.png", {"scale": 0.5, "quick": 1}, None),
    ("POST", "/api/undo", {}, None),
    ("POST", "/api/redo", {}, None),
    ("POST", "/api/save", {}, None),
    ("POST", "/api/export", {}, None),
    ("GET", "/api/export", {}, None),
    ("GET", "/api/export/files/{name}", {}, None),
    ("GET", "/api/jobs", {}, None),
    ("DELETE", "/api/jobs/{job_id}", {}, None),
    ("GET", "/api/warmup", {}, None),
    ("POST", "/api/opened", {}, None),
    ("GET", "/api/disk", {}, None),
    ("POST", "/api/reload", {}, {"discard": True}),
    ("POST", "/api/recovery", {}, {"action": "discard"}),
    ("POST", "/api/frames/{frame}/drawing", {"anchors": "keep"}, "upload"),
    ("GET", "/api/camera3d", {}, None),
]

# the valid bodies of the other pose operations (the route above is rotate)
POSE_OPS = [
    {"op": "ik", "joint": "hand_L", "target": [200, 90], "chain": 2},
    {"op": "root", "delta": [4, -3]},
    {"op": "length", "joint": "forearm_L", "value": 1.2},
    {"op": "scale", "joint": "head", "value": 0.9},
    {"op": "reset", "joint": "forearm_L"},
    {"op": "reset"},
    {"op": "fit", "joint": "hand_L", "chain": 1},
    {"op": "alternative", "index": 0},
]

_DEEP = "[" * 5000 + "]" * 5000
# hostile JSON values, as JSON text (some are not expressible as Python values json.dumps writes)
VALUES = ["null", "true", "false", '""', '"x"', '"' + "y" * 100_000 + '"', "-1", "0", "1", "1.5", "2147483648",
          "9223372036854775808", "1" + "0" * 400, "-1e308", "1e308", "1e999", "NaN", "Infinity", "-Infinity",
          "[]", "[1]", "[1, 2, 3]", '["a", "b"]', "[null, null]", "[NaN, 1]", "[1e999, 0]", '{"a": 1}', "{}",
          "[" + ",".join(["1"] * 100_000) + "]", _DEEP, '"\\ud800"', '"\\u0000"', '"../../../../etc/passwd"',
          '"\\u202e\\u00e9\\u4e2d"', '"' + "\\u00e9" * 300 + '"', "[[1, 2], [3, 4]]", '{"view": "x"}',
          '{"view": 1e308, "right": NaN}']  # fmt: skip
PATH_VALUES = ["-1", "0", "99999", "abc", "30.5", "1" + "0" * 30, "%00", "%2e%2e", "..", "9" * 5000, "", "٣٠"]
QUERY_VALUES = ["", "x", "-1", "0", "1e400", "nan", "inf", "-inf", "1" * 500, "true", "maybe", "%00", "0.2", "1",
                "stylized", "lines", "original", "edited", "../x"]  # fmt: skip
NAMES = ["a.png", "new.PNG", "x.jpg", "a" * 300 + ".png", "é" * 120 + ".png", "../evil.png", "/etc/evil.png",
         ".hidden.png", "a\x00.png", "a\nb.png", "con.png", "a.gif", "a", "", "..", "a:b.png", "\u202egnp.exe",
         "drawings/x.png", "a\\b.png"]  # fmt: skip


@lru_cache(maxsize=8)
def _png(w: int, h: int, ink: bool = True) -> bytes:
    from PIL import Image

    img = np.full((h, w, 3), 255, np.uint8)
    if ink:
        img[h // 2 : h // 2 + 3, w // 8 : w - w // 8] = 20
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


@lru_cache(maxsize=2)
def _bomb_png(side: int) -> bytes:
    """A PNG declaring ``side`` x ``side`` gray pixels, all zero: a small file, a huge decode."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    z = zlib.compressobj(9)
    row = b"\x00" * (side + 1)
    idat = b"".join(z.compress(row) for _ in range(side)) + z.flush()
    ihdr = struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def _files(rng: np.random.Generator) -> tuple[str, bytes, str]:
    """An upload's (label, file bytes, content type)."""
    good = _png(W, H)
    k = int(rng.integers(10))
    if k == 0:
        return "wrong size", _png(W + 1, H), "image/png"
    if k == 1:
        return "bomb 13000", _bomb_png(13000), "image/png"
    if k == 2:
        n = int(rng.integers(1, len(good)))
        return f"truncated {n}", good[:n], "image/png"
    if k == 3:
        data = bytearray(good)
        for _ in range(8):
            data[int(rng.integers(len(data)))] = int(rng.integers(256))
        return "byte flips", bytes(data), "image/png"
    if k == 4:
        return "not an image", rng.bytes(int(rng.integers(1, 4000))), "application/octet-stream"
    if k == 5:
        from PIL import Image

        buf = io.BytesIO()
        Image.new("RGB", (W, H), "white").save(buf, format=("GIF", "JPEG", "BMP", "TIFF")[int(rng.integers(4))])
        return "other format", buf.getvalue(), "image/png"
    if k == 6:
        return "empty", b"", "image/png"
    return "valid", good, "image/png"


def _multipart(rng: np.random.Generator) -> tuple[str, bytes, str]:
    """A drawing upload's (label, body, content type), mutated."""
    what, data, kind = _files(rng)
    name = NAMES[int(rng.integers(len(NAMES)))] if rng.random() < 0.5 else None
    boundary = "fuzzboundary42"
    parts = [(f'Content-Disposition: form-data; name="file"; filename="d.png"\r\nContent-Type: {kind}', data)]
    if name is not None:
        parts.append(('Content-Disposition: form-data; name="name"', name.encode("utf-8", "surrogatepass")))
    k = int(rng.integers(8))
    label = f"upload {what}" + (f", name {name[:20]!r}" if name is not None else "")
    if k == 0:
        parts = parts[1:]
        label += ", no file field"
    elif k == 1:
        parts.append(parts[0])
        label += ", two files"
    elif k == 2:
        parts += [(f'Content-Disposition: form-data; name="f{i}"', b"x") for i in range(10)]
        label += ", many fields"
    body, ctype = multipart(parts, boundary)
    if k == 3:
        body = body[: int(rng.integers(1, len(body)))]
        label += ", cut"
    elif k == 4:
        ctype = "multipart/form-data"
        label += ", no boundary"
    return label, body, ctype


def multipart(parts: list[tuple[str, bytes]], boundary: str = "fuzzboundary42") -> tuple[bytes, str]:
    """A multipart body of ``parts`` (their header lines, their content) and its content type."""
    body = b"".join(f"--{boundary}\r\n{head}\r\n\r\n".encode() + content + b"\r\n" for head, content in parts)
    return body + f"--{boundary}--\r\n".encode(), f"multipart/form-data; boundary={boundary}"


def _json_body(rng: np.random.Generator, body: dict[str, Any]) -> tuple[str, bytes]:
    """A JSON body's (label, bytes): ``body`` with one mutation (or none)."""
    text = {k: json.dumps(v) for k, v in body.items()}
    k = int(rng.integers(12))
    value = VALUES[int(rng.integers(len(VALUES)))]
    field = list(text)[int(rng.integers(len(text)))] if text else "x"
    if k <= 4:  # one field, a hostile value
        text[field] = value
        label = f"{field}={value[:24]}"
    elif k == 5:
        text.pop(field, None)
        label = f"no {field}"
    elif k == 6:
        text[["frame", "joint", "op", "index", "gesture", "side", "value", "chain", "joints", "root",
              "auto_anchors", "mesh_xy", "xy", "force"][int(rng.integers(14))]] = value  # fmt: skip
        label = f"extra field={value[:24]}"
    elif k == 7:
        return f"body {value[:24]}", value.encode("utf-8", "surrogatepass")
    elif k == 8:
        raw = ("{" + ", ".join(f'"{a}": {b}' for a, b in text.items()) + "}").encode()
        return "truncated JSON", raw[: int(rng.integers(len(raw)))]
    elif k == 9:
        return "not JSON", rng.bytes(int(rng.integers(1, 200)))
    else:
        label = "valid"
    raw = "{" + ", ".join(f"{json.dumps(a)}: {b}" for a, b in text.items()) + "}"
    return label, raw.encode("utf-8", "surrogatepass")


def _request(rng: np.random.Generator) -> tuple[str, dict[str, Any]]:
    method, template, query, body = ROUTES[int(rng.integers(len(ROUTES)))]
    params = {"frame": str(rng.choice([30, 70, 40, 50, 10])), "index": str(rng.integers(0, 4)),
              "name": str(rng.choice(["stylized.glb", "report.json", "preview.mp4", "x.txt", "..%2fshot.json"])),
              "job_id": str(rng.integers(0, 5))}  # fmt: skip
    label = f"{method} {template}"
    if rng.random() < 0.2:
        which = str(rng.choice([p for p in params if "{" + p + "}" in template] or ["frame"]))
        params[which] = PATH_VALUES[int(rng.integers(len(PATH_VALUES)))]
        label += f" {which}={params[which][:20]}"
    query = {k: str(v) for k, v in query.items()}
    if query and rng.random() < 0.3:
        key = list(query)[int(rng.integers(len(query)))] if rng.random() < 0.8 else "frame"
        query[key] = QUERY_VALUES[int(rng.integers(len(QUERY_VALUES)))]
        label += f" ?{key}={query[key][:20]}"
    if template.endswith("/pose") and rng.random() < 0.7:
        body = POSE_OPS[int(rng.integers(len(POSE_OPS)))]
    headers = {"x-drawover-token": TOKEN}
    content = b""
    if isinstance(body, dict):
        what, content = _json_body(rng, body)
        headers["content-type"] = "application/json"
        label += f" {what}"
    elif body == "upload":
        what, content, headers["content-type"] = _multipart(rng)
        label += f" {what}"
    k = int(rng.integers(40))
    if k == 0:
        headers.pop("x-drawover-token")
        label += " no token"
    elif k == 1:
        headers["x-drawover-token"] = "wrong"
        label += " wrong token"
    elif k == 2:
        headers["host"] = "evil.example:8765"
        label += " rebound host"
    elif k == 3:
        headers["origin"] = "http://evil.example"
        label += " other origin"
    elif k == 4 and content:
        headers["content-type"] = "text/plain"
        label += " text/plain"
    elif k == 5:
        content = b"{" + b" " * (1024 * 1024 + 10) + b"}"
        headers["content-type"] = "application/json"
        label += " 1 MB JSON"
    path = template
    for p, v in params.items():
        path = path.replace("{" + p + "}", v)
    return label, {"method": method, "path": path, "params": query, "headers": headers,
                   "body": base64.b64encode(content).decode()}  # fmt: skip


def cases(rng: np.random.Generator, n: int) -> Iterator[Case]:
    """``n`` mutated requests (see the module notes)."""
    for _ in range(n):
        label, spec = _request(rng)
        yield request_case(label, spec)


def request_case(label: str, spec: dict[str, Any]) -> Case:
    """A case of one request ``spec``: ``method``, ``path``, ``params``, ``headers``, ``body`` (base64)."""
    return Case(label, json.dumps(spec).encode(), ".json")


# ---------------------------------------------------------------------------------------------- the worker's app

_APP: dict[str, Any] = {}


def _demo_source() -> Path:
    """The demo creature shot (``drawover demo``'s, 320x240), made once per worker."""
    import dataclasses
    import tempfile

    if "source" not in _APP:
        import os

        from drawover.demo.creature import build_creature
        from drawover.demo.dance import dance_animation
        from drawover.demo.run import make_demo_shot
        from drawover.editor.uploads import remove_stale_folders
        from drawover.io.gltf_read import load_gltf
        from drawover.io.gltf_write import write_glb

        remove_stale_folders(prefix="drawover-fuzz-api-")  # of workers killed for a hang
        _APP["tmp"] = tempfile.TemporaryDirectory(prefix=f"drawover-fuzz-api-{os.getpid()}-")
        out = Path(_APP["tmp"].name) / "source"
        out.mkdir()
        creature = build_creature()
        creature = dataclasses.replace(creature, animations=(dance_animation(creature.skeleton),))
        write_glb(creature, out / "creature.glb")
        make_demo_shot(load_gltf(out / "creature.glb"), out / "creature.glb", out, (W, H))
        _APP["source"] = out
    return _APP["source"]


def _close() -> None:
    if "client" in _APP:
        _APP.pop("client").close()
        app, session = _APP.pop("app"), _APP.pop("session")
        app.state.jobs.shutdown()
        session.close()


def client():
    """The worker's client of its editor app, fresh every :data:`RESET_EVERY` calls."""
    import shutil
    import warnings

    _APP["calls"] = _APP.get("calls", 0) + 1
    if "client" in _APP and _APP["calls"] % RESET_EVERY != 0:
        return _APP["client"]
    _close()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # starlette's note about httpx2
        from fastapi.testclient import TestClient
    from drawover.editor.access import allowed_hosts
    from drawover.editor.server import create_app
    from drawover.editor.session import Session

    source = _demo_source()
    folder = source.parent / f"shot{_APP['calls']}"
    shutil.rmtree(source.parent / f"shot{_APP['calls'] - RESET_EVERY}", ignore_errors=True)
    shutil.copytree(source, folder)
    session = Session(folder / "shot.json")
    try:
        app = create_app(session, TOKEN, allowed_hosts("127.0.0.1", PORT))
    except TypeError:  # an editor from before the session token (to measure what the token changed)
        from drawover.editor.access import add_access_checks

        app = create_app(session)
        add_access_checks(app, allowed_hosts("127.0.0.1", PORT))
    session.export.start = lambda on_result=None: None  # the export's own run is the CLI's (see the notes)
    _APP.update(session=session, app=app, client=TestClient(app, base_url=BASE, raise_server_exceptions=True))
    return _APP["client"]


def target(case: Case, folder: Path) -> None:
    """Send the case's request; accepted on 2xx/3xx, refused (EditorError) on 4xx, :class:`Crash` otherwise."""
    from drawover.editor.errors import EditorError

    spec = json.loads(case.data)
    c = client()
    r = c.request(spec["method"], spec["path"], params=spec["params"], headers=spec["headers"],
                  content=base64.b64decode(spec["body"]), follow_redirects=False)  # fmt: skip
    where = f"{spec['method']} {spec['path']}"
    if r.status_code >= 500:
        raise Crash(f"HTTP {r.status_code} from {where}: {r.text[:200]}")
    if r.status_code < 400:
        return
    try:
        message = r.json().get("error")
    except (ValueError, AttributeError):
        message = None
    if not isinstance(message, str) or not message.strip():
        raise Crash(f"HTTP {r.status_code} from {where} without an error message: {r.text[:200]}")
    raise EditorError(r.status_code, message)
