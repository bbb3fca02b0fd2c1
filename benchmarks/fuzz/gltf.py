"""Fuzz kind ``gltf``: mutated copies of the shared glTF/glb characters, read and posed as ``drawover`` would.

Mutations (one to three per case) of the small real assets (SimpleSkin, RiggedSimple as .glb and as
.gltf + .bin, RiggedFigure, Fox as .gltf + .bin + .png; CesiumMan, RobotExpressive and the two Quaternius
characters now and then):

- ``truncate``: the file cut at a random byte;
- ``flip-json`` / ``flip-bin``: random bytes overwritten inside the JSON (chunk) or the binary chunk / ``.bin``;
- ``json``: a random field's value replaced by null, a negative, zero, a huge or a 5,000-digit integer, NaN,
  infinity, a string, an empty list or object, a wrong type, or a 5,000-deep nested list;
- ``del``: a random field deleted;
- ``index``: an index (node, mesh, skin, accessor, bufferView, buffer, sampler, joint, child...) pointed
  out of range, at -1, or at another valid target;
- ``size``: a count, byteOffset, byteLength, byteStride or componentType changed;
- ``uri``: a buffer or image URI pointed at an absolute path, outside the folder, or at a huge data URI.

The target loads the file with :func:`drawover.io.load.load_character`, samples its first clip, skins the
first and last frames with normals (as ``drawover render`` poses frames), frames them with the auto camera
and any glTF camera, and rasterises one small frame.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from functools import cache
from pathlib import Path

import numpy as np

from benchmarks.fuzz import ASSETS, Case, flip_bytes

KIND = "gltf"

# (relative path, side files next to it, weight): small assets often, larger ones now and then
_SOURCES = (
    ("SimpleSkin/SimpleSkin.gltf", (), 4),
    ("RiggedSimple/RiggedSimple.glb", (), 4),
    ("RiggedSimple/glTF/RiggedSimple.gltf", ("RiggedSimple0.bin",), 3),
    ("RiggedFigure/RiggedFigure.glb", (), 3),
    ("Fox/glTF/Fox.gltf", ("Fox.bin", "Texture.png"), 1),
    ("CesiumMan/CesiumMan.glb", (), 1),
    ("RobotExpressive/RobotExpressive.glb", (), 1),
    ("Quaternius_Knight/KnightCharacter.glb", (), 1),
    ("Quaternius_PlatformerCharacter/Character.glb", (), 1),
)  # RecursiveSkeletons is left out: its 924 nodes take pygltflib seconds to parse
_HUGE_INT = "__huge_int__"
_DEEP = "__deep__"
_INDEX_KEYS = {
    "node", "mesh", "skin", "camera", "bufferView", "buffer", "sampler", "input", "output", "indices",
    "material", "source", "index", "inverseBindMatrices", "skeleton", "scene", "POSITION", "NORMAL",
    "TEXCOORD_0", "JOINTS_0", "WEIGHTS_0", "COLOR_0",
}  # fmt: skip
_INDEX_LISTS = {"children", "joints", "nodes"}
_SIZE_KEYS = {"count", "byteOffset", "byteLength", "byteStride", "componentType", "type", "mode"}


@cache
def _asset(rel: str, side: tuple[str, ...]) -> tuple[bytes, tuple[tuple[str, bytes], ...]]:
    main = ASSETS / rel
    return main.read_bytes(), tuple((name, (main.parent / name).read_bytes()) for name in side)


def _split_glb(data: bytes) -> tuple[dict, bytes | None]:
    n = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20 : 20 + n])
    rest = data[20 + n + (-n % 4) :]
    blob = rest[8 : 8 + struct.unpack_from("<I", rest, 0)[0]] if len(rest) >= 8 else None
    return doc, blob


def _glb(json_bytes: bytes, blob: bytes | None) -> bytes:
    json_bytes += b" " * (-len(json_bytes) % 4)
    chunks = struct.pack("<II", len(json_bytes), 0x4E4F534A) + json_bytes
    if blob is not None:
        blob += b"\0" * (-len(blob) % 4)
        chunks += struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def _dump(doc: dict) -> bytes:
    text = json.dumps(doc, allow_nan=True)
    text = text.replace(json.dumps(_HUGE_INT), "9" * 5000).replace(json.dumps(_DEEP), "[" * 5000 + "]" * 5000)
    return text.encode()


def _slots(node, path=()) -> Iterator[tuple[tuple, object]]:
    """Every (path, value) below ``node``; a path is the list of keys/indices from the root."""
    if isinstance(node, dict):
        items = node.items()
    elif isinstance(node, list):
        items = enumerate(node)
    else:
        return
    for k, v in items:
        yield (*path, k), v
        if not (isinstance(v, str) and len(v) > 200):  # skip into data URIs' text
            yield from _slots(v, (*path, k))


def _set(doc, path: tuple, value=None, delete: bool = False) -> None:
    node = doc
    for k in path[:-1]:
        node = node[k]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value


def _absurd(rng: np.random.Generator):
    choices = (
        None, -1, -(2**31), 0, 1, 10**8, 2**32 + 5, 2**64, _HUGE_INT, float("nan"), float("inf"), -1e308, 1.5,
        "x", "", [], {}, [1, 2], [None], True, {"a": 1}, _DEEP, [float("nan")] * 3, [0.0] * 16, [1e30] * 4,
    )  # fmt: skip
    return choices[int(rng.integers(len(choices)))]


def _is_index(p: tuple) -> bool:
    return p[-1] in _INDEX_KEYS or (len(p) > 1 and p[-2] in _INDEX_LISTS and isinstance(p[-1], int))


def _top_len(doc: dict, key) -> int:
    arrays = {"node": "nodes", "children": "nodes", "joints": "nodes", "nodes": "nodes", "skeleton": "nodes",
              "mesh": "meshes", "skin": "skins", "camera": "cameras", "bufferView": "bufferViews",
              "buffer": "buffers", "material": "materials", "source": "images", "index": "textures",
              "scene": "scenes", "sampler": "samplers"}  # fmt: skip
    seq = doc.get(arrays.get(key, "accessors"))
    return len(seq) if isinstance(seq, list) else 0


def _mutate_json(doc: dict, rng: np.random.Generator) -> str:
    """Apply one JSON mutation in place; returns its label."""
    slots = list(_slots(doc))
    if not slots:
        return "json:empty"
    pick = int(rng.integers(4))
    if pick == 0:  # an index out of range (or at another target)
        cand = [(p, v) for p, v in slots if isinstance(v, int) and not isinstance(v, bool) and _is_index(p)]
        if cand:
            p, v = cand[int(rng.integers(len(cand)))]
            key = p[-1] if isinstance(p[-1], str) else p[-2]
            n = _top_len(doc, key)
            new = (n, n + 7, -1, int(rng.integers(max(n, 1))), v + 1, 2**31)[int(rng.integers(6))]
            _set(doc, p, new)
            return f"index:{_label(p)}={new}"
    if pick == 1:  # a size field changed
        cand = [(p, v) for p, v in slots if p[-1] in _SIZE_KEYS]
        if cand:
            p, v = cand[int(rng.integers(len(cand)))]
            if p[-1] == "componentType":
                new = (5120, 5121, 5122, 5123, 5125, 5126, 5124, 0)[int(rng.integers(8))]
            elif p[-1] == "type":
                new = ("SCALAR", "VEC2", "VEC3", "VEC4", "MAT2", "MAT3", "MAT4", "VEC5")[int(rng.integers(8))]
            else:
                base = v if isinstance(v, int) else 0
                new = (base + 1, base - 1, base * 2, base + 4, 0, -base, 10**8, base + 10**6)[int(rng.integers(8))]
            _set(doc, p, new)
            return f"size:{_label(p)}={new}"
    p, _ = slots[int(rng.integers(len(slots)))]
    if pick == 2 and not (len(p) == 1 and p[0] == "asset"):
        _set(doc, p, delete=True)
        return f"del:{_label(p)}"
    new = _absurd(rng)
    _set(doc, p, new)
    return f"json:{_label(p)}={str(new)[:20]}"


def _mutate_uri(doc: dict, rng: np.random.Generator) -> str:
    holders = [(k, i) for k in ("buffers", "images") if isinstance(doc.get(k), list)
               for i in range(len(doc[k])) if isinstance(doc[k][i], dict)]  # fmt: skip
    if not holders:
        return "uri:none"
    k, i = holders[int(rng.integers(len(holders)))]
    uris = ("/etc/passwd", "../../../../etc/hostname", "..%2F..%2Fsecret.bin", "file:///etc/passwd",
            "http://example.com/x.bin", "data:application/octet-stream;base64," + "A" * 400_000,
            "data:,plain", "data:application/octet-stream;base64,!!!!", "sub/../../x.bin", "")  # fmt: skip
    new = uris[int(rng.integers(len(uris)))]
    doc[k][i]["uri"] = new
    return f"uri:{k}[{i}]={new[:40]}"


def _label(path: tuple) -> str:
    return "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in path).lstrip(".")


def _flip(data: bytes, lo: int, hi: int, rng: np.random.Generator) -> bytes:
    return flip_bytes(rng, data, lo, hi)[1]


def cases(rng: np.random.Generator, n: int) -> Iterator[Case]:
    """``n`` mutated glTF/glb files, reproducible from ``rng``."""
    weights = np.array([w for *_, w in _SOURCES], dtype=float)
    for _ in range(n):
        rel, side, _w = _SOURCES[int(rng.choice(len(_SOURCES), p=weights / weights.sum()))]
        data, extra = _asset(rel, side)
        is_glb = rel.endswith(".glb")
        doc, blob = _split_glb(data) if is_glb else (json.loads(data), None)
        labels = [Path(rel).name]
        how = int(rng.integers(10))
        if how == 0:  # truncate the file (or its .bin)
            if extra and rng.random() < 0.5:
                name, content = extra[0]
                extra = ((name, content[: int(rng.integers(len(content)))]), *extra[1:])
                labels.append(f"truncate-{name}")
            else:
                data = data[: int(rng.integers(len(data)))]
                labels.append("truncate")
            yield Case(" ".join(labels), data, Path(rel).suffix, extra)
            continue
        if how == 1:  # byte flips in the JSON text / chunk
            lo, hi = (20, 20 + struct.unpack_from("<I", data, 12)[0]) if is_glb else (0, len(data))
            yield Case(" ".join([*labels, "flip-json"]), _flip(data, lo, hi, rng), Path(rel).suffix, extra)
            continue
        if how == 2:  # byte flips in the binary data
            if is_glb and blob is not None:
                lo = len(data) - len(blob) - (-len(blob) % 4)
                yield Case(" ".join([*labels, "flip-bin"]), _flip(data, lo, len(data), rng), ".glb", extra)
                continue
            if extra:
                name, content = extra[0]
                extra = ((name, _flip(content, 0, len(content), rng)), *extra[1:])
                yield Case(" ".join([*labels, f"flip-{name}"]), data, Path(rel).suffix, extra)
                continue
        for _k in range(int(rng.integers(1, 4))):
            labels.append(_mutate_uri(doc, rng) if how == 3 else _mutate_json(doc, rng))
        text = _dump(doc)
        out = _glb(text, blob) if is_glb else text
        yield Case(" ".join(labels), out, Path(rel).suffix, extra)


def target(case: Case, folder: Path) -> None:
    """Load, sample, skin (with normals) and frame the character, then rasterise one small frame."""
    from drawover.io.load import load_character
    from drawover.rig.clip import rest_clip
    from drawover.view.render import RenderStyle, render_frame
    from drawover.view.sequence import clip_camera, clip_poser

    sub = folder / "char"
    sub.mkdir()
    path = case.write(sub)
    c = load_character(path)
    clip = c.clip(0, 24.0) if c.animations else rest_clip(c.skeleton, c.mesh.n_morph, 24.0)
    frames = np.unique([0, clip.n_frames - 1])
    V, N = clip_poser(c, clip)(frames)
    cam = clip_camera(c, clip, "auto", 48, 36, frames)
    for i in range(len(c.cameras)):
        clip_camera(c, clip, str(i), 48, 36, frames)
    m = c.mesh
    render_frame(cam, V[-1], m.faces, m.colors, RenderStyle(), normals_world=None if N is None else N[-1])
