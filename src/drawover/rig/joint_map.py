"""Which joint of a motion's skeleton drives which joint of a character: the joint map of retargeting.

Roles are found on each skeleton on its own (:mod:`drawover.rig.body_roles`), then joints with the same
role are paired.

Decisions, written once
-----------------------
Pairing
    Roles pair first; spine joints pair in order along the chain (spread evenly when the counts differ);
    then joints whose normalised names are equal (fingers of identical rigs); a JSON override last.
    Joints at the same place as their parent (CMU's zero-length ``LHipJoint``) take no role.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass

import numpy as np

from drawover.errors import BadFileError, DrawoverError
from drawover.rig.body_roles import SkeletonTree, find_roles, node_index, normalise_name, rest_positions
from drawover.rig.skeleton import Skeleton

__all__ = ["JointMap", "apply_overrides", "build_joint_map", "map_indices"]


@dataclass(frozen=True)
class JointMap:
    """Source joint -> target joint, with the role each pair plays.

    Attributes
    ----------
    pairs : tuple of (str, str)
        ``(source joint, target joint)`` names, in source order.
    roles : dict of str to (str, str)
        Role (``"Hips"``, ``"LeftFoot"``, ``"Spine0"`` ...) -> its pair.
    source_unmapped, target_unmapped : tuple of str
        Skin joints left out on either side (target ones keep their bind pose).
    followers : tuple of (str, str)
        ``(target joint, mapped target joint)``: an unmapped joint at the same place as a mapped sibling
        (RobotExpressive's three palms) turns with it, so what hangs from it moves with the hand.
    """

    pairs: tuple[tuple[str, str], ...]
    roles: dict[str, tuple[str, str]]
    source_unmapped: tuple[str, ...] = ()
    target_unmapped: tuple[str, ...] = ()
    followers: tuple[tuple[str, str], ...] = ()

    def as_dict(self) -> dict[str, str]:
        """``{source joint: target joint}``, the form a ``--map`` JSON file takes."""
        return dict(self.pairs)

    def describe(self) -> list[str]:
        """Printable lines: one per pair (with its role), then the unmapped joints."""
        role_of = {p: r for r, p in self.roles.items()}
        w = max((len(s) for s, _ in self.pairs), default=0)
        lines = [f"  {s:<{w}} -> {t}" + (f"  ({role_of[(s, t)]})" if (s, t) in role_of else "") for s, t in self.pairs]
        if self.followers:
            lines.append("  target joints that turn with a mapped sibling at their place: "
                         + ", ".join(f"{a} (with {b})" for a, b in self.followers))  # fmt: skip
        if self.target_unmapped:
            lines.append(f"  target joints kept in their bind pose: {', '.join(self.target_unmapped)}")
        if self.source_unmapped:
            lines.append(f"  source joints not used: {', '.join(self.source_unmapped)}")
        return lines


def _spine_pairs(src: list[int], tgt: list[int]) -> list[tuple[int, int]]:
    """Pair two spine chains in order, spreading the shorter one evenly over the longer."""
    m, n = len(src), len(tgt)
    if not m or not n:
        return []
    if m >= n:
        idx = [0] if n == 1 else [round(k * (m - 1) / (n - 1)) for k in range(n)]
        return [(src[i], tgt[k]) for k, i in enumerate(idx)]
    idx = [0] if m == 1 else [round(k * (n - 1) / (m - 1)) for k in range(m)]
    return [(src[k], tgt[i]) for k, i in enumerate(idx)]


def _check_biped(sk: Skeleton, roles: dict[str, int], what: str) -> None:
    """``DrawoverError`` unless ``roles`` hold two legs under a head (a biped standing in its rest pose)."""
    missing = [r for r in (s + p for s in ("Left", "Right") for p in ("UpLeg", "Leg", "Foot")) if r not in roles]
    if missing:
        raise BadFileError(
            f"{what}: its skeleton has no legs that drawover can find ({', '.join(missing)} missing among "
            f"{len(sk.joint_indices)} joints); retarget plays a biped's motion on a biped"
        )
    y = rest_positions(sk)[:, 1]
    leg = abs(y[roles["LeftUpLeg"]] - y[roles["LeftFoot"]])
    if "Head" not in roles or y[roles["Head"]] < y[roles["LeftUpLeg"]] + 0.4 * leg:
        raise BadFileError(
            f"{what}: its skeleton is not an upright biped (no head above the legs {sk.names[roles['LeftUpLeg']]!r} "
            f"and {sk.names[roles['RightUpLeg']]!r}); retarget plays a biped's motion on a biped"
        )


def build_joint_map(
    source: Skeleton, target: Skeleton, *, label: str = "the motion", target_label: str = "the character"
) -> JointMap:
    """The automatic joint map from ``source`` (the motion) to ``target`` (the character).

    Raises
    ------
    DrawoverError
        When the source or the target (``label``, ``target_label`` name them) is not a biped with legs and
        a head: nothing could be planted.
    """
    rs, rt = find_roles(source), find_roles(target)
    _check_biped(source, rs, label)
    _check_biped(target, rt, target_label)
    pairs: dict[int, int] = {}
    role_pairs: dict[str, tuple[int, int]] = {}
    for role, s in rs.items():
        if role in rt and not role.startswith("Spine") and s not in pairs and rt[role] not in pairs.values():
            pairs[s] = rt[role]
            role_pairs[role] = (s, rt[role])
    spine_s = [rs[k] for k in sorted((k for k in rs if k.startswith("Spine")), key=lambda k: int(k[5:]))]
    spine_t = [rt[k] for k in sorted((k for k in rt if k.startswith("Spine")), key=lambda k: int(k[5:]))]
    for k, (s, t) in enumerate(_spine_pairs(spine_s, spine_t)):
        if s not in pairs and t not in pairs.values():
            pairs[s], role_pairs[f"Spine{k}"] = t, (s, t)
    by_key = {normalise_name(target.names[j]): int(j) for j in target.joint_indices}
    tree_t = SkeletonTree(target)
    for s in source.joint_indices:  # source order: a joint's ancestors are decided before it
        t = by_key.get(normalise_name(source.names[s]))
        if t is None or int(s) in pairs or t in pairs.values():
            continue
        up = next((pairs[a] for a in SkeletonTree.ancestors_of(source, int(s)) if a in pairs), None)
        if up is None or tree_t.is_ancestor(up, t):  # same name, same place in the tree (Knight's thumbs are not)
            pairs[int(s)] = t
    return _make_map(source, target, pairs, role_pairs)


def _followers(target: Skeleton, used: set[int]) -> dict[int, int]:
    """Unmapped target joint -> the mapped sibling it sits on (same parent, same rest position)."""
    x0 = rest_positions(target)
    height = float(np.ptp(x0[target.is_joint, 1])) or 1.0
    out = {}
    for j in target.joint_indices:  # a loop over joints and their mapped siblings
        j = int(j)
        if j in used:
            continue
        for i in sorted(used):
            if target.parents[i] == target.parents[j] and np.linalg.norm(x0[i] - x0[j]) < 1e-3 * height:
                out[j] = i
                break
    return out


def _make_map(source: Skeleton, target: Skeleton, pairs: dict[int, int], role_pairs: dict) -> JointMap:
    ordered = sorted(pairs.items())
    used_t = set(pairs.values())
    follow = _followers(target, used_t)
    return JointMap(
        pairs=tuple((source.names[s], target.names[t]) for s, t in ordered),
        roles={r: (source.names[s], target.names[t]) for r, (s, t) in role_pairs.items() if pairs.get(s) == t},
        source_unmapped=tuple(source.names[j] for j in source.joint_indices if int(j) not in pairs),
        target_unmapped=tuple(
            target.names[j] for j in target.joint_indices if int(j) not in used_t and int(j) not in follow
        ),
        followers=tuple((target.names[j], target.names[i]) for j, i in follow.items()),
    )


def _check_name(name: object, skeleton: Skeleton, side: str, where: str) -> int:
    if not isinstance(name, str) or name not in skeleton.names:
        close = difflib.get_close_matches(str(name), skeleton.names, n=3, cutoff=0.5)
        hint = f"close names: {', '.join(close)}" if close else f"see drawover info for the {side}'s joints"
        raise BadFileError(f"{where}: {name!r} is not a joint of the {side}; {hint}")
    return node_index(skeleton, name)


def apply_overrides(
    joint_map: JointMap, source: Skeleton, target: Skeleton, overrides: dict, *, where: str = "--map"
) -> JointMap:
    """``joint_map`` with the pairs of ``overrides`` (``{source joint: target joint or null}``) replacing its own.

    A ``null`` target unmaps the source joint. ``where`` (the map file) starts every error message.

    Raises
    ------
    DrawoverError
        For a joint that does not exist on its side (the message gives close names), or two source joints
        sent to one target joint.
    """
    if not isinstance(overrides, dict):
        raise BadFileError(f'{where}: a joint map is a JSON object {{"source joint": "target joint", ...}}')
    pairs = {node_index(source, s): node_index(target, t) for s, t in joint_map.pairs}
    parsed: dict[int, int | None] = {}
    taken: dict[int, int] = {}
    for s_name, t_name in overrides.items():
        s = _check_name(s_name, source, "motion", where)
        parsed[s] = None if t_name is None else _check_name(t_name, target, "character", where)
    for s, t in parsed.items():  # the overrides' own joints leave the automatic map first
        pairs.pop(s, None)
        if t is not None and t in taken:
            raise BadFileError(
                f"{where}: {source.names[taken[t]]!r} and {source.names[s]!r} both drive {target.names[t]!r}; keep one"
            )
        if t is not None:
            taken[t] = s
    for t, s in taken.items():  # an automatic pair onto an overridden target joint gives way
        for other in [o for o, tt in pairs.items() if tt == t]:
            del pairs[other]
        pairs[s] = t
    roles = {r: (node_index(source, s), node_index(target, t)) for r, (s, t) in joint_map.roles.items()}
    return _make_map(source, target, pairs, roles)


def map_indices(joint_map: JointMap, source: Skeleton, target: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """The pairs as node indices ``(source (K,), target (K,))``; ``DrawoverError`` for a name that is missing."""
    try:
        s = np.array([node_index(source, a) for a, _ in joint_map.pairs], dtype=np.int64)
        t = np.array([node_index(target, b) for _, b in joint_map.pairs], dtype=np.int64)
    except KeyError as e:
        raise DrawoverError(f"joint map: {e.args[0]!r} is not a joint of its skeleton") from None
    return s, t
