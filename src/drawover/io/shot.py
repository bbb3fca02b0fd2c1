"""The shot file ``drawover.shot/1``: read, validate, resolve against the character, write back.

A shot names a character file and one of its clips, a frame rate and frame range, a camera, and the
example drawings with their timing, pose edit and correspondence anchors (docs/shot-format.md).

Reading happens in two steps:

1. :func:`load_shot` (or :func:`shot_from_dict`) checks syntax and schema: JSON syntax, unknown or
   duplicate keys at every level, types, required fields, ranges that need no character (negative
   frames, ``t`` outside [0, 1], ...). It returns a :class:`Shot` whose paths are absolute, resolved
   against the shot file's folder.
2. :func:`validate_shot` checks the shot against the loaded character and clip: joints, vertices and
   edges that exist, frames inside the clip, drawing files that exist and match the image size,
   anchors inside the image.

:func:`open_shot` does both and loads the character and clip in between. Every problem raises a
:class:`~drawover.errors.BadShotError` whose message reads
``<shot file>: <JSON path> = <value>: <what is wrong>; <what to do>``.

:func:`save_shot` writes the canonical form atomically; ``load -> save -> load`` gives an equal shot.
"""

from __future__ import annotations

import difflib
import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from drawover.errors import BadShotError
from drawover.io.files import atomic_write_text
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.view.camera import Camera, look_at_camera, orthographic

FORMAT = "drawover.shot/1"
"""The format string this module reads and writes."""

DEFAULT_WIDTH = 640
DEFAULT_HEIGHT = 480
DEFAULT_FPS = 24.0
DEFAULT_YFOV_DEG = 35.0
MAX_IMAGE_SIDE = 8192
RASTER_SUFFIXES = (".png", ".jpg", ".jpeg")
VECTOR_SUFFIXES = (".svg",)

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
_ZERO3: Vec3 = (0.0, 0.0, 0.0)


# --------------------------------------------------------------------------------------------------
# Data model
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class JointOffset:
    """The pose change of one joint at an example frame (all offsets at full strength, at ``te``).

    Attributes
    ----------
    rotvec : (3,) tuple of float
        Rotation vector (axis times angle, radians) in the joint's local frame; the edited rotation is
        ``R0(t) @ Exp(h * rotvec)``. Any length is allowed (more than pi turns further).
    translation : (3,) tuple of float
        Offset added to the joint's local translation, in its parent's frame and the file's units:
        for a child joint this lengthens, shortens or moves the segment from its parent.
    scale : (3,) tuple of float
        Offset added to the joint's local scale (``0`` = unchanged; ``0.2`` = 20 % larger).
    """

    rotvec: Vec3 = _ZERO3
    translation: Vec3 = _ZERO3
    scale: Vec3 = _ZERO3


@dataclass(frozen=True)
class PoseEdit:
    """The pose change an example makes at its frame.

    Attributes
    ----------
    joints : mapping of str to JointOffset
        Offsets per skeleton node name. Treat as read-only.
    root_offset : (3,) tuple of float
        World-space offset (file units) added to the character's root position.
    """

    joints: Mapping[str, JointOffset] = field(default_factory=dict)
    root_offset: Vec3 = _ZERO3

    @property
    def is_identity(self) -> bool:
        """True when the edit changes nothing."""
        return self.root_offset == _ZERO3 and all(j == JointOffset() for j in self.joints.values())


@dataclass(frozen=True)
class Anchor:
    """A mesh point paired with a drawing position.

    Exactly one of ``vertex`` and ``edge`` is set.

    Attributes
    ----------
    vertex : int or None
        Vertex index over the character's skinned primitives concatenated in file order.
    edge : (2,) tuple of int or None
        Two distinct vertex indices joined by a triangle edge; the point is ``(1 - t) * a + t * b``.
    t : float
        Fraction along ``edge`` from its first vertex, in [0, 1]; ``0.0`` for a vertex anchor.
    xy : (2,) tuple of float
        Position in the drawing, pixels (x right, y down, origin at the image's top-left corner).
    """

    vertex: int | None
    edge: tuple[int, int] | None
    t: float
    xy: Vec2


@dataclass(frozen=True)
class Example:
    """One drawing at one frame, with its timing, pose edit and correspondences.

    Attributes
    ----------
    frame : int
        The example frame ``te`` (shot frames at the shot's fps).
    drawing : pathlib.Path
        Absolute path of the drawing (written relative to the shot file).
    before, after : int
        Ease-in and ease-out lengths in frames (``Δb``, ``Δa``). The change grows from nothing at
        ``te - before`` to full strength at ``te`` and fades out to nothing at ``te + after``.
        ``0`` means no easing on that side: the change is at full strength at ``te`` and absent on
        every frame on that side (``before = after = 0`` changes one frame only, like a smear).
    pose : PoseEdit or "auto"
        The pose change at ``te``, or ``"auto"`` to fit it to the drawing (and the anchors, if any).
    anchors : tuple of Anchor or "auto"
        Correspondences placed by the user (snapped to lines and ink by the pipeline), or ``"auto"``.
    pairs : tuple of Anchor
        Dense correspondences made by another program, used exactly as given.
    """

    frame: int
    drawing: Path
    before: int
    after: int
    pose: PoseEdit | Literal["auto"] = field(default_factory=PoseEdit)
    anchors: tuple[Anchor, ...] | Literal["auto"] = ()
    pairs: tuple[Anchor, ...] = ()

    @property
    def span(self) -> tuple[int, int]:
        """Frames ``(te - before, te + after)`` over which the change is on, inclusive, not clamped.

        The ends may lie outside the shot or the clip: the ease keeps its shape and is simply cut
        off there (see docs/shot-format.md).
        """
        return self.frame - self.before, self.frame + self.after


@dataclass(frozen=True)
class CameraSpec:
    """The camera as the shot file gives it; :func:`resolve_camera` turns it into a :class:`Camera`.

    Attributes
    ----------
    kind : {"perspective", "orthographic", "gltf", "auto"}
        ``perspective``: look-at with ``eye``, ``target``, ``up``, ``yfov_deg``; ``orthographic``:
        look-at with ``ymag``; ``gltf``: the file's camera ``gltf_camera``; ``auto``: a three-quarter
        front view framing the shot's frames.
    width, height : int
        Image size in pixels; every raster drawing must have this size.
    eye, target, up : (3,) tuple of float or None
        World-space look-at (gluLookAt), for ``perspective`` and ``orthographic``.
    yfov_deg : float or None
        Vertical field of view in degrees (``perspective``).
    ymag : float or None
        Half the view's height in world units (``orthographic``).
    gltf_camera : str or int or None
        Name or index of a camera in the character file (``gltf``).
    """

    kind: Literal["perspective", "orthographic", "gltf", "auto"] = "auto"
    width: int = DEFAULT_WIDTH
    height: int = DEFAULT_HEIGHT
    eye: Vec3 | None = None
    target: Vec3 | None = None
    up: Vec3 | None = None
    yfov_deg: float | None = None
    ymag: float | None = None
    gltf_camera: str | int | None = None


@dataclass(frozen=True)
class RenderOptions:
    """How previews and frames of the shot are drawn.

    Attributes
    ----------
    lines_only : bool
        Draw only the black lines on white (the "drawing-like" style), not the cel-shaded colours.
    """

    lines_only: bool = False


@dataclass(frozen=True)
class Shot:
    """A parsed shot file (see docs/shot-format.md).

    Attributes
    ----------
    path : pathlib.Path
        Absolute path of the shot file; relative paths inside it are resolved against its folder.
    format : str
        Always ``"drawover.shot/1"``.
    character_path : pathlib.Path
        Absolute path of the character file (``.glb``, ``.gltf`` or ``.bvh``).
    clip : str or int
        Clip name or index in the character file.
    fps : float
        Frames per second at which the clip is sampled; all frame numbers use it.
    frames : (2,) tuple of int
        First and last frame of the shot, inclusive.
    camera : CameraSpec
    examples : tuple of Example
    layers : {"layered", "single"}
        One warp per bone (the method) or one warp for all correspondences (for comparison).
    render : RenderOptions
    """

    path: Path
    format: str
    character_path: Path
    clip: str | int
    fps: float
    frames: tuple[int, int]
    camera: CameraSpec
    examples: tuple[Example, ...] = ()
    layers: Literal["layered", "single"] = "layered"
    render: RenderOptions = field(default_factory=RenderOptions)

    @property
    def frame_indices(self) -> np.ndarray:
        """The shot's frames ``a..b``. ``(T,) int64``."""
        return np.arange(self.frames[0], self.frames[1] + 1, dtype=np.int64)


# --------------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------------

_MISSING: Any = object()


class _NonFinite:
    """Stands in for a JSON ``NaN`` / ``Infinity`` so the number check can name its field."""

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        return self.text


class _Obj(dict):
    """A JSON object that remembers keys given more than once."""

    duplicates: tuple[str, ...] = ()


def _show(value: Any) -> str:
    if isinstance(value, _NonFinite):
        return value.text
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, Path):
        return json.dumps(str(value))
    try:
        text = json.dumps(value, ensure_ascii=False, default=repr)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _error(src: object, where: str, problem: str, fix: str, value: Any = _MISSING) -> BadShotError:
    """``<src>: <where> = <value>: <problem>; <fix>`` as a :class:`BadShotError`."""
    loc = f"{src}: {where}" if where else f"{src}"
    if value is not _MISSING:
        loc += f" = {_show(value)}"
    return BadShotError(f"{loc}: {problem}; {fix}")


def _join(where: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{where}[{key}]"
    if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-]*", key):
        return f"{where}.{key}" if where else key
    return f"{where}[{json.dumps(key, ensure_ascii=False)}]"


def _suggest(word: str, choices: list[str] | tuple[str, ...], n: int = 3) -> str:
    close = difflib.get_close_matches(word, list(choices), n=n, cutoff=0.5)
    return ("did you mean " + " or ".join(repr(c) for c in close) + "?") if close else ""


# --------------------------------------------------------------------------------------------------
# Schema reading
# --------------------------------------------------------------------------------------------------


class _Reader:
    """Typed access to parsed JSON with errors that name the shot file and the field path."""

    def __init__(self, src: object) -> None:
        self.src = src

    def fail(self, where: str, problem: str, fix: str, value: Any = _MISSING) -> BadShotError:
        return _error(self.src, where, problem, fix, value)

    def obj(self, v: Any, where: str, required: tuple[str, ...], optional: tuple[str, ...]) -> Mapping[str, Any]:
        if not isinstance(v, dict):
            raise self.fail(where or "(top level)", f"is a {_json_type(v)}, not an object", "write {...}", v)
        for k in getattr(v, "duplicates", ()):
            raise self.fail(_join(where, k), "is given twice in the same object", "keep only one of them")
        allowed = required + optional
        for k in v:
            if k not in allowed:
                hint = _suggest(k, allowed, n=1)
                raise self.fail(
                    _join(where, k),
                    "is not a field of " + (where or "the shot") + (f" ({hint})" if hint else ""),
                    f"remove it or use one of {list(allowed)}",
                    v[k],
                )
        for k in required:
            if k not in v:
                raise self.fail(_join(where, k), "is missing", "add it (see docs/shot-format.md)")
        return v

    def integer(self, v: Any, where: str, minimum: int | None = None) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(where, f"is a {_json_type(v)}, not a whole number", "write an integer such as 12", v)
        if minimum is not None and v < minimum:
            raise self.fail(where, f"is below {minimum}", f"use a whole number >= {minimum}", v)
        return int(v)

    def number(self, v: Any, where: str) -> float:
        if isinstance(v, _NonFinite):
            raise self.fail(where, "is not a finite number", "write an ordinary number", v)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(where, f"is a {_json_type(v)}, not a number", "write a number", v)
        x = float(v)
        if not math.isfinite(x):
            raise self.fail(where, "is not a finite number", "write an ordinary number", v)
        return x

    def vec(self, v: Any, where: str, n: int) -> tuple[float, ...]:
        if not isinstance(v, list) or len(v) != n:
            form = "[x, y]" if n == 2 else "[x, y, z]" if n == 3 else f"a list of {n} numbers"
            raise self.fail(where, f"is not a list of {n} numbers", f"write {form}", v)
        return tuple(self.number(x, _join(where, i)) for i, x in enumerate(v))

    def string(self, v: Any, where: str) -> str:
        if not isinstance(v, str):
            raise self.fail(where, f"is a {_json_type(v)}, not a string", 'write it in double quotes: "..."', v)
        return v

    def boolean(self, v: Any, where: str) -> bool:
        if not isinstance(v, bool):
            raise self.fail(where, f"is a {_json_type(v)}, not true or false", "write true or false", v)
        return v

    def array(self, v: Any, where: str) -> list:
        if not isinstance(v, list):
            raise self.fail(where, f"is a {_json_type(v)}, not a list", "write [...]", v)
        return v


def _json_type(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int | float | _NonFinite):
        return "number"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "list"
    if isinstance(v, dict):
        return "object"
    return type(v).__name__


def _path_in(folder: Path, text: str) -> Path:
    return Path(os.path.normpath(os.path.join(folder, text.replace("\\", "/"))))


def _read_path(r: _Reader, v: Any, where: str, folder: Path) -> Path:
    text = r.string(v, where)
    if not text.strip():
        raise r.fail(where, "is empty", "give a file path, relative to the shot file's folder", v)
    return _path_in(folder, text)


def _read_camera(r: _Reader, v: Any) -> CameraSpec:
    where = "camera"
    if v == "auto":
        return CameraSpec("auto")
    if isinstance(v, str):
        raise r.fail(where, 'is a string other than "auto"', 'write "auto", {"gltf_camera": NAME} or a look-at', v)
    size = ("width", "height")
    if isinstance(v, dict) and "auto" in v:
        d = r.obj(v, where, ("auto",), size)
        if d["auto"] is not True:
            raise r.fail(_join(where, "auto"), "must be true", 'write "auto": true or give another camera', d["auto"])
        return CameraSpec("auto", *_read_size(r, d))
    if isinstance(v, dict) and "gltf_camera" in v:
        d = r.obj(v, where, ("gltf_camera",), size)
        name = d["gltf_camera"]
        w = _join(where, "gltf_camera")
        if isinstance(name, int) and not isinstance(name, bool):
            name = r.integer(name, w, minimum=0)
        elif not isinstance(name, str) or not name:
            raise r.fail(w, "is not a camera name or index", "give the glTF camera's name or its index", name)
        return CameraSpec("gltf", *_read_size(r, d), gltf_camera=name)
    if not isinstance(v, dict):
        raise r.fail(where, f"is a {_json_type(v)}", 'write "auto", {"gltf_camera": NAME} or a look-at object', v)
    if "ymag" in v and "yfov_deg" in v:
        raise r.fail(
            where, "has both yfov_deg (perspective) and ymag (orthographic)", "keep the one you mean", sorted(v)
        )
    ortho = "ymag" in v
    d = r.obj(v, where, ("eye", "target"), ("up", "ymag" if ortho else "yfov_deg", *size))
    eye = r.vec(d["eye"], _join(where, "eye"), 3)
    target = r.vec(d["target"], _join(where, "target"), 3)
    up = r.vec(d["up"], _join(where, "up"), 3) if "up" in d else (0.0, 1.0, 0.0)
    fwd = np.subtract(target, eye)
    if np.linalg.norm(fwd) < 1e-12:
        raise r.fail(
            _join(where, "target"), "is the same point as camera.eye", "move the eye or the target", d["target"]
        )
    if np.linalg.norm(np.cross(fwd / np.linalg.norm(fwd), up)) < 1e-9:
        raise r.fail(
            _join(where, "up"),
            "is zero or parallel to the viewing direction (target - eye)",
            "use an up vector across the view, usually [0, 1, 0]",
            d.get("up", [0, 1, 0]),
        )
    w, h = _read_size(r, d)
    if ortho:
        ymag = r.number(d["ymag"], _join(where, "ymag"))
        if not ymag > 0:
            raise r.fail(_join(where, "ymag"), "is not positive", "give half the view's height in world units", ymag)
        return CameraSpec("orthographic", w, h, eye, target, up, ymag=ymag)
    yfov = r.number(d["yfov_deg"], _join(where, "yfov_deg")) if "yfov_deg" in d else DEFAULT_YFOV_DEG
    if not 0.0 < yfov < 180.0:
        raise r.fail(_join(where, "yfov_deg"), "is not between 0 and 180 degrees", "use e.g. 35", yfov)
    return CameraSpec("perspective", w, h, eye, target, up, yfov_deg=yfov)


def _read_size(r: _Reader, d: Mapping[str, Any]) -> tuple[int, int]:
    out = []
    for key, default in (("width", DEFAULT_WIDTH), ("height", DEFAULT_HEIGHT)):
        if key not in d:
            out.append(default)
            continue
        n = r.integer(d[key], f"camera.{key}", minimum=1)
        if n > MAX_IMAGE_SIDE:
            raise r.fail(f"camera.{key}", f"is larger than {MAX_IMAGE_SIDE} pixels", "use a smaller image", n)
        out.append(n)
    return out[0], out[1]


def _read_anchor(r: _Reader, v: Any, where: str) -> Anchor:
    if isinstance(v, dict) and "edge" in v and "vertex" in v:
        raise r.fail(where, "has both vertex and edge", "give one of them: a vertex, or an edge with t", v)
    if isinstance(v, dict) and "edge" in v:
        d = r.obj(v, where, ("edge", "t", "xy"), ())
        we = _join(where, "edge")
        e = d["edge"]
        if not isinstance(e, list) or len(e) != 2:
            raise r.fail(we, "is not two vertex indices", "write [a, b] with two different vertex indices", e)
        a, b = (r.integer(x, _join(we, i), minimum=0) for i, x in enumerate(e))
        if a == b:
            raise r.fail(we, "names the same vertex twice", "give two different vertices, or use vertex", e)
        t = r.number(d["t"], _join(where, "t"))
        if not 0.0 <= t <= 1.0:
            raise r.fail(
                _join(where, "t"), "is outside [0, 1]", "give the fraction along the edge from its first vertex", t
            )
        vertex, edge = None, (a, b)
    else:
        if isinstance(v, dict) and "vertex" not in v and "t" not in v:
            raise r.fail(where, "has neither vertex nor edge", 'give "vertex": N or "edge": [a, b] with "t"', v)
        if isinstance(v, dict) and "t" in v and "vertex" in v:
            raise r.fail(
                _join(where, "t"), "only goes with edge", "remove t, or use edge: [a, b] instead of vertex", v["t"]
            )
        d = r.obj(v, where, ("vertex", "xy"), ())
        vertex, edge, t = r.integer(d["vertex"], _join(where, "vertex"), minimum=0), None, 0.0
    xy = r.vec(d["xy"], _join(where, "xy"), 2)
    return Anchor(vertex, edge, t, (xy[0], xy[1]))


def _read_anchor_list(r: _Reader, v: Any, where: str) -> tuple[Anchor, ...]:
    items = r.array(v, where)
    out = tuple(_read_anchor(r, a, _join(where, i)) for i, a in enumerate(items))
    seen: dict[tuple, int] = {}
    for i, a in enumerate(out):
        key = (a.vertex,) if a.vertex is not None else (*sorted(a.edge), a.t if a.edge[0] < a.edge[1] else 1.0 - a.t)
        if key in seen:
            raise r.fail(
                _join(where, i),
                f"is the same mesh point as {_join(where, seen[key])}",
                "give each mesh point once (two drawing positions for one point contradict each other)",
                items[i],
            )
        seen[key] = i
    return out


def _read_pose(r: _Reader, v: Any, where: str) -> PoseEdit | Literal["auto"]:
    if v == "auto":
        return "auto"
    if isinstance(v, str):
        raise r.fail(where, 'is a string other than "auto"', 'write "auto" or {"joints": {...}}', v)
    d = r.obj(v, where, (), ("joints", "root_offset"))
    joints: dict[str, JointOffset] = {}
    wj = _join(where, "joints")
    jmap = d.get("joints", {})
    if not isinstance(jmap, dict):
        raise r.fail(wj, f"is a {_json_type(jmap)}, not an object", 'write {"JointName": {"rotvec": [x, y, z]}}', jmap)
    for name, jv in r.obj(jmap, wj, (), tuple(jmap)).items():
        wn = _join(wj, name)
        if not name:
            raise r.fail(wn, "is an empty joint name", "give the skeleton joint's name", name)
        jd = r.obj(jv, wn, (), ("rotvec", "translation", "scale"))
        parts = {k: r.vec(jd[k], _join(wn, k), 3) for k in ("rotvec", "translation", "scale") if k in jd}
        joints[name] = JointOffset(**parts)
    root = r.vec(d["root_offset"], _join(where, "root_offset"), 3) if "root_offset" in d else _ZERO3
    return PoseEdit(joints, root)


def _read_example(r: _Reader, v: Any, where: str, folder: Path) -> Example:
    d = r.obj(v, where, ("frame", "drawing", "before", "after"), ("pose", "anchors", "pairs"))
    frame = r.integer(d["frame"], _join(where, "frame"), minimum=0)
    drawing = _read_path(r, d["drawing"], _join(where, "drawing"), folder)
    before = r.integer(d["before"], _join(where, "before"))
    after = r.integer(d["after"], _join(where, "after"))
    for key, n in (("before", before), ("after", after)):
        if n < 0:
            raise r.fail(
                _join(where, key), "is negative", f"give the {key} range in frames, 0 or more (0 = no easing)", n
            )
    pose = _read_pose(r, d["pose"], _join(where, "pose")) if "pose" in d else PoseEdit()
    anchors: tuple[Anchor, ...] | Literal["auto"]
    if d.get("anchors") == "auto":
        anchors = "auto"
    else:
        anchors = _read_anchor_list(r, d["anchors"], _join(where, "anchors")) if "anchors" in d else ()
    pairs = _read_anchor_list(r, d["pairs"], _join(where, "pairs")) if "pairs" in d else ()
    return Example(frame, drawing, before, after, pose, anchors, pairs)


def shot_from_dict(data: Any, path: str | Path) -> Shot:
    """Build a :class:`Shot` from parsed JSON, checking the schema.

    Parameters
    ----------
    data : dict
        The parsed shot file.
    path : str or pathlib.Path
        Where the shot file is (or will be): relative paths are resolved against its folder, and
        error messages name it.

    Raises
    ------
    BadShotError
        For unknown, duplicate or missing keys, wrong types, non-finite numbers, bad ranges.
    """
    shot_path = Path(os.path.abspath(path))
    folder = shot_path.parent
    r = _Reader(shot_path)
    top = r.obj(data, "", ("format", "character", "frames", "camera"), ("fps", "examples", "layers", "render"))
    fmt = top["format"]
    if fmt != FORMAT:
        if isinstance(fmt, str) and fmt.startswith("drawover.shot/"):
            raise r.fail(
                "format",
                f"is a version this drawover does not read (it reads {FORMAT!r})",
                "update drawover, or rewrite the file in the drawover.shot/1 form",
                fmt,
            )
        raise r.fail("format", "is not a drawover shot file format", f'write "format": "{FORMAT}"', fmt)
    ch = r.obj(top["character"], "character", ("path",), ("clip",))
    character_path = _read_path(r, ch["path"], "character.path", folder)
    clip: str | int = 0
    if "clip" in ch:
        c = ch["clip"]
        if isinstance(c, int) and not isinstance(c, bool):
            clip = r.integer(c, "character.clip", minimum=0)
        elif isinstance(c, str) and c:
            clip = c
        else:
            raise r.fail("character.clip", "is not a clip name or index", "give the clip's name or its index", c)
    fps = r.number(top["fps"], "fps") if "fps" in top else DEFAULT_FPS
    if not fps > 0:
        raise r.fail("fps", "is not positive", "give the frame rate in frames per second, e.g. 24", top["fps"])
    fr = top["frames"]
    if not isinstance(fr, list) or len(fr) != 2:
        raise r.fail("frames", "is not [first, last]", "write the inclusive frame range, e.g. [0, 47]", fr)
    a, b = (r.integer(x, f"frames[{i}]", minimum=0) for i, x in enumerate(fr))
    if b < a:
        raise r.fail("frames", "ends before it starts", "write [first, last] with first <= last", fr)
    camera = _read_camera(r, top["camera"])
    layers = r.string(top["layers"], "layers") if "layers" in top else "layered"
    if layers not in ("layered", "single"):
        raise r.fail(
            "layers", 'is neither "layered" nor "single"', 'use "layered" (one warp per bone) or "single"', layers
        )
    render = RenderOptions()
    if "render" in top:
        rd = r.obj(top["render"], "render", (), ("lines_only",))
        render = RenderOptions(lines_only=r.boolean(rd.get("lines_only", False), "render.lines_only"))
    examples_json = r.array(top.get("examples", []), "examples")
    examples = tuple(_read_example(r, e, f"examples[{i}]", folder) for i, e in enumerate(examples_json))
    first: dict[int, int] = {}
    for i, e in enumerate(examples):
        if e.frame in first:
            raise r.fail(
                f"examples[{i}].frame",
                f"is also the frame of examples[{first[e.frame]}]",
                "give one example per frame (merge the drawings or move one)",
                e.frame,
            )
        first[e.frame] = i
    return Shot(shot_path, FORMAT, character_path, clip, fps, (a, b), camera, examples, layers, render)  # type: ignore[arg-type]


def _pairs_hook(pairs: list[tuple[str, Any]]) -> _Obj:
    obj = _Obj()
    dup = []
    for k, v in pairs:
        if k in obj:
            dup.append(k)
        obj[k] = v
    obj.duplicates = tuple(dup)
    return obj


def _parse_float(text: str) -> float | _NonFinite:
    x = float(text)
    return x if math.isfinite(x) else _NonFinite(text)  # 1e400 overflows: keep the text for the message


def load_shot(path: str | Path) -> Shot:
    """Read and schema-check a ``drawover.shot/1`` file.

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    Shot
        With absolute paths, resolved against the shot file's folder.

    Raises
    ------
    BadShotError
        If the file is missing, not UTF-8 JSON, or breaks the schema (see :func:`shot_from_dict`).
        Checks that need the character are in :func:`validate_shot`.
    """
    p = Path(os.path.abspath(path))
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise BadShotError(f"{p}: shot file not found; check the path") from None
    except IsADirectoryError:
        raise BadShotError(f"{p}: is a folder, not a shot file; give the .json file") from None
    except UnicodeDecodeError as e:
        raise BadShotError(f"{p}: is not UTF-8 text (byte {e.start}); save it as UTF-8 JSON") from None
    except OSError as e:
        raise BadShotError(f"{p}: cannot be read ({e.strerror}); check its permissions") from None
    try:
        data = json.loads(text, object_pairs_hook=_pairs_hook, parse_constant=_NonFinite, parse_float=_parse_float)
    except json.JSONDecodeError as e:
        raise BadShotError(
            f"{p}: line {e.lineno} column {e.colno}: not valid JSON ({e.msg}); fix the syntax there"
        ) from None
    return shot_from_dict(data, p)


# --------------------------------------------------------------------------------------------------
# Semantic checks against the character
# --------------------------------------------------------------------------------------------------


def shot_clip(shot: Shot, character: Character) -> Clip:
    """The shot's clip of ``character``, sampled at the shot's fps.

    Raises
    ------
    BadShotError
        Naming ``character.clip`` if the clip does not exist.
    """
    names = list(character.clip_names)
    if not names:
        raise _error(
            shot.path,
            "character.clip",
            f"{character.source_label} has no animation",
            "give a character file that has a clip",
            shot.clip,
        )
    if isinstance(shot.clip, int):
        if shot.clip >= len(names):
            raise _error(
                shot.path,
                "character.clip",
                f"is past the last clip of {character.source_label}",
                f"give an index 0..{len(names) - 1} or a name from {names}",
                shot.clip,
            )
        index = shot.clip
    else:
        if shot.clip not in names:
            hint = _suggest(shot.clip, names)
            raise _error(
                shot.path,
                "character.clip",
                f"is not a clip of {character.source_label}" + (f" ({hint})" if hint else ""),
                f"choose one of {names}",
                shot.clip,
            )
        index = names.index(shot.clip)
    return character.clip(index, shot.fps)


def _drawing_size(shot: Shot, where: str, p: Path) -> tuple[int, int] | None:
    """Pixel size of a raster drawing (header only), or None for a vector one."""
    suffix = p.suffix.lower()
    if suffix in VECTOR_SUFFIXES:
        return None
    if suffix not in RASTER_SUFFIXES:
        raise _error(
            shot.path,
            where,
            f"has an unsupported file type {suffix or '(none)'}",
            "give a .png, .jpg or .svg drawing",
            _rel(p, shot.path.parent),
        )
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(p) as im:
            return tuple(im.size)  # type: ignore[return-value]
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise _error(
            shot.path,
            where,
            f"cannot be read as an image ({e})",
            "export it again as PNG or JPEG",
            _rel(p, shot.path.parent),
        ) from None


def _check_anchor_list(
    shot: Shot, where: str, anchors: tuple[Anchor, ...], n_vertices: int, edge_keys: np.ndarray, label: str
) -> None:
    if not anchors:
        return
    w, h = shot.camera.width, shot.camera.height
    vert = np.array([-1 if a.vertex is None else a.vertex for a in anchors], dtype=np.int64)
    edge = np.array([a.edge if a.edge is not None else (-1, -1) for a in anchors], dtype=np.int64)
    xy = np.array([a.xy for a in anchors], dtype=np.float64)
    last = n_vertices - 1
    is_edge = edge[:, 0] >= 0
    found = np.ones(len(anchors), bool)
    if np.any(is_edge):
        lo, hi = np.minimum(edge[:, 0], edge[:, 1]), np.maximum(edge[:, 0], edge[:, 1])
        found = ~is_edge | np.isin(lo * n_vertices + hi, edge_keys)
    inside = (xy[:, 0] >= 0) & (xy[:, 0] <= w) & (xy[:, 1] >= 0) & (xy[:, 1] <= h)
    # (bad rows, field, problem, what to do, the offending value), checked in this order
    checks = (
        (vert > last, "vertex", f"is past the last vertex of {label} (it has {n_vertices}, 0..{last})",
         "pick a vertex index below the vertex count", lambda i: int(vert[i])),
        (np.any(edge > last, axis=1), "edge",
         f"names a vertex past the last vertex of {label} (it has {n_vertices}, 0..{last})",
         "pick vertex indices below the vertex count", lambda i: edge[i].tolist()),
        (~found, "edge", f"is not an edge of any triangle of {label}",
         "give two vertices of one triangle, or use a vertex anchor", lambda i: edge[i].tolist()),
        (~inside, "xy", f"is outside the {w}x{h} image",
         f"give pixel coordinates with 0 <= x <= {w} and 0 <= y <= {h} (origin top-left, y down)",
         lambda i: xy[i].tolist()),
    )  # fmt: skip
    for rows, fld, problem, fix, value in checks:
        bad = np.flatnonzero(rows)
        if len(bad):
            i = int(bad[0])
            raise _error(shot.path, f"{where}[{i}].{fld}", f"{problem}{_more(bad)}", fix, value(i))


def _more(bad: np.ndarray) -> str:
    return f" ({len(bad) - 1} more in this list)" if len(bad) > 1 else ""


def _mesh_edge_keys(character: Character) -> np.ndarray:
    from drawover.geometry.mesh import edge_keys

    return edge_keys(character.mesh.faces, character.mesh.n_vertices)


def _find_gltf_camera(shot: Shot, character: Character) -> int:
    spec = shot.camera.gltf_camera
    names = [c.name for c in character.cameras]
    where = "camera.gltf_camera"
    if not names:
        raise _error(
            shot.path, where, f"{character.source_label} has no cameras", 'use a look-at camera or "auto" instead', spec
        )
    if isinstance(spec, int):
        if spec >= len(names):
            raise _error(
                shot.path,
                where,
                f"is past the last camera of {character.source_label}",
                f"give an index 0..{len(names) - 1} or a name from {names}",
                spec,
            )
        return spec
    if spec not in names:
        hint = _suggest(str(spec), names)
        raise _error(
            shot.path,
            where,
            f"is not a camera of {character.source_label}" + (f" ({hint})" if hint else ""),
            f"choose one of {names}",
            spec,
        )
    return names.index(spec)


def validate_shot(shot: Shot, character: Character, clip: Clip, check_drawings: bool = True) -> None:
    """Check a schema-valid shot against its character and clip.

    Checks, in order: the clip's frame rate matches; ``frames`` and every example frame lie in the
    clip (``0..clip.n_frames - 1``) and every example frame in the shot's ``frames``; a glTF camera
    exists; pose joints exist (with close names suggested) and scale offsets keep the joint's scale
    positive at the example frame; vertex and edge
    indices exist (edges must be triangle edges); anchor positions lie inside the image; drawing files
    exist and raster ones have the camera's image size.

    Ease ranges ``te - before`` .. ``te + after`` may reach past the shot or the clip: they are cut
    off there, not squeezed (see docs/shot-format.md).

    Parameters
    ----------
    shot : Shot
    character : Character
        The character loaded from ``shot.character_path``.
    clip : Clip
        ``shot_clip(shot, character)``.
    check_drawings : bool, optional
        Check the drawing files (default). ``drawover render`` turns it off: a shot can be rendered
        for drawing over before its drawings exist.

    Raises
    ------
    BadShotError
        Naming the shot file, the field path and the bad value.
    """
    src = shot.path
    if abs(clip.fps - shot.fps) > 1e-9 * max(1.0, shot.fps):
        raise _error(
            src,
            "fps",
            f"differs from the clip's sampling rate {clip.fps}",
            "sample the clip with shot_clip(shot, character)",
            shot.fps,
        )
    last = clip.n_frames - 1
    a, b = shot.frames
    if b > last:
        raise _error(
            src,
            "frames",
            f"reaches past the clip's last frame {last} (clip {clip.name!r} has "
            f"{clip.n_frames} frames at {shot.fps:g} fps)",
            f"use a range inside 0..{last}",
            list(shot.frames),
        )
    for i, e in enumerate(shot.examples):
        if e.frame > last:
            raise _error(
                src,
                f"examples[{i}].frame",
                f"is past the clip's last frame {last}",
                f"choose a frame in the shot's range {a}..{b}",
                e.frame,
            )
        if not a <= e.frame <= b:
            raise _error(
                src,
                f"examples[{i}].frame",
                f"is outside the shot's frames {a}..{b}",
                "move the example into the shot or widen frames",
                e.frame,
            )
    if shot.camera.kind == "gltf":
        _find_gltf_camera(shot, character)

    names = character.skeleton.names
    joint_names = [names[j] for j in character.skeleton.joint_indices] or list(names)
    n_v = character.mesh.n_vertices
    label = character.source.name if character.source is not None else character.name
    edge_keys: np.ndarray | None = None
    for i, e in enumerate(shot.examples):
        wi = f"examples[{i}]"
        if isinstance(e.pose, PoseEdit):
            for name, off in e.pose.joints.items():
                wj = _join(f"{wi}.pose.joints", name)
                if name not in names:
                    hint = _suggest(name, joint_names) or _suggest(name, names)
                    if not hint:
                        shown = ", ".join(repr(j) for j in joint_names[:6])
                        hint = f"its joints include {shown}" + (" ..." if len(joint_names) > 6 else "")
                    raise _error(
                        src,
                        wj,
                        f"is not a joint of {label} ({hint})",
                        f"use a joint name that `drawover info {label}` lists",
                        name,
                    )
                s = clip.scale[e.frame, names.index(name)] + np.asarray(off.scale)
                if np.any(s <= 1e-9):
                    raise _error(
                        src,
                        f"{wj}.scale",
                        f"would make the joint's scale {np.round(s, 6).tolist()} at frame {e.frame}, not positive",
                        "use a scale offset above -current scale",
                        list(off.scale),
                    )
        # pose "auto" always has the drawing to fit to (anchors, when given, weigh in too)
        for key, items in (("anchors", e.anchors), ("pairs", e.pairs)):
            if isinstance(items, tuple) and items:
                if edge_keys is None:
                    edge_keys = _mesh_edge_keys(character)
                _check_anchor_list(shot, f"{wi}.{key}", items, n_v, edge_keys, label)
        if check_drawings:
            wd = f"{wi}.drawing"
            shown = _rel(e.drawing, src.parent)
            if not e.drawing.exists():
                raise _error(
                    src,
                    wd,
                    f"file not found (looked for {e.drawing})",
                    "check the path; it is relative to the shot file's folder",
                    shown,
                )
            if not e.drawing.is_file():
                raise _error(src, wd, "is a folder, not a drawing", "give the drawing's file", shown)
            size = _drawing_size(shot, wd, e.drawing)
            if size is not None and size != (shot.camera.width, shot.camera.height):
                raise _error(
                    src,
                    wd,
                    f"is {size[0]}x{size[1]} pixels but the camera image is {shot.camera.width}x{shot.camera.height}",
                    "draw over a frame rendered at the camera's size, or change camera.width/height",
                    shown,
                )


def open_shot(path: str | Path, check_drawings: bool = True) -> tuple[Shot, Character, Clip]:
    """Load a shot, its character and clip, and validate them together.

    Returns
    -------
    shot : Shot
    character : Character
    clip : Clip
        Sampled at the shot's fps.

    Raises
    ------
    BadShotError
        For any problem with the shot, including a missing character file.
    BadFileError
        For a character file that exists but cannot be read.
    """
    from drawover.io.load import load_character

    shot = load_shot(path)
    if not shot.character_path.exists():
        raise _error(
            shot.path,
            "character.path",
            f"file not found (looked for {shot.character_path})",
            "check the path; it is relative to the shot file's folder",
            _rel(shot.character_path, shot.path.parent),
        )
    character = load_character(shot.character_path)
    clip = shot_clip(shot, character)
    validate_shot(shot, character, clip, check_drawings=check_drawings)
    return shot, character, clip


def resolve_camera(shot: Shot, character: Character, clip: Clip) -> Camera:
    """The :class:`~drawover.view.camera.Camera` the shot describes.

    ``auto`` frames the shot's frames (``shot.frames``) of the clip, not the whole clip, so a short
    shot cut from a long take is framed tightly. A glTF camera is placed at clip frame 0.
    """
    spec = shot.camera
    if spec.kind == "perspective":
        return look_at_camera(spec.eye, spec.target, spec.up, spec.yfov_deg, spec.width, spec.height)
    if spec.kind == "orthographic":
        from drawover.geometry.transforms import look_at

        return orthographic(look_at(spec.eye, spec.target, spec.up), spec.width, spec.height, spec.ymag)
    from drawover.view.sequence import clip_camera

    if spec.kind == "gltf":
        index = _find_gltf_camera(shot, character)
        name = character.cameras[index].name
        # clip_camera matches names and indices; pass the name unless another camera has it too
        ref = name if [c.name for c in character.cameras].count(name) == 1 else str(index)
        return clip_camera(character, clip, ref, spec.width, spec.height)
    a, b = shot.frames
    if not 0 <= a <= b < clip.n_frames:
        raise _error(
            shot.path,
            "frames",
            f"is outside the clip's frames 0..{clip.n_frames - 1}",
            "use a range inside the clip",
            list(shot.frames),
        )
    return clip_camera(character, clip, "auto", spec.width, spec.height, frames=shot.frame_indices)


# --------------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------------


def _rel(p: Path, folder: Path) -> str:
    """``p`` relative to ``folder`` with POSIX separators.

    A file that shares no folder with ``folder`` but the filesystem root (or is on another drive)
    is written as an absolute path: ``/work/assets/a.glb`` stays that, not ``../../../work/...``.
    """
    p, folder = Path(os.path.abspath(p)), Path(os.path.abspath(folder))
    try:
        common = Path(os.path.commonpath([p, folder]))
    except ValueError:  # different drives
        return p.as_posix()
    if common == Path(common.anchor):
        return p.as_posix()
    return Path(os.path.relpath(p, folder)).as_posix()


def _anchor_to_dict(a: Anchor) -> dict[str, Any]:
    if a.vertex is not None:
        return {"vertex": a.vertex, "xy": list(a.xy)}
    return {"edge": list(a.edge), "t": a.t, "xy": list(a.xy)}  # type: ignore[arg-type]


def _camera_to_dict(c: CameraSpec) -> str | dict[str, Any]:
    size = {"width": c.width, "height": c.height}
    if c.kind == "auto":
        return "auto" if (c.width, c.height) == (DEFAULT_WIDTH, DEFAULT_HEIGHT) else {"auto": True, **size}
    if c.kind == "gltf":
        return {"gltf_camera": c.gltf_camera, **size}
    d: dict[str, Any] = {"eye": list(c.eye), "target": list(c.target), "up": list(c.up or (0.0, 1.0, 0.0))}
    if c.kind == "orthographic":
        d["ymag"] = c.ymag
    else:
        d["yfov_deg"] = DEFAULT_YFOV_DEG if c.yfov_deg is None else c.yfov_deg
    return {**d, **size}


def pose_to_dict(pose: PoseEdit) -> dict[str, Any]:
    """A pose edit as a shot file writes it: ``{"joints": {name: {"rotvec": [...], ...}}, "root_offset": [...]}``.

    Joints in name order; zero offsets left out.
    """
    joints = {}
    for name in sorted(pose.joints):
        off = pose.joints[name]
        joints[name] = {
            k: list(getattr(off, k)) for k in ("rotvec", "translation", "scale") if tuple(getattr(off, k)) != _ZERO3
        }
    return {"joints": joints, "root_offset": list(pose.root_offset)}


def _example_to_dict(e: Example, folder: Path) -> dict[str, Any]:
    d: dict[str, Any] = {"frame": e.frame, "drawing": _rel(e.drawing, folder), "before": e.before, "after": e.after}
    d["pose"] = "auto" if e.pose == "auto" else pose_to_dict(e.pose)
    d["anchors"] = "auto" if e.anchors == "auto" else [_anchor_to_dict(a) for a in e.anchors]
    if e.pairs:
        d["pairs"] = [_anchor_to_dict(a) for a in e.pairs]
    return d


def shot_to_dict(shot: Shot, folder: str | Path | None = None) -> dict[str, Any]:
    """The canonical JSON-ready form of a shot.

    Parameters
    ----------
    shot : Shot
    folder : str or pathlib.Path, optional
        Folder that paths are written relative to (default: the shot file's folder).

    Returns
    -------
    dict
        Keys in a fixed order; paths relative with ``/`` separators; optional fields left out when
        they hold their default (``pairs``, ``render``, zero joint offset components).
    """
    base = Path(os.path.abspath(folder)) if folder is not None else shot.path.parent
    d: dict[str, Any] = {
        "format": FORMAT,
        "character": {"path": _rel(shot.character_path, base), "clip": shot.clip},
        "fps": shot.fps,
        "frames": list(shot.frames),
        "camera": _camera_to_dict(shot.camera),
        "layers": shot.layers,
    }
    if shot.render != RenderOptions():
        d["render"] = {"lines_only": shot.render.lines_only}
    d["examples"] = [_example_to_dict(e, base) for e in shot.examples]
    return d


def _tidy(v: Any) -> Any:
    if isinstance(v, float) and v.is_integer() and abs(v) < 2**53:
        return int(v)
    if isinstance(v, dict):
        return {k: _tidy(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_tidy(x) for x in v]
    return v


def _depth(v: Any) -> int:
    if isinstance(v, dict):
        return 1 + max((_depth(x) for x in v.values()), default=0)
    if isinstance(v, list):
        return 1 + max((_depth(x) for x in v), default=0)
    return 0


def _dumps(v: Any, indent: int = 0, width: int = 110) -> str:
    flat = json.dumps(v, ensure_ascii=False, allow_nan=False)
    if not isinstance(v, dict | list) or (_depth(v) <= 2 and indent + len(flat) <= width):
        return flat
    pad, inner = " " * indent, " " * (indent + 2)
    if isinstance(v, dict):
        if not v:
            return "{}"
        items = [f"{inner}{json.dumps(k, ensure_ascii=False)}: {_dumps(x, indent + 2, width)}" for k, x in v.items()]
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if not v:
        return "[]"
    return "[\n" + ",\n".join(inner + _dumps(x, indent + 2, width) for x in v) + f"\n{pad}]"


def shot_to_json(shot: Shot, folder: str | Path | None = None) -> str:
    """The canonical text of a shot file (see :func:`shot_to_dict`), ending in a newline."""
    return _dumps(_tidy(shot_to_dict(shot, folder))) + "\n"


def save_shot(shot: Shot, path: str | Path | None = None) -> None:
    """Write a shot file atomically in canonical form.

    Parameters
    ----------
    shot : Shot
    path : str or pathlib.Path, optional
        Where to write (default ``shot.path``). Paths inside are written relative to this file's
        folder, so they keep pointing at the same files when the shot is saved elsewhere.

    Raises
    ------
    BadShotError
        If the shot would not read back (the text is checked before anything is written).
    BadFileError
        If the folder cannot be created.
    """
    target = Path(os.path.abspath(path if path is not None else shot.path))
    text = shot_to_json(shot, target.parent)
    shot_from_dict(json.loads(text, object_pairs_hook=_pairs_hook), target)  # never write what cannot be read
    atomic_write_text(target, text)


__all__ = [
    "FORMAT",
    "Anchor",
    "CameraSpec",
    "Example",
    "JointOffset",
    "PoseEdit",
    "pose_to_dict",
    "RenderOptions",
    "Shot",
    "load_shot",
    "open_shot",
    "resolve_camera",
    "save_shot",
    "shot_clip",
    "shot_from_dict",
    "shot_to_dict",
    "shot_to_json",
    "validate_shot",
]
