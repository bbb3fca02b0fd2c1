"""The editor's hand pose edits as pure functions: an example's pose entry in, a new one out.

A pose entry is the shot file's form, ``{"joints": {name: {"rotvec", "translation", "scale"}}, "root_offset"}``.
Each operation reads what the animator sees at the example frame (:class:`PoseView`: the pose-edited clip there,
the camera) and returns the entry that makes the frame show the change, composed with the offsets already there:

- ``rotate``: a world rotation about the camera's axes at the joint, turned into the joint's local offset
  (``shown = base · Exp(v)``, so ``v' = Log(Exp(v) · shownᵀ · new)``);
- ``ik``: the end joint dragged to a pixel at its present depth (:func:`~drawover.rig.ik.solve_ik`);
- ``root``: the character moved by a pixel offset in the picture plane at the root's depth;
- ``length`` / ``scale``: a bone's length or size as a factor of the capture's (1 = unchanged);
- ``reset``: one joint's offsets, or the whole pose, removed.

A value that does not fit raises :class:`~drawover.editor.session.EditorError`-compatible errors through the
``refuse`` callable (the session passes its 422), so these functions need no HTTP and no session to test.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from drawover.geometry.transforms import (
    matrix_to_quat,
    matrix_to_trs,
    nearest_rotation,
    quat_to_matrix,
    quat_to_rotvec,
    rotvec_to_matrix,
)
from drawover.rig.clip import Clip
from drawover.rig.fk import global_transforms, local_transforms
from drawover.rig.ik import solve_ik
from drawover.rig.skeleton import Skeleton
from drawover.view.camera import Camera

from .values import brief, number, numbers

__all__ = ["HAND_OPS", "MAX_PIXELS", "MAX_RADIANS", "PoseView", "apply_pose_op", "empty_pose", "rounded"]

HAND_OPS = ("rotate", "ik", "root", "length", "scale", "reset")
"""The pose operations made by hand (the fit and its alternatives are the session's)."""

MAX_PIXELS = 1e5
"""Largest pixel value of an ``ik`` target or a ``root`` move (far past any picture; a bigger one is refused)."""

MAX_RADIANS = 1e3
"""Largest angle of a ``rotate`` (totals of a drag: many turns, never 1e300)."""


def empty_pose() -> dict[str, Any]:
    """A pose entry that changes nothing."""
    return {"joints": {}, "root_offset": [0, 0, 0]}


def rounded(v: np.ndarray, nd: int = 6) -> list[float]:
    """``v`` as a flat list of floats rounded to ``nd`` decimals (as a shot file keeps them; no ``-0.0``)."""
    return [float(round(float(x), nd)) + 0.0 for x in np.asarray(v, dtype=np.float64).reshape(-1)]


@dataclass(frozen=True, eq=False)
class PoseView:
    """What a hand pose edit at one frame sees.

    Attributes
    ----------
    skeleton : Skeleton
    source : Clip
        The unedited clip (bone lengths and sizes are factors of its values).
    shown : Clip
        The clip with every pose edit as it is now (what the animator sees).
    camera : Camera
    frame : int
        The example frame.
    root : int
        The root joint's node index.
    """

    skeleton: Skeleton
    source: Clip
    shown: Clip
    camera: Camera
    frame: int
    root: int

    @cached_property
    def local(self) -> np.ndarray:
        """``(J, 4, 4)`` local transforms shown at the frame."""
        return local_transforms(self.shown.frames([self.frame]))[0]

    @cached_property
    def world(self) -> np.ndarray:
        """``(J, 4, 4)`` ``T_world_node`` shown at the frame."""
        return global_transforms(self.skeleton, self.local[None])[0]


Refuse = Callable[[str], Exception]


def apply_pose_op(view: PoseView, pose: dict[str, Any], op: str, j: int | None, body: dict[str, Any],
                  refuse: Refuse = ValueError) -> dict[str, Any]:  # fmt: skip
    """The pose entry after operation ``op`` on joint node ``j`` (None: ``root``, or ``reset`` of the whole pose).

    ``body`` carries the operation's values as the editor's API takes them (``angles``, ``target`` and
    ``chain``, ``delta``, ``value``); ``refuse(message)`` makes the exception raised for a value that does not fit.
    ``pose`` is not changed.
    """
    out = copy.deepcopy(pose) if isinstance(pose, dict) else empty_pose()
    out.setdefault("joints", {})
    out.setdefault("root_offset", [0, 0, 0])
    sk = view.skeleton
    if op == "reset":
        if j is None:
            return empty_pose()
        out["joints"].pop(sk.names[j], None)
        return out
    if op == "root":
        out["root_offset"] = rounded(np.asarray(out["root_offset"], dtype=np.float64) + _root_move(view, body, refuse))
        return out
    name = sk.names[j]
    off = out["joints"].setdefault(name, {})
    if op in ("length", "scale"):
        v = body.get("value")
        if not isinstance(v, int | float) or isinstance(v, bool) or not 0.05 <= v <= 20:
            raise refuse(f"{op} = {v!r}: give a factor between 0.05 and 20 (1 = unchanged)")
        base = view.source.translation if op == "length" else view.source.scale
        off["translation" if op == "length" else "scale"] = rounded((v - 1.0) * base[view.frame, j])
    elif op == "rotate":
        _rotate(view, out, j, body, refuse)
    elif op == "ik":
        _ik(view, out, j, body, refuse)
    else:
        raise refuse(f"unknown pose operation {op!r}; use {', '.join(HAND_OPS)}")
    for n in list(out["joints"]):
        if not any(out["joints"][n].get(f) for f in ("rotvec", "translation", "scale")):
            out["joints"].pop(n)
    return out


def _root_move(view: PoseView, body: dict[str, Any], refuse: Refuse) -> np.ndarray:
    """World offset that moves the root by ``body["delta"]`` pixels in the picture plane at its depth."""
    d = numbers(body.get("delta", [0, 0]), 2, MAX_PIXELS)
    if d is None:
        raise refuse(
            f"delta must be [dx, dy] pixels (two numbers up to {MAX_PIXELS:g}), not {brief(body.get('delta'))}"
        )
    cam = view.camera
    pc = cam.to_camera(view.world[view.root, :3, 3][None])[0]
    size = cam.pixel_size_at(np.array(-pc[2]))
    right, up = cam.T_world_camera[:3, 0], cam.T_world_camera[:3, 1]
    return right * d[0] * size[0] - up * d[1] * size[1]


def _store_rotation(pose: dict, name: str, R_shown: np.ndarray, R_new: np.ndarray) -> None:
    """Make joint ``name`` show local rotation ``R_new`` where it shows ``R_shown`` now (its offset composed)."""
    off = pose["joints"].setdefault(name, {})
    v = np.asarray(off.get("rotvec", [0, 0, 0]), dtype=np.float64)
    rv = quat_to_rotvec(matrix_to_quat(rotvec_to_matrix(v) @ R_shown.T @ R_new))
    off["rotvec"] = rounded(rv)
    if not np.any(rv):
        off.pop("rotvec")


def _rotate(view: PoseView, pose: dict, j: int, body: dict[str, Any], refuse: Refuse) -> None:
    """Turn joint ``j`` by ``angles`` ``{view, right, up}`` (radians) about the camera's axes at its origin."""
    ang = body.get("angles", {})
    if not isinstance(ang, dict):
        raise refuse(f"angles must be {{view, right, up}} in radians, not {brief(ang)}")
    a = [number(ang.get(n, 0.0), MAX_RADIANS) for n in ("view", "right", "up")]
    if any(v is None for v in a):
        raise refuse(f"angles must be numbers (radians, up to {MAX_RADIANS:g}), not {brief(ang)}")
    Tc = view.camera.T_world_camera[:3, :3]
    R_w = rotvec_to_matrix(-Tc[:, 2] * a[0]) @ rotvec_to_matrix(Tc[:, 0] * a[1]) @ rotvec_to_matrix(Tc[:, 1] * a[2])
    p = int(view.skeleton.parents[j])
    Rp = nearest_rotation(view.world[p, :3, :3]) if p >= 0 else np.eye(3)
    R_shown = quat_to_matrix(view.shown.rotation[view.frame, j])
    _store_rotation(pose, view.skeleton.names[j], R_shown, Rp.T @ R_w @ Rp @ R_shown)


def _ik(view: PoseView, pose: dict, j: int, body: dict[str, Any], refuse: Refuse) -> None:
    """Drag joint ``j`` to pixel ``target`` at its present depth, turning ``chain`` joints above it."""
    tgt = numbers(body.get("target"), 2, MAX_PIXELS)
    n = body.get("chain", 2)
    if tgt is None:
        raise refuse(
            f"target must be [x, y] pixels (two numbers up to {MAX_PIXELS:g}), not {brief(body.get('target'))}"
        )
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= 8:
        raise refuse(f"chain = {n!r}: give 1 to 8 parents")
    pc = view.camera.to_camera(view.world[j, :3, 3][None])[0]
    res = solve_ik(view.skeleton, view.local, j, view.camera.unproject(tgt, float(-pc[2])), n)
    for c in res.chain.tolist():
        R_new = quat_to_matrix(matrix_to_trs(res.T_parent_node[c])[1])
        _store_rotation(pose, view.skeleton.names[c], quat_to_matrix(view.shown.rotation[view.frame, c]), R_new)
