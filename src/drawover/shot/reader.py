"""Reading a shot file: JSON syntax and schema, checked before anything else is built.

:func:`load_shot` (or :func:`shot_from_dict` for JSON already parsed) checks syntax and schema: JSON
syntax, unknown or duplicate keys at every level, types, required fields, ranges that need no character
(negative frames, ``t`` outside [0, 1], ...). It returns a :class:`~drawover.shot.model.Shot` whose paths
are absolute, resolved against the shot file's folder. Checks that need the character are in
:mod:`drawover.shot.validate`. Every problem raises a :class:`~drawover.errors.BadShotError` naming the
file, the field path and the value.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from drawover.errors import BadShotError
from drawover.shot.fields import MAX_FPS, MAX_SHOT_BYTES, FieldReader, json_type, parse_shot_json
from drawover.shot.messages import join_path
from drawover.shot.model import (
    DEFAULT_FPS,
    DEFAULT_HEIGHT,
    DEFAULT_WIDTH,
    DEFAULT_YFOV_DEG,
    FORMAT,
    MAX_IMAGE_SIDE,
    ZERO3,
    Anchor,
    CameraSpec,
    Example,
    JointOffset,
    PoseEdit,
    RenderOptions,
    Shot,
)

__all__ = ["load_shot", "shot_from_dict"]


def _path_in(folder: Path, text: str) -> Path:
    return Path(os.path.normpath(os.path.join(folder, text.replace("\\", "/"))))


MAX_NAME_BYTES = 255  # one file or folder name, as ext4, APFS and NTFS allow
MAX_PATH_BYTES = 4096  # a whole path, as Linux allows


def _read_path(r: FieldReader, v: Any, where: str, folder: Path) -> Path:
    text = r.string(v, where)
    if not text.strip():
        raise r.fail(where, "is empty", "give a file path, relative to the shot file's folder", v)
    if "\0" in text or any(0xD800 <= ord(c) <= 0xDFFF for c in text):  # the file system cannot hold these
        raise r.fail(where, "holds a character no file name can (a NUL or a lone surrogate)",
                     "give the file's real path", v)  # fmt: skip
    path = _path_in(folder, text)
    longest = max((len(part.encode("utf-8")) for part in path.parts), default=0)
    if longest > MAX_NAME_BYTES or len(str(path).encode("utf-8")) > MAX_PATH_BYTES:
        raise r.fail(where, f"is longer than a file name or path can be ({MAX_NAME_BYTES} bytes a name, "
                     f"{MAX_PATH_BYTES} in all)", "give the file's real path", v)  # fmt: skip
    return path


def _read_camera(r: FieldReader, v: Any) -> CameraSpec:
    where = "camera"
    if v == "auto":
        return CameraSpec("auto")
    if isinstance(v, str):
        raise r.fail(where, 'is a string other than "auto"', 'write "auto", {"gltf_camera": NAME} or a look-at', v)
    size = ("width", "height")
    if isinstance(v, dict) and "auto" in v:
        d = r.obj(v, where, ("auto",), size)
        if d["auto"] is not True:
            raise r.fail(
                join_path(where, "auto"), "must be true", 'write "auto": true or give another camera', d["auto"]
            )
        return CameraSpec("auto", *_read_size(r, d))
    if isinstance(v, dict) and "gltf_camera" in v:
        d = r.obj(v, where, ("gltf_camera",), size)
        name = d["gltf_camera"]
        w = join_path(where, "gltf_camera")
        if isinstance(name, int) and not isinstance(name, bool):
            name = r.integer(name, w, minimum=0)
        elif not isinstance(name, str) or not name:
            raise r.fail(w, "is not a camera name or index", "give the glTF camera's name or its index", name)
        return CameraSpec("gltf", *_read_size(r, d), gltf_camera=name)
    if not isinstance(v, dict):
        raise r.fail(where, f"is a {json_type(v)}", 'write "auto", {"gltf_camera": NAME} or a look-at object', v)
    if "ymag" in v and "yfov_deg" in v:
        raise r.fail(
            where, "has both yfov_deg (perspective) and ymag (orthographic)", "keep the one you mean", sorted(v)
        )
    ortho = "ymag" in v
    d = r.obj(v, where, ("eye", "target"), ("up", "ymag" if ortho else "yfov_deg", *size))
    eye = r.vec(d["eye"], join_path(where, "eye"), 3)
    target = r.vec(d["target"], join_path(where, "target"), 3)
    up = r.vec(d["up"], join_path(where, "up"), 3) if "up" in d else (0.0, 1.0, 0.0)
    fwd = np.subtract(target, eye)
    if np.linalg.norm(fwd) < 1e-12:
        raise r.fail(
            join_path(where, "target"), "is the same point as camera.eye", "move the eye or the target", d["target"]
        )
    if np.linalg.norm(np.cross(fwd / np.linalg.norm(fwd), up)) < 1e-9:
        raise r.fail(
            join_path(where, "up"),
            "is zero or parallel to the viewing direction (target - eye)",
            "use an up vector across the view, usually [0, 1, 0]",
            d.get("up", [0, 1, 0]),
        )
    w, h = _read_size(r, d)
    if ortho:
        ymag = r.number(d["ymag"], join_path(where, "ymag"))
        if not ymag > 0:
            raise r.fail(
                join_path(where, "ymag"), "is not positive", "give half the view's height in world units", ymag
            )
        return CameraSpec("orthographic", w, h, eye, target, up, ymag=ymag)
    yfov = r.number(d["yfov_deg"], join_path(where, "yfov_deg")) if "yfov_deg" in d else DEFAULT_YFOV_DEG
    if not 0.0 < yfov < 180.0:
        raise r.fail(join_path(where, "yfov_deg"), "is not between 0 and 180 degrees", "use e.g. 35", yfov)
    return CameraSpec("perspective", w, h, eye, target, up, yfov_deg=yfov)


def _read_size(r: FieldReader, d: Mapping[str, Any]) -> tuple[int, int]:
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


def _read_anchor(r: FieldReader, v: Any, where: str) -> Anchor:
    if isinstance(v, dict) and "edge" in v and "vertex" in v:
        raise r.fail(where, "has both vertex and edge", "give one of them: a vertex, or an edge with t", v)
    if isinstance(v, dict) and "edge" in v:
        d = r.obj(v, where, ("edge", "t", "xy"), ())
        we = join_path(where, "edge")
        e = d["edge"]
        if not isinstance(e, list) or len(e) != 2:
            raise r.fail(we, "is not two vertex indices", "write [a, b] with two different vertex indices", e)
        a, b = (r.integer(x, join_path(we, i), minimum=0) for i, x in enumerate(e))
        if a == b:
            raise r.fail(we, "names the same vertex twice", "give two different vertices, or use vertex", e)
        t = r.number(d["t"], join_path(where, "t"))
        if not 0.0 <= t <= 1.0:
            raise r.fail(
                join_path(where, "t"), "is outside [0, 1]", "give the fraction along the edge from its first vertex", t
            )
        vertex, edge = None, (a, b)
    else:
        if isinstance(v, dict) and "vertex" not in v and "t" not in v:
            raise r.fail(where, "has neither vertex nor edge", 'give "vertex": N or "edge": [a, b] with "t"', v)
        if isinstance(v, dict) and "t" in v and "vertex" in v:
            raise r.fail(
                join_path(where, "t"), "only goes with edge", "remove t, or use edge: [a, b] instead of vertex", v["t"]
            )
        d = r.obj(v, where, ("vertex", "xy"), ())
        vertex, edge, t = r.integer(d["vertex"], join_path(where, "vertex"), minimum=0), None, 0.0
    xy = r.vec(d["xy"], join_path(where, "xy"), 2)
    return Anchor(vertex, edge, t, (xy[0], xy[1]))


def _read_anchor_list(r: FieldReader, v: Any, where: str) -> tuple[Anchor, ...]:
    items = r.array(v, where)
    out = tuple(_read_anchor(r, a, join_path(where, i)) for i, a in enumerate(items))
    seen: dict[tuple, int] = {}
    for i, a in enumerate(out):
        key = (a.vertex,) if a.vertex is not None else (*sorted(a.edge), a.t if a.edge[0] < a.edge[1] else 1.0 - a.t)
        if key in seen:
            raise r.fail(
                join_path(where, i),
                f"is the same mesh point as {join_path(where, seen[key])}",
                "give each mesh point once (two drawing positions for one point contradict each other)",
                items[i],
            )
        seen[key] = i
    return out


def _read_pose(r: FieldReader, v: Any, where: str) -> PoseEdit | Literal["auto"]:
    if v == "auto":
        return "auto"
    if isinstance(v, str):
        raise r.fail(where, 'is a string other than "auto"', 'write "auto" or {"joints": {...}}', v)
    d = r.obj(v, where, (), ("joints", "root_offset"))
    joints: dict[str, JointOffset] = {}
    wj = join_path(where, "joints")
    jmap = d.get("joints", {})
    if not isinstance(jmap, dict):
        raise r.fail(wj, f"is a {json_type(jmap)}, not an object", 'write {"JointName": {"rotvec": [x, y, z]}}', jmap)
    for name, jv in r.obj(jmap, wj, (), tuple(jmap)).items():
        wn = join_path(wj, name)
        if not name:
            raise r.fail(wn, "is an empty joint name", "give the skeleton joint's name", name)
        jd = r.obj(jv, wn, (), ("rotvec", "translation", "scale"))
        parts = {k: r.vec(jd[k], join_path(wn, k), 3) for k in ("rotvec", "translation", "scale") if k in jd}
        joints[name] = JointOffset(**parts)
    root = r.vec(d["root_offset"], join_path(where, "root_offset"), 3) if "root_offset" in d else ZERO3
    return PoseEdit(joints, root)


def _read_example(r: FieldReader, v: Any, where: str, folder: Path) -> Example:
    d = r.obj(v, where, ("frame", "drawing", "before", "after"), ("pose", "anchors", "pairs"))
    frame = r.integer(d["frame"], join_path(where, "frame"), minimum=0)
    drawing = _read_path(r, d["drawing"], join_path(where, "drawing"), folder)
    before = r.integer(d["before"], join_path(where, "before"))
    after = r.integer(d["after"], join_path(where, "after"))
    for key, n in (("before", before), ("after", after)):
        if n < 0:
            raise r.fail(
                join_path(where, key), "is negative", f"give the {key} range in frames, 0 or more (0 = no easing)", n
            )
    pose = _read_pose(r, d["pose"], join_path(where, "pose")) if "pose" in d else PoseEdit()
    anchors: tuple[Anchor, ...] | Literal["auto"]
    if d.get("anchors") == "auto":
        anchors = "auto"
    else:
        anchors = _read_anchor_list(r, d["anchors"], join_path(where, "anchors")) if "anchors" in d else ()
    pairs = _read_anchor_list(r, d["pairs"], join_path(where, "pairs")) if "pairs" in d else ()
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
    r = FieldReader(shot_path)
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
    ch = r.obj(top["character"], "character", ("path",), ("clip", "motion", "map"))
    character_path = _read_path(r, ch["path"], "character.path", folder)
    motion = _read_path(r, ch["motion"], "character.motion", folder) if "motion" in ch else None
    joint_map = _read_path(r, ch["map"], "character.map", folder) if "map" in ch else None
    if joint_map is not None and motion is None:
        raise r.fail("character.map", "maps the joints of a motion, but no motion is given",
                     'add "motion": "walk.bvh", or remove map', ch["map"])  # fmt: skip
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
    if fps > MAX_FPS:  # the clip is sampled at this rate over its whole length
        raise r.fail("fps", f"is above {MAX_FPS:g} frames per second", "give the shot's frame rate, e.g. 24", fps)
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
    return Shot(shot_path, FORMAT, character_path, clip, fps, (a, b), camera, examples, layers, render, motion,
                joint_map)  # fmt: skip  # type: ignore[arg-type]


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
        st = os.stat(p)
    except FileNotFoundError:
        raise BadShotError(f"{p}: shot file not found; check the path") from None
    except OSError as e:
        raise BadShotError(f"{p}: cannot be read ({e.strerror}); check its permissions") from None
    if stat.S_ISDIR(st.st_mode):
        raise BadShotError(f"{p}: is a folder, not a shot file; give the .json file")
    if not stat.S_ISREG(st.st_mode):  # a FIFO or a device would block the read or never end
        raise BadShotError(f"{p}: is not a regular file (a pipe or a device); give the shot's .json file")
    if st.st_size > MAX_SHOT_BYTES:
        raise BadShotError(f"{p}: is {st.st_size / 2**20:.0f} MiB, larger than any shot file "
                           f"({MAX_SHOT_BYTES // 2**20} MiB at most); check it is a drawover shot")  # fmt: skip
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise BadShotError(f"{p}: is not UTF-8 text (byte {e.start}); save it as UTF-8 JSON") from None
    except OSError as e:
        raise BadShotError(f"{p}: cannot be read ({e.strerror}); check its permissions") from None
    return shot_from_dict(parse_shot_json(text, p), p)
