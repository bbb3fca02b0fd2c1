"""The bytes behind a glTF document: the GLB container, buffers, accessors and images.

Everything here is read from a document that :func:`~drawover.io.gltf_checks.check_document` accepted, so
every buffer view lies inside its declared buffer; what is checked here is what only the bytes can tell: a
buffer shorter than declared, a URI that leaves the glTF's folder (refused: keep the .bin and textures next to
the .gltf), a data URI larger than its declared length (refused before decoding), an accessor whose use needs
another type, componentType or count, float values that are NaN/inf or beyond
:data:`~drawover.io.gltf_checks.MAX_ABS`, sparse indices out of range, and textures over
:data:`MAX_TEXTURE_PIXELS` (refused before their pixels are decoded).
"""

from __future__ import annotations

import base64
import io
import json
import os
import struct
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pygltflib

from drawover.errors import BadFileError, file_error
from drawover.io.gltf_checks import (
    ARRAYS,
    MAX_ABS,
    MAX_BUFFER_BYTES,
    MAX_DEPTH,
    check_accessor_bounds,
    check_document,
    json_depth,
)

_COMPONENT = {
    5120: (np.int8, 127.0),
    5121: (np.uint8, 255.0),
    5122: (np.int16, 32767.0),
    5123: (np.uint16, 65535.0),
    5125: (np.uint32, None),
    5126: (np.float32, None),
}
_COMPONENT_NAMES = {5120: "BYTE", 5121: "UNSIGNED_BYTE", 5122: "SHORT", 5123: "UNSIGNED_SHORT",
                    5125: "UNSIGNED_INT", 5126: "FLOAT"}  # fmt: skip
_N_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
MAX_TEXTURE_PIXELS = 4096 * 4096  # float64 RGBA: 512 MiB
_GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942
MAX_FILE_BYTES = 2 * MAX_BUFFER_BYTES


def read_document(path: Path) -> tuple[pygltflib.GLTF2, dict, bytes | None]:
    """Parse and check a .gltf / .glb file.

    Returns
    -------
    doc : pygltflib.GLTF2
        The document model (absent top-level arrays as empty lists).
    raw : dict
        Its JSON, accepted by :func:`~drawover.io.gltf_checks.check_document`.
    blob : bytes or None
        The GLB binary chunk.

    Raises
    ------
    BadFileError
        For a missing, empty, oversized, truncated or malformed file.
    """
    if not path.is_file():
        raise file_error(path, "file not found", "check the path")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise file_error(path, f"is {size} bytes, over the limit of {MAX_FILE_BYTES}", "give a lighter character")
    data = path.read_bytes()
    if len(data) == 0:
        raise file_error(path, "the file is empty", "export the character again")
    blob: bytes | None = None
    if data[:4] == _GLB_MAGIC:
        json_bytes, blob = split_glb(path, data)
    elif path.suffix.lower() == ".glb":
        raise file_error(
            path, f"not a binary glTF: the file starts with {data[:4]!r}, not b'glTF'", "export it as glTF 2.0 (.glb)"
        )
    else:
        json_bytes = data
    try:
        text = json_bytes.decode("utf-8-sig")
        raw = json.loads(text)
    except (UnicodeDecodeError, ValueError) as e:  # ValueError: bad JSON, or an integer of 4,300+ digits
        raise file_error(path, f"the glTF JSON cannot be parsed ({_first_line(e)})", "export the file again") from None
    except RecursionError:
        raise file_error(path, "the glTF JSON is nested too deeply to be a glTF document", "export it again") from None
    if not isinstance(raw, dict) or "asset" not in raw:
        raise file_error(path, "this JSON is not a glTF document (no 'asset' field)", "give a glTF 2.0 file")
    if json_depth(raw) > MAX_DEPTH:
        raise file_error(path, f"the glTF JSON is nested more than {MAX_DEPTH} levels deep", "export it again")
    check_document(path, raw)
    try:
        doc = pygltflib.GLTF2.from_json(text)
    except Exception as e:  # pygltflib raises assorted errors on malformed documents (RecursionError too)
        raise file_error(path, f"the glTF document is malformed ({type(e).__name__}: {_first_line(e)})",
                         "re-export it") from None  # fmt: skip
    for name in ARRAYS:  # an absent or null array is empty, in both views of the document
        raw[name] = raw.get(name) or []
        setattr(doc, name, getattr(doc, name) or [])
    return doc, raw, blob


def _first_line(e: BaseException) -> str:
    text = str(e).splitlines()
    return text[0][:200] if text else type(e).__name__


def split_glb(path: Path, data: bytes) -> tuple[bytes, bytes | None]:
    """The JSON chunk and the binary chunk (or None) of a GLB container, each length checked against the file."""
    if len(data) < 20:
        raise file_error(path, f"truncated GLB: {len(data)} bytes is shorter than the 20-byte header", "re-export it")
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise file_error(path, f"GLB container version {version}, only 2 is supported", "re-export as glTF 2.0")
    if length > len(data):
        raise file_error(
            path, f"truncated GLB: the header says {length} bytes but the file has {len(data)}", "download it again"
        )
    offset, json_bytes, blob = 12, None, None
    while offset + 8 <= length:
        chunk_len, chunk_type = struct.unpack_from("<II", data, offset)
        start, stop = offset + 8, offset + 8 + chunk_len
        if stop > length:
            raise file_error(path, f"truncated GLB: a chunk at byte {offset} runs past the end", "download it again")
        if offset == 12 and chunk_type != _CHUNK_JSON:
            raise file_error(path, f"GLB's first chunk has type {chunk_type:#x}, not JSON", "re-export it")
        if chunk_type == _CHUNK_JSON and json_bytes is None:
            json_bytes = data[start:stop]
        elif chunk_type == _CHUNK_BIN and blob is None:
            blob = data[start:stop]
        offset = stop + (-chunk_len % 4)
    if json_bytes is None:
        raise file_error(path, "GLB has no JSON chunk", "re-export it")
    return json_bytes, blob


class GltfData:
    """A checked glTF document with its binary chunk: decodes buffers, accessors and images.

    Parameters
    ----------
    path : Path
        The .gltf / .glb file (for messages, and the folder its relative URIs resolve in).
    doc : pygltflib.GLTF2 or a view with attribute access
        The document model; this class reads only ``raw``.
    raw : dict
        The document's JSON, after :func:`~drawover.io.gltf_checks.check_document`.
    blob : bytes or None
        The GLB binary chunk.
    """

    def __init__(self, path: Path, doc: pygltflib.GLTF2, raw: dict, blob: bytes | None) -> None:
        self.path, self.doc, self.raw, self.blob = path, doc, raw, blob
        self._buffers: dict[int, bytes] = {}
        self._images: dict[int, np.ndarray] = {}

    # -- raw data

    def fail(self, problem: str, fix: str = "re-export the file from your DCC tool") -> BadFileError:
        return file_error(self.path, problem, fix)

    def buffer(self, index: int) -> bytes:
        if index in self._buffers:
            return self._buffers[index]
        buf = self.raw["buffers"][index]  # index and byteLength checked by check_document
        uri, length = buf.get("uri"), buf["byteLength"]
        where = f"buffers[{index}]"
        if uri is None:
            if self.blob is None or index != 0:
                raise self.fail(f"{where} has no uri and there is no GLB binary chunk")
            data = self.blob
        elif uri.startswith("data:"):
            data = self._data_uri(uri, length, where)
        else:
            file = self.local_file(uri, where)
            if not file.is_file():
                raise self.fail(f"{where} refers to {uri!r}, which is missing next to the file",
                                f"put {file.name} beside {self.path.name}")  # fmt: skip
            with open(file, "rb") as f:  # only the declared bytes: a huge side file costs nothing
                data = f.read(length)
        if len(data) < length:
            raise self.fail(f"{where} is {len(data)} bytes but byteLength says {length} (truncated?)")
        self._buffers[index] = data
        return data

    def local_file(self, uri: str, where: str) -> Path:
        """The file a relative ``uri`` names, which must lie in the glTF's own folder (or below it)."""
        keep = f"keep the .bin and texture files next to {self.path.name} and refer to them by relative paths"
        name = unquote(uri)
        if "://" in uri or uri.startswith("file:") or os.path.isabs(name) or "\0" in name:
            raise self.fail(f"{where}.uri {uri[:80]!r} is not a relative path", keep)
        folder = os.path.realpath(self.path.parent)
        file = os.path.realpath(os.path.join(folder, name))
        if os.path.commonpath([folder, file]) != folder:
            raise self.fail(f"{where}.uri {uri[:80]!r} points outside the glTF's folder", keep)
        return Path(file)

    def _data_uri(self, uri: str, limit: int, where: str) -> bytes:
        """Decode a base64 data URI whose content may be at most ``limit`` bytes (checked before decoding)."""
        head, sep, payload = uri.partition(",")
        if not sep or not head.endswith(";base64"):
            raise self.fail(f"{where} has a data URI that is not base64", "embed the data as base64")
        if len(payload) * 3 // 4 > limit + 3 * 4096:  # base64 of the declared bytes, some slack for line breaks
            raise self.fail(f"{where} has a data URI of about {len(payload) * 3 // 4} bytes for {limit} declared")
        try:
            return base64.b64decode(payload)
        except ValueError:  # binascii.Error
            raise self.fail(f"{where} has a malformed data URI") from None

    def buffer_view(self, index: int) -> tuple[bytes, int, int, int | None]:
        """(buffer bytes, start, length, stride) of a view; its bounds in the buffer are checked already."""
        bv = self.raw["bufferViews"][index]
        return self.buffer(bv["buffer"]), bv.get("byteOffset") or 0, bv["byteLength"], bv.get("byteStride")

    def accessor_spec(self, index: int | None, what: str, types: tuple[str, ...] | None = None,
                      components: tuple[int, ...] | None = None, count: int | None = None) -> dict:  # fmt: skip
        """The accessor's JSON after checking it is what ``what`` needs (type, componentType, count)."""
        if index is None:
            raise self.fail(f"{what} has no accessor")
        acc = self.raw["accessors"][index]
        if types is not None and acc["type"] not in types:
            raise self.fail(f"accessors[{index}] ({what}) is a {acc['type']}, not {' or '.join(types)}")
        if components is not None and acc["componentType"] not in components:
            names = ", ".join(_COMPONENT_NAMES[c] for c in components)
            raise self.fail(f"accessors[{index}] ({what}) has componentType {acc['componentType']}, not {names}")
        if count is not None and acc["count"] != count:
            raise self.fail(f"accessors[{index}] ({what}) has {acc['count']} elements where {count} are needed")
        check_accessor_bounds(self.path, self.raw, index, what)
        return acc

    def accessor(self, index: int | None, what: str, types: tuple[str, ...] | None = None,
                 components: tuple[int, ...] | None = None, count: int | None = None,
                 finite: bool = True, bound: float = MAX_ABS) -> np.ndarray:  # fmt: skip
        """Accessor data as ``(count, n_components)`` (float64 if normalised or float).

        ``types``, ``components`` and ``count`` are what ``what`` allows (checked before reading); with
        ``finite`` a float accessor holding NaN/inf or values beyond ``bound`` is refused.
        """
        acc = self.accessor_spec(index, what, types, components, count)
        dtype, norm = _COMPONENT[acc["componentType"]]
        n_comp = _N_COMPONENTS[acc["type"]]
        count = acc["count"]
        item = np.dtype(dtype).itemsize * n_comp
        if acc.get("bufferView") is None:
            out = np.zeros((count, n_comp), dtype=dtype)  # the spec's zeros; count capped by check_document
        else:
            data, start, _, stride = self.buffer_view(acc["bufferView"])
            stride = stride or item
            nbytes = (count - 1) * stride + item  # inside the view: check_document
            raw = np.frombuffer(data, dtype=np.uint8, count=nbytes, offset=start + (acc.get("byteOffset") or 0))
            rows = np.lib.stride_tricks.as_strided(raw, shape=(count, item), strides=(stride, 1), writeable=False)
            out = np.ascontiguousarray(rows).view(dtype).reshape(count, n_comp)
        sp = acc.get("sparse")
        if sp is not None:
            out = out.copy()
            idx = self._sparse_part(sp["indices"], sp["count"], 1, _COMPONENT[sp["indices"]["componentType"]][0])
            vals = self._sparse_part(sp["values"], sp["count"], n_comp, dtype)
            idx = idx.ravel().astype(np.int64)
            if idx.max() >= count:
                raise self.fail(f"accessors[{index}] ({what}) has sparse index {int(idx.max())} of {count} elements")
            out[idx] = vals
        if norm is not None and acc.get("normalized"):
            return np.maximum(out.astype(np.float64) / norm, -1.0)
        if dtype == np.float32:
            out = out.astype(np.float64)
            if finite and not np.all(np.abs(out) <= bound):  # NaN fails too
                bad = int(np.flatnonzero(~np.all(np.abs(out) <= bound, axis=1))[0])
                raise self.fail(f"accessors[{index}] ({what}) has NaN/inf or values beyond ±{bound:g} (element {bad})")
        return out

    def _sparse_part(self, part: dict, count: int, n_comp: int, dtype) -> np.ndarray:
        data, start, _, _ = self.buffer_view(part["bufferView"])  # bounds: check_document
        offset = start + (part.get("byteOffset") or 0)
        return np.frombuffer(data, dtype=np.dtype(dtype), count=count * n_comp, offset=offset).reshape(count, n_comp)

    def image(self, index: int) -> np.ndarray | None:
        """Decoded image ``(H, W, 4)`` float64 in [0, 1] (sRGB-encoded), or None if unreadable."""
        if index in self._images:
            return self._images[index]
        from PIL import Image

        img = self.raw["images"][index]
        where = f"images[{index}]"
        uri = img.get("uri")
        if img.get("bufferView") is not None:
            data, start, length, _ = self.buffer_view(img["bufferView"])
            raw = data[start : start + length]
        elif uri and uri.startswith("data:"):
            raw = self._data_uri(uri, MAX_BUFFER_BYTES, where)
        elif uri:
            file = self.local_file(uri, where)
            if not file.is_file():
                raise self.fail(f"{where} refers to {uri!r}, which is missing",
                                f"put {file.name} beside {self.path.name}")  # fmt: skip
            raw = file.read_bytes()
        else:
            return None
        try:
            with Image.open(io.BytesIO(raw)) as im:
                w, h = im.size
                if w * h > MAX_TEXTURE_PIXELS:  # checked before the pixels are decoded
                    raise self.fail(f"{where} is {w}x{h} pixels, over the limit of {MAX_TEXTURE_PIXELS} pixels",
                                    "resize the texture to at most 4096x4096")  # fmt: skip
                pixels = np.asarray(im.convert("RGBA"), dtype=np.float64) / 255.0
        except BadFileError:
            raise
        except Exception as e:  # PIL raises assorted errors (and DecompressionBombError) on broken images
            raise self.fail(f"{where} cannot be decoded ({_first_line(e)})") from None
        self._images[index] = pixels
        return pixels
