"""Rest-pose alignment for retargeting: per mapped joint, its bones and the rotation between the two rest poses.

Everything here depends on the two skeletons' rest poses and the joint map only, not on the motion;
:mod:`drawover.rig.retarget` applies it frame by frame.

Decisions, written once
-----------------------
Bone directions drive
    Each mapped joint (a *pair*, see :mod:`drawover.rig.joint_map`) has children: the pairs whose nearest
    mapped ancestor on the source is this one (joints at their parent's place skipped, and bones the two
    rest poses point more than 90 degrees apart, which only an odd rig does). Its *primary*
    child is the one that best continues the bone coming in (for the root: the one most up), its
    *secondary* the remaining one most across the primary (a hip joint for the pelvis, a shoulder for
    the chest). A frame ``F(p, r)`` is built from the primary direction ``p`` and the part of ``r`` across
    it. The source frame ``F_s(t)`` uses the source's directions at frame ``t``; with a secondary child
    ``r`` is its direction, otherwise ``r`` is a fixed axis carried by the source joint's own rotation, so
    the twist about the bone is the source's.
Rest-pose alignment
    The target joint's world rotation is ``R_t(t) = F_s(t) F_s0^T O R_t0``: ``F_s0`` is the source's rest
    frame, ``R_t0`` the target's rest world rotation and ``O`` the rest offset, the rotation taking the
    target's rest bone (frame, with a secondary child) onto the source's. So the target bone points
    where the source bone points at every frame, a T-pose capture drives an A-pose rig, and an odd bind
    (joint axes anywhere) does not matter. A leaf pair (a hand, the head) takes the source's world
    rotation change and its parent's offset, so it keeps its angle to its parent bone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drawover.geometry.transforms import trs_to_matrix
from drawover.rig.fk import global_transforms
from drawover.rig.limb_ik import rotation_between
from drawover.rig.skeleton import Skeleton

__all__ = ["Alignment", "align_rest_poses", "frame", "is_below", "polar_rotation", "rest_world", "unit"]

_UP = np.array([0.0, 1.0, 0.0])


def rest_world(sk: Skeleton) -> np.ndarray:
    L = trs_to_matrix(sk.rest_translation, sk.rest_rotation, sk.rest_scale)
    return global_transforms(sk, L[None])[0]


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def frame(p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rotation with columns ``p``, the part of ``r`` across ``p``, and their cross. ``(..., 3) x2 -> (..., 3, 3)``."""
    x = unit(p)
    y = unit(r - np.sum(r * x, axis=-1, keepdims=True) * x)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def polar_rotation(A: np.ndarray) -> np.ndarray:
    """Polar factor of ``(..., 3, 3)`` matrices (removes uniform or per-axis scale)."""
    U, _, Vt = np.linalg.svd(A)
    R = U @ Vt
    flip = np.linalg.det(R) < 0
    if np.any(flip):
        U[flip, :, -1] *= -1
        R = U @ Vt
    return R


@dataclass(frozen=True, eq=False)
class Alignment:
    """Per pair, everything that depends on the two rest poses only."""

    src: np.ndarray  # (K,) source nodes
    tgt: np.ndarray  # (K,) target nodes
    parent: np.ndarray  # (K,) parent pair, -1 for a root pair
    primary: np.ndarray  # (K,) child pair, -1 for a leaf
    secondary: np.ndarray  # (K,) child pair or -1
    ref: np.ndarray  # (K, 3) source rest axis carried for the twist (single child)
    F_s0: np.ndarray  # (K, 3, 3)
    offset: np.ndarray  # (K, 3, 3) O
    placed: np.ndarray  # (K,) bool: position set from the mapped parent, not the target's own tree


def _children(parent: np.ndarray) -> list[list[int]]:
    kids: list[list[int]] = [[] for _ in parent]
    for k, p in enumerate(parent):
        if p >= 0:
            kids[int(p)].append(k)
    return kids


def align_rest_poses(src_sk: Skeleton, tgt_sk: Skeleton, s: np.ndarray, t: np.ndarray) -> Alignment:
    Gs0, Gt0 = rest_world(src_sk), rest_world(tgt_sk)
    xs, xt = Gs0[:, :3, 3], Gt0[:, :3, 3]
    hs = float(np.ptp(xs[src_sk.is_joint, 1])) or 1.0
    ht = float(np.ptp(xt[tgt_sk.is_joint, 1])) or 1.0
    slot = {int(n): k for k, n in enumerate(s)}
    K = len(s)
    parent = np.full(K, -1, dtype=np.int64)
    for k, n in enumerate(s):  # nearest mapped source ancestor (a loop over pairs and depth)
        p = int(src_sk.parents[n])
        while p >= 0 and p not in slot:
            p = int(src_sk.parents[p])
        parent[k] = slot.get(p, -1)
    kids = _children(parent)

    def long_enough(k: int, c: int) -> bool:
        return (np.linalg.norm(xs[s[c]] - xs[s[k]]) > 1e-3 * hs) and (np.linalg.norm(xt[t[c]] - xt[t[k]]) > 1e-3 * ht)

    primary, secondary = np.full(K, -1), np.full(K, -1)
    ref, F_s0, offset = np.zeros((K, 3)), np.tile(np.eye(3), (K, 1, 1)), np.tile(np.eye(3), (K, 1, 1))
    for k in range(K):  # a loop over pairs (tens), rest-pose geometry only
        cand, todo = [], list(kids[k])
        while todo:  # children at the joint's own place hand over to theirs
            c = todo.pop(0)
            (cand.append(c) if long_enough(k, c) else todo.extend(kids[c]))
        agree = [c for c in cand if unit(xs[s[c]] - xs[s[k]]) @ unit(xt[t[c]] - xt[t[k]]) > 0.0]
        cand = agree or cand  # a bone the rigs point opposite ways (Platformer: Body -> Hips goes down) misleads
        if parent[k] >= 0 and np.linalg.norm(xs[s[k]] - xs[s[parent[k]]]) > 1e-3 * hs:
            incoming = unit(xs[s[k]] - xs[s[parent[k]]])
        else:
            incoming = _UP
        if cand:
            dirs = unit(xs[s[cand]] - xs[s[k]])
            i1 = int(np.argmax(dirs @ incoming))
            primary[k] = cand[i1]
            across = np.linalg.norm(np.cross(dirs[i1], dirs), axis=-1)
            across[i1] = 0.0
            if across.max(initial=0.0) > 0.2:
                secondary[k] = cand[int(np.argmax(across))]
    for k in range(K):  # parents come first in source order, so leaves can inherit their offset
        c1, c2 = primary[k], secondary[k]
        if c1 < 0:
            offset[k] = offset[parent[k]] if parent[k] >= 0 else np.eye(3)
            continue
        p_s0, p_t0 = unit(xs[s[c1]] - xs[s[k]]), unit(xt[t[c1]] - xt[t[k]])
        if c2 >= 0:
            F_s0[k] = frame(p_s0, xs[s[c2]] - xs[s[k]])
            offset[k] = F_s0[k] @ frame(p_t0, xt[t[c2]] - xt[t[k]]).T
        else:
            ref[k] = np.eye(3)[int(np.argmin(np.abs(p_s0)))]
            F_s0[k] = frame(p_s0, ref[k])
            offset[k] = rotation_between(p_t0, p_s0)
    placed = np.zeros(K, dtype=bool)
    for k in range(K):
        pk = parent[k]
        placed[k] = pk < 0 or not is_below(tgt_sk, int(t[k]), int(t[pk]))
    return Alignment(s, t, parent, primary, secondary, ref, F_s0, offset, placed)


def is_below(sk: Skeleton, node: int, top: int) -> bool:
    p = int(sk.parents[node])
    while p >= 0:
        if p == top:
            return True
        p = int(sk.parents[p])
    return False
