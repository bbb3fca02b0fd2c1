"""Write a character's clip as Biovision BVH motion capture (the inverse of :mod:`drawover.io.bvh`).

Decisions, written once
-----------------------
Joints
    One BVH joint per skin joint; a joint's BVH parent is its nearest skin-joint ancestor (helper
    nodes such as a ``Z_UP`` root or an armature carrying a scale are folded into the world
    transforms), except that an IK-style foot hung from the root (the Quaternius rigs) is hung from its
    shin, so its motion is a small local offset a BVH reader keeps. When the joints form several
    trees, a ``drawover_root`` joint at the origin holds them. Names have their whitespace replaced by
    ``_`` (BVH names are one token) and are made unique. Each leaf joint ends in an ``End Site`` half
    as long as its own bone, pointing the same way.
Rest pose and frames
    The BVH rest pose is the character's rest pose with every joint's axes aligned to the world's:
    ``OFFSET`` is the rest world position minus the parent's (the root's is its rest world position),
    so a joint's BVH rotation at frame ``t`` is the change of its world rotation since the rest,
    ``W_j(t) = R_j(t) R_j0^T`` (scale removed), relative to its parent's: ``W_p(t)^T W_j(t)``.
    World space is drawover's (+Y up), lengths are the character's own units (the reader's unit rule
    may rescale a figure that is not 1.3-2.1 m tall; retargeting does not mind a uniform scale).
Channels
    The root has ``Xposition Yposition Zposition Zrotation Xrotation Yrotation`` (its world position);
    every other joint ``Zrotation Xrotation Yrotation``, plus position channels first when its offset
    from the parent moves during the clip (``W_p(t)^T (x_j(t) - x_p(t))``). Angles are intrinsic ZXY
    Euler angles in degrees (``R = Rz Rx Ry``, the reader's convention), written with 9 significant
    digits; frame time ``1 / fps``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from drawover.io.files import atomic_write_text
from drawover.rig.body_roles import find_roles
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics
from drawover.rig.rest_alignment import polar_rotation, rest_world
from drawover.rig.skeleton import Skeleton

__all__ = ["bvh_text", "write_bvh"]

_ROOT_NAME = "drawover_root"


def _names(raw: list[str]) -> list[str]:
    out: list[str] = []
    seen: set[str] = set()
    for name in raw:  # a loop over joints
        base = re.sub(r"\s+", "_", name.strip()) or "joint"
        cand, k = base, 2
        while cand in seen:
            cand, k = f"{base}_{k}", k + 1
        seen.add(cand)
        out.append(cand)
    return out


def _fmt(values: np.ndarray) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _hang_feet_on_legs(sk: Skeleton, slot: dict[int, int], parent: list[int]) -> None:
    """Re-parent an IK-style foot (hung from the root, as in the Quaternius rigs) under its shin, in place.

    BVH readers take a non-root joint's position channels as a small local offset; a foot that slides
    about under the root would have them ignored, and the file would no longer hold the motion.
    """
    roles = find_roles(sk)

    def below(k: int, top: int) -> bool:
        while k >= 0:
            if k == top:
                return True
            k = parent[k]
        return False

    for side in ("Left", "Right"):
        foot, shin = roles.get(side + "Foot"), roles.get(side + "Leg")
        if foot is None or shin is None or foot not in slot or shin not in slot:
            continue
        f, s = slot[foot], slot[shin]
        if not below(f, s) and not below(s, f):
            parent[f] = s


def _joint_parents(sk: Skeleton) -> tuple[list[int], list[int]]:
    """Skin joints and, for each, its BVH parent's position in that list (-1 for a root)."""
    joints = [int(j) for j in sk.joint_indices]
    slot = {j: k for k, j in enumerate(joints)}
    parent = []
    for j in joints:  # nearest joint ancestor, a loop over joints and depth
        p = int(sk.parents[j])
        while p >= 0 and p not in slot:
            p = int(sk.parents[p])
        parent.append(slot.get(p, -1))
    _hang_feet_on_legs(sk, slot, parent)
    return joints, parent


def _channels(
    x: np.ndarray, W: np.ndarray, parent: list[int], offsets: np.ndarray, height: float
) -> tuple[list[np.ndarray], list[str]]:
    """Motion columns ``(T, C_k)`` and the ``CHANNELS`` line of every joint (module notes)."""
    columns: list[np.ndarray] = []
    channels: list[str] = []
    six = "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
    for k, p in enumerate(parent):  # a loop over joints; each column block is vectorised over frames
        R = W[:, k] if p < 0 else np.swapaxes(W[:, p], -1, -2) @ W[:, k]
        cols, chans = [], six
        if p < 0:
            cols.append(x[:, k])
        else:
            rel = np.einsum("tji,tj->ti", W[:, p], x[:, k] - x[:, p])
            if np.abs(rel - offsets[k]).max() > 1e-6 * height:  # an offset that moves: position channels
                cols.append(rel)
            else:
                chans = "CHANNELS 3 Zrotation Xrotation Yrotation"
        cols.append(Rotation.from_matrix(R).as_euler("ZXY", degrees=True))
        columns.append(np.concatenate(cols, axis=1))
        channels.append(chans)
    return columns, channels


def _hierarchy(
    names: list[str], parent: list[int], offsets: np.ndarray, channels: list[str], height: float
) -> tuple[list[str], list[int]]:
    """The ``HIERARCHY`` lines and the order the joints appear in (the motion columns' order)."""
    lines, order = ["HIERARCHY"], []
    kids: list[list[int]] = [[] for _ in names]
    for k, p in enumerate(parent):
        if p >= 0:
            kids[p].append(k)

    def emit(k: int, depth: int) -> None:
        pad = "\t" * depth
        order.append(k)
        lines.append(f"{pad}{'ROOT' if parent[k] < 0 else 'JOINT'} {names[k]}")
        lines.extend([f"{pad}{{", f"{pad}\tOFFSET {_fmt(offsets[k])}", f"{pad}\t{channels[k]}"])
        for c in kids[k]:
            emit(c, depth + 1)
        if not kids[k]:
            bone = offsets[k] if parent[k] >= 0 and np.linalg.norm(offsets[k]) > 1e-9 else np.array([0, height, 0])
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {_fmt(0.5 * bone)}", f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    for k in range(len(names)):
        if parent[k] < 0:
            emit(k, 0)
    return lines, order


def bvh_text(character: Character, clip: Clip) -> str:
    """The BVH file of ``clip`` on ``character`` as text (see the module notes).

    Raises
    ------
    ValueError
        For a clip that does not pose this skeleton, has no frames, or holds NaN/inf values.
    """
    sk = character.skeleton
    if clip.rotation.shape[1:] != (sk.n_nodes, 4) or clip.n_frames == 0 or not clip.fps > 0:
        raise ValueError(f"bvh_text: the clip must pose {sk.n_nodes} nodes over at least one frame at a positive fps")
    for what, a in (("rotation", clip.rotation), ("translation", clip.translation), ("scale", clip.scale)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"bvh_text: clip.{what} has NaN/inf values")
    joints, parent = _joint_parents(sk)
    if not joints:
        raise ValueError("bvh_text: the character has no skin joints")
    T = clip.n_frames
    G = forward_kinematics(sk, clip)[:, joints]  # (T, n, 4, 4)
    G0 = rest_world(sk)[joints]
    x, x0 = G[..., :3, 3], G0[:, :3, 3]
    W = polar_rotation(G[..., :3, :3]) @ np.swapaxes(polar_rotation(G0[:, :3, :3]), -1, -2)[None]
    names = _names([sk.names[j] for j in joints])
    if sum(1 for p in parent if p < 0) > 1:  # several trees: one root at the origin holds them
        names.insert(0, _names([_ROOT_NAME, *names])[0])
        parent = [-1] + [p + 1 if p >= 0 else 0 for p in parent]
        x = np.concatenate([np.zeros((T, 1, 3)), x], axis=1)
        x0 = np.concatenate([np.zeros((1, 3)), x0], axis=0)
        W = np.concatenate([np.broadcast_to(np.eye(3), (T, 1, 3, 3)), W], axis=1)
    height = float(np.ptp(x0[:, 1])) or 1.0
    offsets = np.array([x0[k] - (x0[p] if p >= 0 else 0.0) for k, p in enumerate(parent)])
    columns, channels = _channels(x, W, parent, offsets, height)
    lines, order = _hierarchy(names, parent, offsets, channels, height)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / clip.fps:.9g}"]
    data = np.concatenate([columns[k] for k in order], axis=1)  # the file's channel order
    body = "\n".join(_fmt(row) for row in data)  # one line per frame
    return "\n".join(lines) + "\n" + body + "\n"


def write_bvh(character: Character, clip: Clip, path: str | Path) -> None:
    """Write ``clip`` on ``character`` as a BVH file, atomically (see :func:`bvh_text`)."""
    atomic_write_text(Path(path), bvh_text(character, clip))
