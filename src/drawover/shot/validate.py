"""Checking a schema-valid shot against its character and clip (joints, vertices, frames, drawings)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.shot.messages import join_path, relative_path, shot_error, suggest
from drawover.shot.model import RASTER_SUFFIXES, VECTOR_SUFFIXES, Anchor, PoseEdit, Shot

__all__ = ["find_gltf_camera", "validate_shot"]


def _drawing_size(shot: Shot, where: str, p: Path) -> tuple[int, int] | None:
    """Pixel size of a raster drawing (header only), or None for a vector one."""
    suffix = p.suffix.lower()
    if suffix in VECTOR_SUFFIXES:
        return None
    if suffix not in RASTER_SUFFIXES:
        raise shot_error(
            shot.path,
            where,
            f"has an unsupported file type {suffix or '(none)'}",
            "give a .png, .jpg or .svg drawing",
            relative_path(p, shot.path.parent),
        )
    from PIL import Image, UnidentifiedImageError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # the size is what we check
            with Image.open(p, formats=("PNG", "JPEG")) as im:  # no other decoder (EPS runs Ghostscript)
                return tuple(im.size)  # type: ignore[return-value]
    except Image.DecompressionBombError as e:  # the header declares a size no drawing has
        raise shot_error(shot.path, where, f"declares an image too large to read ({e})",
                         f"draw at the camera's size ({shot.camera.width}x{shot.camera.height})",
                         relative_path(p, shot.path.parent)) from None  # fmt: skip
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as e:
        raise shot_error(
            shot.path,
            where,
            f"cannot be read as an image ({e})",
            "export it again as PNG or JPEG",
            relative_path(p, shot.path.parent),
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
            raise shot_error(shot.path, f"{where}[{i}].{fld}", f"{problem}{_more(bad)}", fix, value(i))


def _more(bad: np.ndarray) -> str:
    return f" ({len(bad) - 1} more in this list)" if len(bad) > 1 else ""


def _mesh_edge_keys(character: Character) -> np.ndarray:
    from drawover.geometry.mesh import edge_keys

    return edge_keys(character.mesh.faces, character.mesh.n_vertices)


def find_gltf_camera(shot: Shot, character: Character) -> int:
    spec = shot.camera.gltf_camera
    names = [c.name for c in character.cameras]
    where = "camera.gltf_camera"
    if not names:
        raise shot_error(
            shot.path, where, f"{character.source_label} has no cameras", 'use a look-at camera or "auto" instead', spec
        )
    if isinstance(spec, int):
        if spec >= len(names):
            raise shot_error(
                shot.path,
                where,
                f"is past the last camera of {character.source_label}",
                f"give an index 0..{len(names) - 1} or a name from {names}",
                spec,
            )
        return spec
    if spec not in names:
        hint = suggest(str(spec), names)
        raise shot_error(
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
        raise shot_error(
            src,
            "fps",
            f"differs from the clip's sampling rate {clip.fps}",
            "sample the clip with shot_clip(shot, character)",
            shot.fps,
        )
    last = clip.n_frames - 1
    a, b = shot.frames
    if b > last:
        raise shot_error(
            src,
            "frames",
            f"reaches past the clip's last frame {last} (clip {clip.name!r} has "
            f"{clip.n_frames} frames at {shot.fps:g} fps)",
            f"use a range inside 0..{last}",
            list(shot.frames),
        )
    for i, e in enumerate(shot.examples):
        if e.frame > last:
            raise shot_error(
                src,
                f"examples[{i}].frame",
                f"is past the clip's last frame {last}",
                f"choose a frame in the shot's range {a}..{b}",
                e.frame,
            )
        if not a <= e.frame <= b:
            raise shot_error(
                src,
                f"examples[{i}].frame",
                f"is outside the shot's frames {a}..{b}",
                "move the example into the shot or widen frames",
                e.frame,
            )
    if shot.camera.kind == "gltf":
        find_gltf_camera(shot, character)

    names = character.skeleton.names
    joint_names = [names[j] for j in character.skeleton.joint_indices] or list(names)
    n_v = character.mesh.n_vertices
    label = character.source.name if character.source is not None else character.name
    edge_keys: np.ndarray | None = None
    for i, e in enumerate(shot.examples):
        wi = f"examples[{i}]"
        if isinstance(e.pose, PoseEdit):
            for name, off in e.pose.joints.items():
                wj = join_path(f"{wi}.pose.joints", name)
                if name not in names:
                    hint = suggest(name, joint_names) or suggest(name, names)
                    if not hint:
                        shown = ", ".join(repr(j) for j in joint_names[:6])
                        hint = f"its joints include {shown}" + (" ..." if len(joint_names) > 6 else "")
                    raise shot_error(
                        src,
                        wj,
                        f"is not a joint of {label} ({hint})",
                        f"use a joint name that `drawover info {label}` lists",
                        name,
                    )
                s = clip.scale[e.frame, names.index(name)] + np.asarray(off.scale)
                if np.any(s <= 1e-9):
                    raise shot_error(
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
            shown = relative_path(e.drawing, src.parent)
            if not e.drawing.exists():
                raise shot_error(
                    src,
                    wd,
                    f"file not found (looked for {e.drawing})",
                    "check the path; it is relative to the shot file's folder",
                    shown,
                )
            if e.drawing.is_dir():
                raise shot_error(src, wd, "is a folder, not a drawing", "give the drawing's file", shown)
            if not e.drawing.is_file():  # a FIFO or a device would block the read
                raise shot_error(src, wd, "is not a regular file (a pipe or a device)", "give the drawing file", shown)
            size = _drawing_size(shot, wd, e.drawing)
            if size is not None and size != (shot.camera.width, shot.camera.height):
                raise shot_error(
                    src,
                    wd,
                    f"is {size[0]}x{size[1]} pixels but the camera image is {shot.camera.width}x{shot.camera.height}",
                    "draw over a frame rendered at the camera's size, or change camera.width/height",
                    shown,
                )
