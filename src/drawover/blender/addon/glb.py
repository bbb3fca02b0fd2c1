"""Read a binary glTF (``.glb``) as its JSON document and numpy arrays, inside Blender.

The add-on does not import drawover (it runs in Blender's own Python), so it reads drawover's output with this
small reader: the JSON chunk, the binary chunk and accessors (strided, normalized and sparse ones included).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


class GlbError(Exception):
    """The file is not a binary glTF this reader understands; the message names the file."""


class Glb:
    """A ``.glb`` file's document and binary chunk.

    Attributes
    ----------
    path : pathlib.Path
    doc : dict
        The glTF JSON.
    blob : bytes
        The binary chunk (buffer 0).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        data = self.path.read_bytes()
        if len(data) < 20 or data[:4] != b"glTF":
            raise GlbError(f"{self.path}: not a binary glTF (.glb) file")
        n_json, kind = struct.unpack_from("<II", data, 12)
        if kind != 0x4E4F534A:
            raise GlbError(f"{self.path}: the first chunk is not JSON")
        self.doc = json.loads(data[20 : 20 + n_json])
        at = 20 + n_json
        self.blob = b""
        if len(data) >= at + 8:
            n_bin, kind = struct.unpack_from("<II", data, at)
            if kind == 0x004E4942:
                self.blob = data[at + 8 : at + 8 + n_bin]

    def _view(self, view_index: int, offset: int, count: int, dtype: np.dtype, width: int) -> np.ndarray:
        view = self.doc["bufferViews"][view_index]
        if view.get("buffer", 0) != 0:
            raise GlbError(f"{self.path}: buffer views outside the .glb's own binary chunk are not read")
        start = view.get("byteOffset", 0) + offset
        item = np.dtype(dtype).itemsize * width
        stride = view.get("byteStride", item)
        if count == 0:
            return np.zeros((0, width), dtype)
        raw = np.frombuffer(self.blob, np.uint8, stride * (count - 1) + item, start)
        rows = np.lib.stride_tricks.as_strided(raw, (count, item), (stride, 1))
        return np.ascontiguousarray(rows).view(dtype).reshape(count, width)

    def accessor(self, index: int) -> np.ndarray:
        """Accessor ``index`` as ``(count, width)`` float64 (normalized integers scaled to [0, 1] or [-1, 1])."""
        acc = self.doc["accessors"][index]
        dtype = np.dtype(_COMPONENTS[acc["componentType"]])
        width = _WIDTH[acc["type"]]
        count = acc["count"]
        if "bufferView" in acc:
            out = self._view(acc["bufferView"], acc.get("byteOffset", 0), count, dtype, width).astype(np.float64)
        else:
            out = np.zeros((count, width))
        sparse = acc.get("sparse")
        if sparse:
            si, sv = sparse["indices"], sparse["values"]
            kind = _COMPONENTS[si["componentType"]]
            idx = self._view(si["bufferView"], si.get("byteOffset", 0), sparse["count"], kind, 1)
            val = self._view(sv["bufferView"], sv.get("byteOffset", 0), sparse["count"], dtype, width)
            out[idx[:, 0].astype(np.int64)] = val
        if acc.get("normalized") and dtype.kind in "iu":
            info = np.iinfo(dtype)
            out = np.maximum(out / info.max, -1.0)
        return out

    def animation_index(self, name: str) -> int:
        """Index of the animation called ``name``."""
        for i, anim in enumerate(self.doc.get("animations", [])):
            if anim.get("name") == name:
                return i
        names = [a.get("name") for a in self.doc.get("animations", [])]
        raise GlbError(f"{self.path}: no animation named {name!r} (it has {names})")
