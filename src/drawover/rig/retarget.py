"""Retargeting: a motion captured on one skeleton played by a character with another.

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
Positions
    The target keeps its own bone lengths: positions follow from the rotations down its tree. The root
    pair is placed at the source's root position scaled by ``k`` = target leg length / source leg length
    (hip to knee to ankle, both sides), about the world origin (captures and glTF characters both stand
    on y = 0 there), then moved up or down by the difference between the target's ankle height and
    ``k`` times the source's ankle ground level (5th percentile of its heights) when that exceeds 5 %
    of the target's leg (a rig whose ankle joint sits on its sole, like the Quaternius ones); smaller
    differences are what a capture's own ankle height varies by, and are left alone so that a clip
    exported to BVH and retargeted back comes back unchanged. A mapped joint whose target parent is
    not below its mapped parent (an IK-style foot hung from the root) is placed where its mapped parent
    carries it. A source joint with a moving local offset adds ``k`` times that offset's change.
Unmapped joints
    keep their bind (rest) local transform.
Feet
    Ankle contacts are found in the source (:func:`drawover.rig.foot_contacts.detect_contacts`) and the
    target's ankles are held at one point per contact with the closed-form two-bone IK of
    :mod:`drawover.rig.limb_ik` on the hip and knee; the foot keeps its retargeted orientation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drawover.geometry.transforms import invert_affine, matrix_to_quat, trs_to_matrix
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics, global_transforms
from drawover.rig.foot_contacts import detect_contacts, plant_goals
from drawover.rig.joint_map import JointMap, build_joint_map, map_indices, node_index
from drawover.rig.limb_ik import rotation_between, two_bone_ik
from drawover.rig.skeleton import Skeleton

__all__ = ["Retargeted", "bone_pairs", "leg_length", "retarget", "retarget_full"]

_UP = np.array([0.0, 1.0, 0.0])
_SIDES = ("Left", "Right")


@dataclass(frozen=True, eq=False)
class Retargeted:
    """What :func:`retarget_full` made and measured on the way.

    Attributes
    ----------
    clip : Clip
        The motion on the target skeleton (same frames and fps as the source clip).
    joint_map : JointMap
    scale : float
        ``k``, target leg length over source leg length.
    ground_offset : float
        Vertical shift added to the scaled root (target units).
    contacts : (T, 2) bool
        Source ankle contacts, left then right.
    source_feet, target_feet : (2,) int
        Ankle nodes (left, right) on either skeleton.
    """

    clip: Clip
    joint_map: JointMap
    scale: float
    ground_offset: float
    contacts: np.ndarray
    source_feet: np.ndarray
    target_feet: np.ndarray


def _rest_world(sk: Skeleton) -> np.ndarray:
    L = trs_to_matrix(sk.rest_translation, sk.rest_rotation, sk.rest_scale)
    return global_transforms(sk, L[None])[0]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _frame(p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rotation with columns ``p``, the part of ``r`` across ``p``, and their cross. ``(..., 3) x2 -> (..., 3, 3)``."""
    x = _unit(p)
    y = _unit(r - np.sum(r * x, axis=-1, keepdims=True) * x)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _rotation(A: np.ndarray) -> np.ndarray:
    """Polar factor of ``(..., 3, 3)`` matrices (removes uniform or per-axis scale)."""
    U, _, Vt = np.linalg.svd(A)
    R = U @ Vt
    flip = np.linalg.det(R) < 0
    if np.any(flip):
        U[flip, :, -1] *= -1
        R = U @ Vt
    return R


@dataclass(frozen=True, eq=False)
class _Plan:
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


def _plan(src_sk: Skeleton, tgt_sk: Skeleton, s: np.ndarray, t: np.ndarray) -> _Plan:
    Gs0, Gt0 = _rest_world(src_sk), _rest_world(tgt_sk)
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
        agree = [c for c in cand if _unit(xs[s[c]] - xs[s[k]]) @ _unit(xt[t[c]] - xt[t[k]]) > 0.0]
        cand = agree or cand  # a bone the rigs point opposite ways (Platformer: Body -> Hips goes down) misleads
        if parent[k] >= 0 and np.linalg.norm(xs[s[k]] - xs[s[parent[k]]]) > 1e-3 * hs:
            incoming = _unit(xs[s[k]] - xs[s[parent[k]]])
        else:
            incoming = _UP
        if cand:
            dirs = _unit(xs[s[cand]] - xs[s[k]])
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
        p_s0, p_t0 = _unit(xs[s[c1]] - xs[s[k]]), _unit(xt[t[c1]] - xt[t[k]])
        if c2 >= 0:
            F_s0[k] = _frame(p_s0, xs[s[c2]] - xs[s[k]])
            offset[k] = F_s0[k] @ _frame(p_t0, xt[t[c2]] - xt[t[k]]).T
        else:
            ref[k] = np.eye(3)[int(np.argmin(np.abs(p_s0)))]
            F_s0[k] = _frame(p_s0, ref[k])
            offset[k] = rotation_between(p_t0, p_s0)
    placed = np.zeros(K, dtype=bool)
    for k in range(K):
        pk = parent[k]
        placed[k] = pk < 0 or not _is_below(tgt_sk, int(t[k]), int(t[pk]))
    return _Plan(s, t, parent, primary, secondary, ref, F_s0, offset, placed)


def _is_below(sk: Skeleton, node: int, top: int) -> bool:
    p = int(sk.parents[node])
    while p >= 0:
        if p == top:
            return True
        p = int(sk.parents[p])
    return False


def leg_length(skeleton: Skeleton, nodes: dict[str, int]) -> float:
    """Mean over both sides of hip-to-knee plus knee-to-ankle in the rest pose (``nodes``: role -> node)."""
    x = _rest_world(skeleton)[:, :3, 3]
    out = []
    for side in _SIDES:
        u, k, f = (nodes.get(side + r) for r in ("UpLeg", "Leg", "Foot"))
        if u is not None and k is not None and f is not None:
            out.append(np.linalg.norm(x[k] - x[u]) + np.linalg.norm(x[f] - x[k]))
    if not out:
        return float(np.ptp(x[skeleton.is_joint, 1])) * 0.5 or 1.0
    return float(np.mean(out))


def _role_nodes(jm: JointMap, src: Skeleton, tgt: Skeleton) -> tuple[dict[str, int], dict[str, int]]:
    pairs = set(jm.pairs)
    rs = {r: node_index(src, a) for r, (a, b) in jm.roles.items() if (a, b) in pairs}
    rt = {r: node_index(tgt, b) for r, (a, b) in jm.roles.items() if (a, b) in pairs}
    return rs, rt


def _desired_rotations(plan: _Plan, Gs: np.ndarray, Gs0: np.ndarray, Gt0: np.ndarray, moved: np.ndarray) -> np.ndarray:
    """World linear part wanted for every target pair joint, every frame. ``(T, K, 3, 3)``.

    ``moved`` ``(T, K, 3)`` is how far each source joint is from where its rest offset would put it;
    it is taken out of the child directions, so a sliding joint does not turn its parent.
    """
    s = plan.src
    xs = Gs[:, s][..., :3, 3]
    xc = xs - moved  # where each joint would be, seen from its parent
    Q = _rotation(Gs[:, s, :3, :3]) @ np.swapaxes(_rotation(Gs0[s, :3, :3]), -1, -2)[None]
    D = Q.copy()
    has1 = plan.primary >= 0
    if np.any(has1):
        k1 = np.flatnonzero(has1)
        p = xc[:, plan.primary[k1]] - xs[:, k1]
        r = np.einsum("tkij,kj->tki", Q[:, k1], plan.ref[k1])
        two = plan.secondary[k1] >= 0
        if np.any(two):
            k2 = k1[two]
            r[:, two] = xc[:, plan.secondary[k2]] - xs[:, k2]
        D[:, k1] = _frame(p, r) @ np.swapaxes(plan.F_s0[k1], -1, -2)[None]
    return D @ plan.offset[None] @ Gt0[plan.tgt, :3, :3][None]


def _order(tgt_sk: Skeleton, plan: _Plan) -> list[int]:
    """Target nodes ordered so each comes after its parent and, if placed, after its mapped parent's node."""
    deps = {i: {int(tgt_sk.parents[i])} - {-1} for i in range(tgt_sk.n_nodes)}
    for k in np.flatnonzero(plan.placed & (plan.parent >= 0)):
        deps[int(plan.tgt[k])].add(int(plan.tgt[plan.parent[k]]))
    done: list[int] = []
    seen: set[int] = set()
    while len(done) < tgt_sk.n_nodes:  # Kahn's order over nodes (tens)
        ready = [i for i in range(tgt_sk.n_nodes) if i not in seen and deps[i] <= seen]
        if not ready:
            raise ValueError("retarget: the joint map makes a node depend on its own descendant")
        done.extend(ready)
        seen.update(ready)
    return done


def _assemble(
    tgt_sk: Skeleton, plan: _Plan, M: np.ndarray, root_pos: np.ndarray, delta: np.ndarray, Gt0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local rotations, translations and world transforms of the target from the wanted world rotations."""
    T, J = M.shape[0], tgt_sk.n_nodes
    L_rest = trs_to_matrix(tgt_sk.rest_translation, tgt_sk.rest_rotation, tgt_sk.rest_scale)
    rot = np.broadcast_to(tgt_sk.rest_rotation, (T, J, 4)).copy()
    tra = np.broadcast_to(tgt_sk.rest_translation, (T, J, 3)).copy()
    G = np.empty((T, J, 4, 4))
    pair_of = {int(n): k for k, n in enumerate(plan.tgt)}
    for i in _order(tgt_sk, plan):  # a loop over nodes, each vectorised over frames
        p = int(tgt_sk.parents[i])
        Gp = G[:, p] if p >= 0 else np.broadcast_to(np.eye(4), (T, 4, 4))
        k = pair_of.get(i)
        if k is None:
            G[:, i] = Gp @ L_rest[i]
            continue
        Gi = Gp @ L_rest[i]
        Gi[:, :3, :3] = M[:, k]
        if plan.parent[k] < 0:
            Gi[:, :3, 3] = root_pos[:, k]
        elif plan.placed[k]:
            tp = int(plan.tgt[plan.parent[k]])
            local = invert_affine(Gt0[tp]) @ np.append(Gt0[i, :3, 3], 1.0)
            Gi[:, :3, 3] = (G[:, tp] @ local)[:, :3]
        Gi[:, :3, 3] += delta[:, k]
        L = invert_affine(Gp) @ Gi
        R = _rotation(L[:, :3, :3] / tgt_sk.rest_scale[i][None, None, :])
        rot[:, i] = matrix_to_quat(R)
        tra[:, i] = L[:, :3, 3]
        G[:, i] = Gp @ trs_to_matrix(tra[:, i], rot[:, i], tgt_sk.rest_scale[i])
    return rot, tra, G


def _translation_changes(src_sk: Skeleton, clip: Clip, plan: _Plan, Gs: np.ndarray) -> np.ndarray:
    """World displacement of each non-root pair joint from where its rest offset would put it. ``(T, K, 3)``."""
    s = plan.src
    out = np.zeros((clip.n_frames, len(s), 3))
    moved = np.abs(clip.translation[:, s] - src_sk.rest_translation[s][None]).max(axis=(0, 2), initial=0.0)
    h = float(np.ptp(_rest_world(src_sk)[src_sk.is_joint, 1, 3])) or 1.0
    for k in np.flatnonzero((moved > 1e-7 * h) & (plan.parent >= 0)):  # joints with moving offsets (few)
        n, p = int(s[k]), int(src_sk.parents[s[k]])
        expected = Gs[:, p] @ np.append(src_sk.rest_translation[n], 1.0)
        out[:, k] = Gs[:, n, :3, 3] - expected[:, :3]
    return out


def retarget_full(
    source: Character | Skeleton,
    source_clip: Clip,
    target: Character | Skeleton,
    mapping: JointMap | None = None,
    *,
    plant_feet: bool = True,
    name: str | None = None,
) -> Retargeted:
    """Retarget ``source_clip`` (on ``source``'s skeleton) onto ``target``; see the module notes.

    Parameters
    ----------
    source, target : Character or Skeleton
        The motion's skeleton and the character's.
    source_clip : Clip
        Dense clip over the source skeleton.
    mapping : JointMap, optional
        Default :func:`~drawover.rig.joint_map.build_joint_map`.
    plant_feet : bool
        Hold the target's ankles still during the source's foot contacts (two-bone IK).
    name : str, optional
        Name of the result clip (default the source clip's).

    Returns
    -------
    Retargeted

    Raises
    ------
    DrawoverError
        When either skeleton has no legs (automatic map) or the map names missing joints.
    """
    src_sk = source.skeleton if isinstance(source, Character) else source
    tgt_sk = target.skeleton if isinstance(target, Character) else target
    jm = build_joint_map(src_sk, tgt_sk) if mapping is None else mapping
    s, t = map_indices(jm, src_sk, tgt_sk)
    plan = _plan(src_sk, tgt_sk, s, t)
    rs, rt = _role_nodes(jm, src_sk, tgt_sk)
    k_scale = leg_length(tgt_sk, rt) / leg_length(src_sk, rs)
    Gs, Gs0, Gt0 = forward_kinematics(src_sk, source_clip), _rest_world(src_sk), _rest_world(tgt_sk)
    T = source_clip.n_frames
    moved = _translation_changes(src_sk, source_clip, plan, Gs)
    M = _desired_rotations(plan, Gs, Gs0, Gt0, moved)
    delta = k_scale * moved
    feet_s = np.array([rs.get(f"{x}Foot", -1) for x in _SIDES])
    feet_t = np.array([rt.get(f"{x}Foot", -1) for x in _SIDES])
    offset_y = 0.0
    if np.all(feet_s >= 0) and np.all(feet_t >= 0) and T:
        ground_s = float(np.percentile(Gs[:, feet_s, 1, 3], 5))
        gap = float(np.mean(Gt0[feet_t, 1, 3])) - k_scale * ground_s
        offset_y = gap if abs(gap) > 0.05 * leg_length(tgt_sk, rt) else 0.0
    root_pos = k_scale * Gs[:, s][..., :3, 3]
    root_pos[..., 1] += offset_y
    rot, tra, G = _assemble(tgt_sk, plan, M, root_pos, delta, Gt0)
    contacts = np.zeros((T, 2), dtype=bool)
    if np.all(feet_s >= 0) and np.all(feet_t >= 0) and T:
        contacts = detect_contacts(Gs[:, feet_s][..., :3, 3], source_clip.fps, leg_length(src_sk, rs))
        if plant_feet and contacts.any():
            if _plant(plan, rt, tgt_sk, M, G, Gt0, contacts, source_clip.fps):
                rot, tra, G = _assemble(tgt_sk, plan, M, root_pos, delta, Gt0)
    morph = target.mesh.morph_default if isinstance(target, Character) else np.zeros(0)
    clip = Clip(
        name=source_clip.name if name is None else name,
        fps=source_clip.fps,
        start_time=source_clip.start_time,
        rotation=rot,
        translation=tra,
        scale=np.broadcast_to(tgt_sk.rest_scale, (T, tgt_sk.n_nodes, 3)).copy(),
        morph_weights=np.broadcast_to(morph, (T, len(morph))).copy(),
    )
    return Retargeted(clip, jm, float(k_scale), float(offset_y), contacts, feet_s, feet_t)


def _plant(
    plan: _Plan, rt: dict[str, int], tgt_sk: Skeleton, M: np.ndarray, G: np.ndarray, Gt0: np.ndarray,
    contacts: np.ndarray, fps: float,
) -> bool:  # fmt: skip
    """Turn each leg's hip and knee (in ``M``, in place) so the ankle holds still through its contacts."""
    pair_of = {int(n): k for k, n in enumerate(plan.tgt)}
    legs = [tuple(rt.get(side + r, -1) for r in ("UpLeg", "Leg", "Foot")) for side in _SIDES]
    if any(min(leg) < 0 for leg in legs) or any(n not in pair_of for leg in legs for n in leg):
        return False
    lateral = _unit(Gt0[rt["RightUpLeg"], :3, 3] - Gt0[rt["LeftUpLeg"], :3, 3])  # knees bend about it
    goal, weight = plant_goals(G[:, [legs[0][2], legs[1][2]]][..., :3, 3], contacts, fps)
    changed = False
    for f, (u, k, a) in enumerate(legs):  # two legs
        on = weight[:, f] > 0
        if not on.any() or plan.placed[pair_of[u]] or not _is_below(tgt_sk, k, u):
            continue
        pa, pb, pc = G[on, u, :3, 3], G[on, k, :3, 3], G[on, a, :3, 3]
        g = pc + weight[on, f, None] * (goal[on, f] - pc)
        Ru = _rotation(M[on, pair_of[u]]) @ _rotation(Gt0[u, :3, :3]).T
        R_up, R_low = two_bone_ik(pa, pb, pc, g, Ru @ lateral)
        M[on, pair_of[u]] = R_up @ M[on, pair_of[u]]
        M[on, pair_of[k]] = R_up @ R_low @ M[on, pair_of[k]]
        changed = True
    return changed


def retarget(
    source: Character | Skeleton,
    source_clip: Clip,
    target: Character | Skeleton,
    mapping: JointMap | None = None,
    *,
    plant_feet: bool = True,
    name: str | None = None,
) -> Clip:
    """The retargeted clip on ``target``'s skeleton (see :func:`retarget_full` for the parameters)."""
    return retarget_full(source, source_clip, target, mapping, plant_feet=plant_feet, name=name).clip


def bone_pairs(source: Skeleton, target: Skeleton, mapping: JointMap) -> list[tuple[int, int, int, int]]:
    """The bones retargeting drives: ``(source joint, source child, target joint, target child)`` node indices.

    One per mapped joint with a mapped child: the joint and its primary child (module notes).
    """
    s, t = map_indices(mapping, source, target)
    plan = _plan(source, target, s, t)
    return [(int(s[k]), int(s[c]), int(t[k]), int(t[c])) for k, c in enumerate(plan.primary) if c >= 0]
