"""Writing a shot file: the canonical JSON form, written atomically; ``load -> save -> load`` gives an equal shot."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from drawover.io.files import atomic_write_text
from drawover.shot.fields import parse_shot_json
from drawover.shot.messages import relative_path
from drawover.shot.model import (
    DEFAULT_HEIGHT,
    DEFAULT_WIDTH,
    DEFAULT_YFOV_DEG,
    FORMAT,
    ZERO3,
    Anchor,
    CameraSpec,
    Example,
    PoseEdit,
    RenderOptions,
    Shot,
)
from drawover.shot.reader import shot_from_dict

__all__ = ["pose_to_dict", "save_shot", "shot_to_dict", "shot_to_json"]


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
            k: list(getattr(off, k)) for k in ("rotvec", "translation", "scale") if tuple(getattr(off, k)) != ZERO3
        }
    return {"joints": joints, "root_offset": list(pose.root_offset)}


def _example_to_dict(e: Example, folder: Path) -> dict[str, Any]:
    d: dict[str, Any] = {
        "frame": e.frame,
        "drawing": relative_path(e.drawing, folder),
        "before": e.before,
        "after": e.after,
    }
    d["pose"] = "auto" if e.pose == "auto" else pose_to_dict(e.pose)
    d["anchors"] = "auto" if e.anchors == "auto" else [_anchor_to_dict(a) for a in e.anchors]
    if e.pairs:
        d["pairs"] = [_anchor_to_dict(a) for a in e.pairs]
    return d


def _character_to_dict(shot: Shot, base: Path) -> dict[str, Any]:
    d: dict[str, Any] = {"path": relative_path(shot.character_path, base), "clip": shot.clip}
    if shot.motion_path is not None:
        d["motion"] = relative_path(shot.motion_path, base)
    if shot.joint_map_path is not None:
        d["map"] = relative_path(shot.joint_map_path, base)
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
        "character": _character_to_dict(shot, base),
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
    shot_from_dict(parse_shot_json(text, target), target)  # never write what cannot be read
    atomic_write_text(target, text)
