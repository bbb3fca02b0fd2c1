"""Retargeting: a motion captured on one skeleton played by a character with another.

Decisions, written once
-----------------------
Bones and rest offsets
    See :mod:`drawover.rig.rest_alignment`: each target bone points where its source bone points,
    through a per-joint rest offset, twist kept from the source.
Positions
    The target keeps its own bone lengths: positions follow from the rotations down its tree. The root
    pair is placed at the source's root position scaled by ``k`` = target leg length / source leg length
    (hip to knee to ankle, both sides), about the world origin (captures and glTF characters both stand
    on y = 0 there), then moved up or down by the difference between the target's ankle height and
    ``k`` times the source's ankle ground level (5th percentile of its heights) when that exceeds 5 %
    of the target's leg (a rig whose ankle joint sits on its sole, like the Quaternius ones); smaller
    differences are what a capture's own ankle height varies by, and are left alone so that a standing
    or walking clip exported to BVH and retargeted back comes back unchanged (a clip whose ankles sink
    far below their rest height, such as a fall, would be lifted). A mapped joint whose target parent is
    not below its mapped parent (an IK-style foot hung from the root) is placed where its mapped parent
    carries it. A source joint with a moving local offset adds ``k`` times that offset's change.
Unmapped joints
    keep their bind (rest) local transform.
Feet
    Ankle contacts are found in the source (:func:`drawover.rig.foot_contacts.detect_contacts`) and the
    target's ankles are held at one point per contact with the closed-form two-bone IK of
    :mod:`drawover.rig.limb_ik` on the hip and knee; the foot keeps its retargeted orientation. Where a
    held ankle is out of its leg's reach the hips are first lowered just enough (eased over 0.1 s, at
    most 10 % of the leg), so the foot stays put instead of being dragged by a straight leg.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from drawover.errors import BadShotError
from drawover.geometry.transforms import invert_affine, matrix_to_quat, trs_to_matrix
from drawover.rig.body_roles import node_index
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics
from drawover.rig.foot_contacts import detect_contacts, plant_goals
from drawover.rig.joint_map import JointMap, build_joint_map, map_indices
from drawover.rig.limb_ik import two_bone_ik
from drawover.rig.rest_alignment import Alignment, align_rest_poses, frame, is_below, polar_rotation, rest_world, unit
from drawover.rig.skeleton import Skeleton

__all__ = ["Retargeted", "bone_pairs", "leg_length", "retarget", "retarget_full"]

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


def leg_length(skeleton: Skeleton, nodes: dict[str, int]) -> float:
    """Mean over both sides of hip-to-knee plus knee-to-ankle in the rest pose (``nodes``: role -> node)."""
    x = rest_world(skeleton)[:, :3, 3]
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


def _desired_rotations(
    plan: Alignment, Gs: np.ndarray, Gs0: np.ndarray, Gt0: np.ndarray, moved: np.ndarray
) -> np.ndarray:
    """World linear part wanted for every target pair joint, every frame. ``(T, K, 3, 3)``.

    ``moved`` ``(T, K, 3)`` is how far each source joint is from where its rest offset would put it;
    it is taken out of the child directions, so a sliding joint does not turn its parent.
    """
    s = plan.src
    xs = Gs[:, s][..., :3, 3]
    xc = xs - moved  # where each joint would be, seen from its parent
    Q = polar_rotation(Gs[:, s, :3, :3]) @ np.swapaxes(polar_rotation(Gs0[s, :3, :3]), -1, -2)[None]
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
        D[:, k1] = frame(p, r) @ np.swapaxes(plan.F_s0[k1], -1, -2)[None]
    return D @ plan.offset[None] @ Gt0[plan.tgt, :3, :3][None]


def _with_followers(
    jm: JointMap, tgt_sk: Skeleton, plan: Alignment, M: np.ndarray, delta: np.ndarray, Gt0: np.ndarray
) -> tuple[Alignment, np.ndarray, np.ndarray]:
    """The map's followers as extra pairs that take their leader's world rotation change and offset motion."""
    slot = {int(n): k for k, n in enumerate(plan.tgt)}
    lead, follow = [], []
    for a, b in jm.followers:
        k = slot.get(node_index(tgt_sk, b))
        if k is not None and plan.parent[k] >= 0 and not plan.placed[k]:
            lead.append(k)
            follow.append(node_index(tgt_sk, a))
    if not follow:
        return plan, M, delta
    lead_a, follow_a, none = np.array(lead), np.array(follow), np.full(len(follow), -1)
    change = M[:, lead_a] @ np.linalg.inv(Gt0[plan.tgt[lead_a], :3, :3])[None]  # world change of each leader
    M = np.concatenate([M, change @ Gt0[follow_a, :3, :3][None]], axis=1)
    delta = np.concatenate([delta, delta[:, lead_a]], axis=1)
    grow = {
        "src": np.concatenate([plan.src, plan.src[lead_a]]),
        "tgt": np.concatenate([plan.tgt, follow_a]),
        "parent": np.concatenate([plan.parent, plan.parent[lead_a]]),
        "primary": np.concatenate([plan.primary, none]),
        "secondary": np.concatenate([plan.secondary, none]),
        "ref": np.concatenate([plan.ref, plan.ref[lead_a]]),
        "F_s0": np.concatenate([plan.F_s0, plan.F_s0[lead_a]]),
        "offset": np.concatenate([plan.offset, plan.offset[lead_a]]),
        "placed": np.concatenate([plan.placed, np.zeros(len(follow), dtype=bool)]),
    }
    return dataclasses.replace(plan, **grow), M, delta


def _order(tgt_sk: Skeleton, plan: Alignment) -> list[int]:
    """Target nodes ordered so each comes after its parent and, if placed, after its mapped parent's node."""
    deps = {i: {int(tgt_sk.parents[i])} - {-1} for i in range(tgt_sk.n_nodes)}
    for k in np.flatnonzero(plan.placed & (plan.parent >= 0)):
        deps[int(plan.tgt[k])].add(int(plan.tgt[plan.parent[k]]))
    done: list[int] = []
    seen: set[int] = set()
    while len(done) < tgt_sk.n_nodes:  # Kahn's order over nodes (tens)
        ready = [i for i in range(tgt_sk.n_nodes) if i not in seen and deps[i] <= seen]
        if not ready:  # a placed joint would hang from a joint below it: only a nonsense map does that
            stuck = [k for k in np.flatnonzero(plan.placed & (plan.parent >= 0)) if int(plan.tgt[k]) not in seen]
            k = int(stuck[0]) if stuck else 0
            child, parent = tgt_sk.names[plan.tgt[k]], tgt_sk.names[plan.tgt[plan.parent[k]]]
            raise BadShotError(
                f"joint map: {child!r} would follow {parent!r}, which hangs below it in the character; "
                "map each motion joint below its parent's character joint (see the printed map)"
            )
        done.extend(ready)
        seen.update(ready)
    return done


def _assemble(
    tgt_sk: Skeleton, plan: Alignment, M: np.ndarray, root_pos: np.ndarray, delta: np.ndarray, Gt0: np.ndarray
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
        R = polar_rotation(L[:, :3, :3] / tgt_sk.rest_scale[i][None, None, :])
        rot[:, i] = matrix_to_quat(R)
        tra[:, i] = L[:, :3, 3]
        G[:, i] = Gp @ trs_to_matrix(tra[:, i], rot[:, i], tgt_sk.rest_scale[i])
    return rot, tra, G


def _translation_changes(src_sk: Skeleton, clip: Clip, plan: Alignment, Gs: np.ndarray) -> np.ndarray:
    """World displacement of each non-root pair joint from where its rest offset would put it. ``(T, K, 3)``."""
    s = plan.src
    out = np.zeros((clip.n_frames, len(s), 3))
    moved = np.abs(clip.translation[:, s] - src_sk.rest_translation[s][None]).max(axis=(0, 2), initial=0.0)
    h = float(np.ptp(rest_world(src_sk)[src_sk.is_joint, 1, 3])) or 1.0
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
    plan = align_rest_poses(src_sk, tgt_sk, s, t)
    rs, rt = _role_nodes(jm, src_sk, tgt_sk)
    k_scale = leg_length(tgt_sk, rt) / leg_length(src_sk, rs)
    Gs, Gs0, Gt0 = forward_kinematics(src_sk, source_clip), rest_world(src_sk), rest_world(tgt_sk)
    T = source_clip.n_frames
    moved = _translation_changes(src_sk, source_clip, plan, Gs)
    M = _desired_rotations(plan, Gs, Gs0, Gt0, moved)
    delta = k_scale * moved
    plan, M, delta = _with_followers(jm, tgt_sk, plan, M, delta, Gt0)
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
        legs = _legs(plan, rt, tgt_sk)
        if plant_feet and contacts.any() and legs:
            goal, weight = plant_goals(G[:, [legs[0][2], legs[1][2]]][..., :3, 3], contacts, source_clip.fps)
            drop = _hip_drop(G, legs, goal, weight, source_clip.fps, leg_length(tgt_sk, rt))
            if np.any(drop > 0):
                root_pos[..., 1] -= drop[:, None]
                rot, tra, G = _assemble(tgt_sk, plan, M, root_pos, delta, Gt0)
            _plant(plan, rt, legs, M, G, Gt0, goal, weight)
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


def _legs(plan: Alignment, rt: dict[str, int], tgt_sk: Skeleton) -> list[tuple[int, int, int]]:
    """``(hip, knee, ankle)`` target nodes of both legs when the IK can turn them, else ``[]``."""
    pair_of = {int(n): k for k, n in enumerate(plan.tgt)}
    legs = [tuple(rt.get(side + r, -1) for r in ("UpLeg", "Leg", "Foot")) for side in _SIDES]
    for u, k, a in legs:
        if min(u, k, a) < 0 or any(n not in pair_of for n in (u, k, a)):
            return []
        if plan.placed[pair_of[u]] or not is_below(tgt_sk, k, u):
            return []
    return legs  # type: ignore[return-value]


def _hip_drop(
    G: np.ndarray, legs: list, goal: np.ndarray, weight: np.ndarray, fps: float, leg: float
) -> np.ndarray:  # fmt: skip
    """How far to lower the hips at each frame so every held ankle is within its leg's reach. ``(T,)``.

    A shorter-legged character doing a long-legged motion cannot reach where its feet are held otherwise.
    The drop is widened by 0.1 s and smoothed over as long, so the hips ease down and up; at most 30 % of
    the leg.
    """
    from scipy.ndimage import gaussian_filter1d, maximum_filter1d

    need = np.zeros(G.shape[0])
    for f, (u, k, a) in enumerate(legs):  # two legs
        pa, pb, pc = G[:, u, :3, 3], G[:, k, :3, 3], G[:, a, :3, 3]
        reach = 0.999 * (np.linalg.norm(pb - pa, axis=-1) + np.linalg.norm(pc - pb, axis=-1))
        d = pa - (pc + weight[:, f, None] * (goal[:, f] - pc))
        across2 = d[:, 0] ** 2 + d[:, 2] ** 2
        lift = np.sqrt(np.maximum(reach**2 - across2, 0.0))  # the most the hip may sit above the goal
        need = np.maximum(need, np.where(weight[:, f] > 0, np.clip(d[:, 1] - lift, 0.0, None), 0.0))
    if not np.any(need > 0):
        return need
    n = max(1, round(0.1 * fps))
    return np.minimum(gaussian_filter1d(maximum_filter1d(need, 2 * n + 1), n), 0.1 * leg)


def _plant(
    plan: Alignment, rt: dict[str, int], legs: list, M: np.ndarray, G: np.ndarray, Gt0: np.ndarray,
    goal: np.ndarray, weight: np.ndarray,
) -> None:  # fmt: skip
    """Turn each leg's hip and knee (in ``M``, in place) so the ankle goes to its goal, as far as ``weight`` says."""
    pair_of = {int(n): k for k, n in enumerate(plan.tgt)}
    lateral = unit(Gt0[rt["RightUpLeg"], :3, 3] - Gt0[rt["LeftUpLeg"], :3, 3])  # knees bend about it
    for f, (u, k, a) in enumerate(legs):  # two legs
        on = weight[:, f] > 0
        if not on.any():
            continue
        pa, pb, pc = G[on, u, :3, 3], G[on, k, :3, 3], G[on, a, :3, 3]
        g = pc + weight[on, f, None] * (goal[on, f] - pc)
        Ru = polar_rotation(M[on, pair_of[u]]) @ polar_rotation(Gt0[u, :3, :3]).T
        R_up, R_low = two_bone_ik(pa, pb, pc, g, Ru @ lateral)
        M[on, pair_of[u]] = R_up @ M[on, pair_of[u]]
        M[on, pair_of[k]] = R_up @ R_low @ M[on, pair_of[k]]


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
    plan = align_rest_poses(source, target, s, t)
    return [(int(s[k]), int(s[c]), int(t[k]), int(t[c])) for k, c in enumerate(plan.primary) if c >= 0]
