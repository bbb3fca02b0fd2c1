"""Checks of a glTF document's JSON before anything is read or allocated from it.

:func:`check_document` walks the parsed JSON once and refuses, with one :class:`~drawover.errors.BadFileError`
line naming the field, anything the reader would trip over: a wrong type, a missing required field, an index
out of range, a non-finite or out-of-range number, a buffer view outside its buffer, an accessor outside its
buffer view, a componentType/type pair the glTF 2.0 specification does not allow. After it passes, every
size the reader will allocate from is known to be backed by bytes the file declares (and the reader checks
that the bytes exist) or to be under a fixed limit.

Limits (a character this tool can animate is far below each):

- :data:`MAX_BUFFER_BYTES`: one buffer (1 GiB);
- :data:`MAX_VIRTUAL_VALUES`: values of an accessor with no bufferView, which the specification fills with
  zeros (its count is then not backed by any byte of the file, so it is capped: 2**24 values, 128 MiB as float64);
- :data:`MAX_ARRAY`: entries of any array of the document (nodes, accessors ...);
- :data:`MAX_ABS`: magnitude of a node's translation or matrix entry, a camera number, and (in the reader) of
  any float an accessor holds (1e7: ten kilometres in millimetres), :data:`MAX_SCALE` of a node's scale (1e4;
  0 is allowed, as files hide parts with it; a node *matrix* must keep every scale above :data:`MIN_SCALE`,
  1e-6, to be split into translation, rotation and scale), so that posed vertices stay in a range where
  float64 framing and rasterising keep their precision.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from drawover.errors import BadFileError, file_error

MAX_BUFFER_BYTES = 2**30
MAX_VIRTUAL_VALUES = 2**24
MAX_ARRAY = 2**20
MAX_ABS = 1e7
MAX_SCALE = 1e4
MIN_SCALE = 1e-6
MAX_DEPTH = 64

COMPONENT_SIZE = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
N_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
ARRAYS = ("accessors", "animations", "buffers", "bufferViews", "cameras", "images", "materials", "meshes",
           "nodes", "samplers", "scenes", "skins", "textures")  # fmt: skip
_FIX = "re-export the file from your DCC tool"


class _Checker:
    """One walk over the JSON of a glTF document; private, use :func:`check_document`."""

    def __init__(self, path: Path, raw: dict) -> None:
        self.path, self.raw = path, raw

    def fail(self, where: str, problem: str, fix: str = _FIX) -> BadFileError:
        return file_error(self.path, f"{where} {problem}", fix)

    # -- typed fields

    def obj(self, v, where: str) -> dict:
        if not isinstance(v, dict):
            raise self.fail(where, f"must be a JSON object, not {_kind(v)}")
        return v

    def items(self, v, where: str, required: bool = False) -> list:
        """A list of objects (an empty or absent one is ``[]`` unless ``required``)."""
        if v is None and not required:
            return []
        if not isinstance(v, list) or (required and not v):
            raise self.fail(where, f"must be a non-empty list of objects, not {_kind(v)}")
        if len(v) > MAX_ARRAY:
            raise self.fail(where, f"has {len(v)} entries, over the limit of {MAX_ARRAY}")
        for i, x in enumerate(v):
            self.obj(x, f"{where}[{i}]")
        return v

    def integer(self, d: dict, key: str, where: str, lo: int = 0, hi: int = 2**53, required: bool = False):
        v = d.get(key)
        if v is None:
            if required:
                raise self.fail(_at(where, key), "is missing")
            return None
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(_at(where, key), f"must be an integer, not {_kind(v)}")
        if not lo <= v <= hi:
            raise self.fail(_at(where, key), f"= {_short(v)} is outside {lo}..{hi}")
        return v

    def index(self, d: dict, key: str, where: str, array: str, required: bool = False):
        n = len(self.raw.get(array) or [])
        v = d.get(key)
        if v is None and not required:
            return None
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < n:
            raise self.fail(_at(where, key), f"= {_short(v)} is not an index of {array} (it has {n})")
        return v

    def indices(self, d: dict, key: str, where: str, array: str, required: bool = False) -> list[int]:
        v = d.get(key)
        if v is None and not required:
            return []
        if not isinstance(v, list) or (required and not v):
            raise self.fail(_at(where, key), f"must be a non-empty list of {array} indices, not {_kind(v)}")
        n = len(self.raw.get(array) or [])
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x < n:
                raise self.fail(f"{_at(where, key)}[{i}]", f"= {_short(x)} is not an index of {array} (it has {n})")
        if len(set(v)) != len(v):
            raise self.fail(_at(where, key), "lists an index twice")
        return v

    def numbers(self, d: dict, key: str, where: str, length: int | None = None, bound: float = math.inf):
        v = d.get(key)
        if v is None:
            return None
        if not isinstance(v, list) or (length is not None and len(v) != length):
            want = f"a list of {length} numbers" if length else "a list of numbers"
            raise self.fail(_at(where, key), f"must be {want}, not {_kind(v)}")
        for i, x in enumerate(v):
            self._finite(x, f"{_at(where, key)}[{i}]", bound)
        return v

    def number(self, d: dict, key: str, where: str, required: bool = False, bound: float = MAX_ABS):
        v = d.get(key)
        if v is None:
            if required:
                raise self.fail(_at(where, key), "is missing")
            return None
        return self._finite(v, _at(where, key), bound)

    def _finite(self, x, where: str, bound: float) -> float:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise self.fail(where, f"must be a number, not {_kind(x)}")
        if not math.isfinite(x) or abs(x) > bound:  # huge ints: abs() is exact, no float conversion
            raise self.fail(where, f"= {_short(x)} is not a finite number within ±{bound:g}")
        return float(x)

    def string(self, d: dict, key: str, where: str, required: bool = False, allowed: tuple | None = None):
        v = d.get(key)
        if v is None and not required:
            return None
        if not isinstance(v, str):
            raise self.fail(_at(where, key), f"must be a string, not {_kind(v)}")
        if allowed is not None and v not in allowed:
            raise self.fail(_at(where, key), f"= {_short(v)} is not one of {', '.join(allowed)}")
        return v

    def sub(self, d: dict, key: str, where: str, check: Callable[[dict, str], None], required: bool = False):
        v = d.get(key)
        if v is None:
            if required:
                raise self.fail(_at(where, key), "is missing")
            return
        check(self.obj(v, _at(where, key)), _at(where, key))

    # -- the document

    def document(self) -> None:
        raw = self.raw
        asset = self.obj(raw.get("asset"), "asset")
        version = asset.get("version")
        if not isinstance(version, (str, int, float)) or isinstance(version, bool) or not str(version).startswith("2"):
            raise file_error(self.path, f"asset.version is {_short(version)}, only glTF 2.0 is supported",
                             "re-export as glTF 2.0")  # fmt: skip
        for name in ARRAYS:
            self.items(raw.get(name), name)
        self.index(raw, "scene", "", "scenes")
        for name in ARRAYS:
            check = getattr(self, f"_{name}")
            for i, item in enumerate(raw.get(name) or []):
                check(item, f"{name}[{i}]")

    def _buffers(self, b: dict, where: str) -> None:
        self.string(b, "uri", where)
        self.integer(b, "byteLength", where, 1, MAX_BUFFER_BYTES, required=True)

    def _bufferViews(self, v: dict, where: str) -> None:
        b = self.index(v, "buffer", where, "buffers", required=True)
        offset = self.integer(v, "byteOffset", where) or 0
        length = self.integer(v, "byteLength", where, 1, MAX_BUFFER_BYTES, required=True)
        stride = self.integer(v, "byteStride", where, 4, 252)
        if stride is not None and stride % 4:
            raise self.fail(f"{where}.byteStride", f"= {stride} is not a multiple of 4")
        have = self.raw["buffers"][b]["byteLength"]
        if offset + length > have:
            raise self.fail(where, f"spans bytes {offset}..{offset + length} but buffers[{b}] has byteLength {have}")

    def _accessors(self, a: dict, where: str) -> None:
        self.index(a, "bufferView", where, "bufferViews")
        self.integer(a, "byteOffset", where)
        ct = self.integer(a, "componentType", where, 0, 2**32, required=True)
        if ct not in COMPONENT_SIZE:
            raise self.fail(f"{where}.componentType", f"= {ct} is not a glTF component type")
        t = self.string(a, "type", where, required=True, allowed=tuple(N_COMPONENTS))
        if t.startswith("MAT") and COMPONENT_SIZE[ct] < 4:
            raise self.fail(where, f"is a {t} of {COMPONENT_SIZE[ct]}-byte components (padded columns), "
                                   "which is not supported", "export matrices as floats")  # fmt: skip
        if not isinstance(a.get("normalized", False), bool):
            raise self.fail(f"{where}.normalized", "must be true or false")
        count = self.integer(a, "count", where, 1, required=True)
        self.sub(a, "sparse", where, lambda s, w: self._sparse(s, w, count))

    def _sparse(self, s: dict, where: str, count: int) -> None:
        self.integer(s, "count", where, 1, count, required=True)
        self.sub(s, "indices", where, self._sparse_indices, required=True)
        self.sub(s, "values", where, self._sparse_values, required=True)

    def _sparse_indices(self, d: dict, where: str) -> None:
        self.index(d, "bufferView", where, "bufferViews", required=True)
        self.integer(d, "byteOffset", where)
        ct = self.integer(d, "componentType", where, 0, 2**32, required=True)
        if ct not in (5121, 5123, 5125):
            raise self.fail(f"{where}.componentType", f"= {ct} is not an unsigned integer type")

    def _sparse_values(self, d: dict, where: str) -> None:
        self.index(d, "bufferView", where, "bufferViews", required=True)
        self.integer(d, "byteOffset", where)

    def accessor_bounds(self, a: dict, where: str) -> None:
        """The accessor's elements (and sparse parts) lie inside their buffer views, or are capped."""
        size, n = COMPONENT_SIZE[a["componentType"]], N_COMPONENTS[a["type"]]
        item, count = size * n, a["count"]
        if a.get("bufferView") is None:
            if count * n > MAX_VIRTUAL_VALUES:
                raise self.fail(where, f"has no bufferView and count {count}: {count * n} zero values is over the "
                                       f"limit of {MAX_VIRTUAL_VALUES}")  # fmt: skip
        else:
            view = self.raw["bufferViews"][a["bufferView"]]
            stride = view.get("byteStride") or item
            if stride < item:
                raise self.fail(where, f"has {item}-byte elements but bufferViews[{a['bufferView']}].byteStride "
                                       f"is {stride}")  # fmt: skip
            need = (a.get("byteOffset") or 0) + (count - 1) * stride + item
            if need > view["byteLength"]:
                raise self.fail(where, f"is out of bounds: its {count} elements need {need} bytes of "
                                       f"bufferViews[{a['bufferView']}], which has {view['byteLength']}")  # fmt: skip
        sp = a.get("sparse")
        if sp is not None:
            for part, width in (("indices", COMPONENT_SIZE[sp["indices"]["componentType"]]), ("values", item)):
                d = sp[part]
                view = self.raw["bufferViews"][d["bufferView"]]
                need = (d.get("byteOffset") or 0) + sp["count"] * width
                if need > view["byteLength"]:
                    raise self.fail(f"{where}.sparse.{part}", f"needs {need} bytes of bufferViews[{d['bufferView']}], "
                                                              f"which has {view['byteLength']}")  # fmt: skip

    def _nodes(self, n: dict, where: str) -> None:
        self.indices(n, "children", where, "nodes")
        for key, array in (("mesh", "meshes"), ("skin", "skins"), ("camera", "cameras")):
            self.index(n, key, where, array)
        self.string(n, "name", where)
        self.numbers(n, "matrix", where, 16, MAX_ABS)
        self.numbers(n, "translation", where, 3, MAX_ABS)
        r = self.numbers(n, "rotation", where, 4, 1e3)
        if r is not None and not sum(x * x for x in r) > 1e-12:
            raise self.fail(f"{where}.rotation", "is a zero quaternion", "write a unit quaternion (x, y, z, w)")
        self.numbers(n, "scale", where, 3, MAX_SCALE)  # 0 is allowed: files hide parts with it
        self.numbers(n, "weights", where, bound=MAX_ABS)

    def _meshes(self, m: dict, where: str) -> None:
        self.string(m, "name", where)
        self.numbers(m, "weights", where, bound=MAX_ABS)
        for p, prim in enumerate(self.items(m.get("primitives"), f"{where}.primitives", required=True)):
            w = f"{where}.primitives[{p}]"
            self._attributes(prim.get("attributes"), f"{w}.attributes", required=True)
            self.index(prim, "indices", w, "accessors")
            self.index(prim, "material", w, "materials")
            self.integer(prim, "mode", w, 0, 6)
            for t, tgt in enumerate(self.items(prim.get("targets"), f"{w}.targets")):
                self._attributes(tgt, f"{w}.targets[{t}]")

    def _attributes(self, v, where: str, required: bool = False) -> None:
        d = self.obj(v, where)
        if required and "POSITION" not in d:
            raise self.fail(where, "has no POSITION", "export the mesh with its vertex positions")
        for key in d:
            if not isinstance(key, str) or not key:
                raise self.fail(where, f"has an attribute named {_short(key)}")
            self.index(d, key, where, "accessors", required=True)
            if key.startswith(("JOINTS_", "WEIGHTS_", "TEXCOORD_", "COLOR_")):
                set_no = key.split("_", 1)[1]
                if not (set_no.isascii() and set_no.isdigit() and len(set_no) <= 2):
                    raise self.fail(_at(where, key), "is not a valid attribute name (NAME_n, n a set number)")

    def _skins(self, s: dict, where: str) -> None:
        self.indices(s, "joints", where, "nodes", required=True)
        self.index(s, "inverseBindMatrices", where, "accessors")
        self.index(s, "skeleton", where, "nodes")
        self.string(s, "name", where)

    def _animations(self, a: dict, where: str) -> None:
        self.string(a, "name", where)
        samplers = self.items(a.get("samplers"), f"{where}.samplers", required=True)
        for i, smp in enumerate(samplers):
            w = f"{where}.samplers[{i}]"
            self.index(smp, "input", w, "accessors", required=True)
            self.index(smp, "output", w, "accessors", required=True)
            self.string(smp, "interpolation", w, allowed=("LINEAR", "STEP", "CUBICSPLINE"))
        for i, ch in enumerate(self.items(a.get("channels"), f"{where}.channels", required=True)):
            w = f"{where}.channels[{i}]"
            self.integer(ch, "sampler", w, 0, len(samplers) - 1, required=True)
            tgt = self.obj(ch.get("target"), f"{w}.target")
            self.index(tgt, "node", f"{w}.target", "nodes")
            self.string(tgt, "path", f"{w}.target", required=True)

    def _scenes(self, s: dict, where: str) -> None:
        self.indices(s, "nodes", where, "nodes")
        self.string(s, "name", where)

    def _images(self, im: dict, where: str) -> None:
        self.string(im, "uri", where)
        self.string(im, "mimeType", where)
        self.index(im, "bufferView", where, "bufferViews")

    def _textures(self, t: dict, where: str) -> None:
        self.index(t, "source", where, "images")
        self.index(t, "sampler", where, "samplers")

    def _samplers(self, s: dict, where: str) -> None:
        for key in ("wrapS", "wrapT", "magFilter", "minFilter"):
            self.integer(s, key, where, 0, 2**16)

    def _materials(self, m: dict, where: str) -> None:
        self.string(m, "name", where)
        self.sub(m, "pbrMetallicRoughness", where, self._pbr)

    def _pbr(self, p: dict, where: str) -> None:
        self.numbers(p, "baseColorFactor", where, 4, MAX_ABS)
        self.sub(p, "baseColorTexture", where, self._texture_info)

    def _texture_info(self, t: dict, where: str) -> None:
        self.index(t, "index", where, "textures", required=True)
        self.integer(t, "texCoord", where, 0, 99)

    def _cameras(self, c: dict, where: str) -> None:
        self.string(c, "name", where)
        kind = self.string(c, "type", where, allowed=("perspective", "orthographic"))
        self.sub(c, "perspective", where, self._perspective, required=kind == "perspective")
        self.sub(c, "orthographic", where, self._orthographic, required=kind == "orthographic")

    def _perspective(self, p: dict, where: str) -> None:
        yfov = self.number(p, "yfov", where, required=True)
        if not 0 < yfov < math.pi:
            raise self.fail(f"{where}.yfov", f"= {yfov} is not an angle in (0, pi) radians")
        aspect = self.number(p, "aspectRatio", where)
        if aspect is not None and aspect <= 0:
            raise self.fail(f"{where}.aspectRatio", f"= {aspect} is not positive")
        self._near_far(p, where, positive_near=True)

    def _orthographic(self, o: dict, where: str) -> None:
        for key in ("xmag", "ymag"):
            if self.number(o, key, where, required=True) == 0:
                raise self.fail(_at(where, key), "is zero")
        self._near_far(o, where, positive_near=False)

    def _near_far(self, d: dict, where: str, positive_near: bool) -> None:
        near = self.number(d, "znear", where, required=True)
        far = self.number(d, "zfar", where, required=not positive_near)
        if near < 0 or (positive_near and near == 0) or (far is not None and far <= near):
            raise self.fail(where, f"has znear {near} and zfar {far}: need 0 {'<' if positive_near else '<='} "
                                   "znear < zfar")  # fmt: skip


def check_document(path: Path, raw: dict) -> None:
    """Refuse a glTF document whose JSON the reader cannot trust.

    Parameters
    ----------
    path : Path
        The file, for the message.
    raw : dict
        The parsed JSON (of a .gltf or of a GLB's JSON chunk).

    Raises
    ------
    BadFileError
        Naming the first offending field and what is wrong with it.
    """
    _Checker(path, raw).document()


def check_accessor_bounds(path: Path, raw: dict, index: int, what: str) -> None:
    """Refuse accessor ``index`` (read as ``what``) if its elements or sparse parts overrun their buffer views,
    or, with no buffer view, if it declares more than :data:`MAX_VIRTUAL_VALUES` zeros.

    ``raw`` must have passed :func:`check_document`.
    """
    _Checker(path, raw).accessor_bounds(raw["accessors"][index], f"accessors[{index}] ({what})")


def json_depth(value, limit: int = MAX_DEPTH) -> int:
    """Nesting depth of parsed JSON, walked without recursion; stops counting past ``limit``."""
    depth, stack = 0, [(value, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, (dict, list)):
            depth = max(depth, d)
            if depth > limit:
                return depth
            stack.extend((x, d + 1) for x in (v.values() if isinstance(v, dict) else v))
    return depth


def _kind(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return f"the number {_short(v)}"
    if isinstance(v, str):
        return f"the string {_short(v)}"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    return "an object"


def _short(v) -> str:
    """A value for a message, short even for a 5,000-digit integer or a data URI."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 10**15:
        return f"an integer of about {int(abs(v).bit_length() * 0.30103) + 1} digits"  # str() refuses 4,300+
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _at(where: str, key: str) -> str:
    """The path of field ``key`` of the object at ``where`` (a top-level field: just its name)."""
    return f"{where}.{key}" if where else key
