"""Stage 1, the motion edit (paper §3.1): pose offsets at example frames, eased in and out.

Each example sets offsets at its frame ``te``: joint rotation vectors in the joint's local frame, local
translation offsets (segment length / position), additive scale offsets and a root offset. The
displacement map of an example is ``d(t) = D * ease_weight(t)`` (two cubic Hermite segments with zero
slope at ``te - before``, ``te`` and ``te + after``); rotations are displaced through the exponential map,
``R(t) = R0(t) Exp(w(t) v)``, and everything else adds. Several examples add their maps.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from drawover.errors import BadShotError
from drawover.geometry.transforms import quat_multiply, quat_normalize, rotvec_to_quat
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics
from drawover.rig.skeleton import Skeleton
from drawover.stylize.ease import ease_weight


@dataclass(frozen=True, eq=False)
class PoseOffset:
    """Dense per-node pose offsets of one example.

    Attributes
    ----------
    rotvec : (J, 3) float64
        Rotation vector (radians) applied in each node's local frame, after its clip rotation.
    translation : (J, 3) float64
        Added to each node's local translation (the root's carries the root offset).
    scale : (J, 3) float64
        Added to each node's local scale.
    """

    rotvec: np.ndarray
    translation: np.ndarray
    scale: np.ndarray

    @staticmethod
    def zeros(n_nodes: int) -> PoseOffset:
        z = np.zeros((n_nodes, 3))
        return PoseOffset(z, z.copy(), z.copy())

    def is_zero(self) -> bool:
        return not (np.any(self.rotvec) or np.any(self.translation) or np.any(self.scale))


@dataclass(frozen=True, eq=False)
class MotionEdit:
    """One example's edit: offsets at frame ``frame`` eased over ``[frame - before, frame + after]``."""

    frame: float
    before: float
    after: float
    offset: PoseOffset


def root_joint(skeleton: Skeleton) -> int:
    """The first skin joint that has no joint above it (the node a root offset moves)."""
    joints = skeleton.is_joint
    for j in np.flatnonzero(joints):
        p = skeleton.parents[j]
        while p >= 0 and not joints[p]:
            p = skeleton.parents[p]
        if p < 0:
            return int(j)
    return 0


def pose_offset(
    skeleton: Skeleton,
    clip: Clip,
    frame: int,
    joints: Mapping[str, object],
    root_offset: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    where: str = "pose",
) -> PoseOffset:
    """Dense offsets from named joint offsets (as a shot file gives them).

    Parameters
    ----------
    skeleton, clip : the character's skeleton and the clip being edited.
    frame : int
        Example frame; the root offset, given in world space, is turned into the root's parent frame
        at this frame.
    joints : mapping of joint name to an object with ``rotvec``, ``translation`` and ``scale`` (3,)
        attributes (missing or None ones mean zero).
    root_offset : (3,) float
        World-space offset of the root joint (world units).
    """
    off = PoseOffset.zeros(skeleton.n_nodes)
    for name, j_off in joints.items():
        try:
            j = skeleton.index(name)
        except KeyError:
            raise BadShotError(f"{where}.joints: joint {name!r} does not exist in the character") from None
        for field in ("rotvec", "translation", "scale"):
            v = getattr(j_off, field, None)
            if v is not None:
                getattr(off, field)[j] += np.asarray(v, dtype=np.float64)
    ro = np.asarray(root_offset, dtype=np.float64)
    if np.any(ro):
        r = root_joint(skeleton)
        p = skeleton.parents[r]
        if p >= 0:
            G = forward_kinematics(skeleton, clip.frames(int(frame)))[0, p]
            ro = np.linalg.solve(G[:3, :3], ro)
        off.translation[r] += ro
    return off


def apply_motion_edits(clip: Clip, edits: Sequence[MotionEdit]) -> Clip:
    """The edited clip ``q(t) = q0(t) + sum_k d_k(t)`` (rotations through the exponential map).

    ``clip`` frames are numbered 0..T-1; each edit's ``frame``/``before``/``after`` are in those frames.
    """
    t = np.arange(clip.n_frames, dtype=np.float64)
    rot = clip.rotation.copy()
    tra = clip.translation.copy()
    sca = clip.scale.copy()
    for e in edits:
        w = ease_weight(t, e.frame, e.before, e.after)  # (T,)
        live = w > 0
        if not np.any(live):
            continue
        o = e.offset
        moved = np.flatnonzero(np.any(o.rotvec != 0, axis=1))
        if len(moved):
            dq = rotvec_to_quat(w[live, None, None] * o.rotvec[None, moved])  # (T', J', 4)
            sub = rot[live][:, moved]
            rot[np.ix_(live, moved)] = quat_normalize(quat_multiply(sub, dq))
        tra[live] += w[live, None, None] * o.translation[None]
        sca[live] += w[live, None, None] * o.scale[None]
    return Clip(clip.name, clip.fps, clip.start_time, rot, tra, sca, clip.morph_weights.copy())
