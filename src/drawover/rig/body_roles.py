"""The roles of a humanoid skeleton's joints (which joint is the hips, the left knee ...), by name and by shape.

A humanoid is described by *roles*: ``Hips``, the spine joints between the hips and the chest (``Spine0``,
``Spine1`` ...), ``Chest`` (where the arms branch off), ``Neck``, ``Head`` and per side ``Shoulder``
(clavicle), ``Arm``, ``ForeArm``, ``Hand``, ``UpLeg``, ``Leg``, ``Foot``, ``ToeBase`` (``LeftArm``,
``RightFoot`` ...). :mod:`drawover.rig.joint_map` pairs the joints of two skeletons by role.

Decisions, written once
-----------------------
Names
    A joint name is normalised: the part after the last ``:`` or ``|`` (``mixamorig:Hips``,
    ``HumanArmature|Foot.L``), split into words at separators, case changes and digits, common prefixes
    dropped (``armature``, ``skeleton``, ``mixamorig``, ``bip01``), a side word (``left``/``l``, ``right``/``r``,
    also glued on as in CMU's ``lfemur``) taken out. The remaining words, joined, are looked up in
    :data:`SYNONYMS` (``UpperArm.L``, ``LeftArm``, ``lShldr`` and ``lhumerus`` are all ``LeftArm``).
    Numbered chain names such as CesiumMan's ``leg_joint_L_1`` match nothing on purpose: ``leg`` alone
    would mean the shin.
Structure
    Names are checked against the tree: ``Hips`` is always the lowest common ancestor of the two upper
    legs (the Quaternius rigs call their first spine joint ``Hips`` and hang the legs on ``Body``);
    ``Chest`` is the lowest common ancestor of the two arm chains; the spine joints are the joints on the
    path from ``Hips`` to ``Chest``. Where names do not give the legs or arms, the tree does: legs are the
    two chains that go down from a joint to near the floor, arms the two chains of the upper body that
    reach out furthest to either side, and the head chain goes up from the chest. Left is the side of
    ``up x forward``, forward being the mean toe direction (else +Z, glTF's facing).
"""

from __future__ import annotations

import re

import numpy as np

from drawover.geometry.transforms import trs_to_matrix
from drawover.rig.fk import global_transforms
from drawover.rig.skeleton import Skeleton

__all__ = ["SYNONYMS", "SkeletonTree", "find_roles", "node_index", "normalise_name", "rest_positions"]

#: Normalised name (side removed) -> role without side. Limb roles get ``Left``/``Right`` prepended.
SYNONYMS: dict[str, str] = {
    **dict.fromkeys(["hips", "hip", "pelvis", "root"], "Hips"),
    **dict.fromkeys(["neck"], "Neck"),
    **dict.fromkeys(["head"], "Head"),
    **dict.fromkeys(["shoulder", "clavicle", "collar"], "Shoulder"),
    **dict.fromkeys(["arm", "upperarm", "uparm", "shldr", "humerus"], "Arm"),
    **dict.fromkeys(["forearm", "lowerarm", "elbow", "radius"], "ForeArm"),
    **dict.fromkeys(["hand", "wrist", "palm", "fist"], "Hand"),
    **dict.fromkeys(["upleg", "upperleg", "thigh", "femur"], "UpLeg"),
    **dict.fromkeys(["leg", "lowerleg", "shin", "calf", "knee", "tibia"], "Leg"),
    **dict.fromkeys(["foot", "ankle"], "Foot"),
    **dict.fromkeys(["toebase", "toe", "toes", "ball"], "ToeBase"),
}
_CENTRE = {"Hips", "Neck", "Head"}
_ARM = ("Shoulder", "Arm", "ForeArm", "Hand")
_LEG = ("UpLeg", "Leg", "Foot", "ToeBase")
_PREFIXES = ("mixamorig", "armature", "skeleton", "bip01", "bip", "def")
_SIDES = {"left": "Left", "l": "Left", "right": "Right", "r": "Right"}
_WORD = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|[0-9]+")


def normalise_name(name: str) -> tuple[str, str]:
    """``(side, key)`` of a joint name: side ``"Left"``, ``"Right"`` or ``""``; key the lower-case rest.

    >>> normalise_name("mixamorig:LeftUpLeg"), normalise_name("UpperArm.L"), normalise_name("lfemur")
    (('Left', 'upleg'), ('Left', 'upperarm'), ('Left', 'femur'))
    """
    tail = re.split(r"[:|]", name)[-1]
    words = [w.lower() for w in _WORD.findall(tail)]
    while len(words) > 1 and words[0] in _PREFIXES:
        words = words[1:]
    side = ""
    for i, w in enumerate(words):
        if w in _SIDES and len(words) > 1:
            side = _SIDES[w]
            words = words[:i] + words[i + 1 :]
            break
    key = "".join(words)
    if not side and len(words) == 1 and key[:1] in ("l", "r") and key[1:] in SYNONYMS:
        side, key = _SIDES[key[0]], key[1:]  # CMU ASF names: lfemur, rhand
    return side, key


def rest_positions(skeleton: Skeleton) -> np.ndarray:
    """World positions of every node in the rest pose. ``(J, 3)``."""
    L = trs_to_matrix(skeleton.rest_translation, skeleton.rest_rotation, skeleton.rest_scale)
    return global_transforms(skeleton, L[None])[0, :, :3, 3]


class SkeletonTree:
    """Parent links, rest positions and helpers over the skin joints of one skeleton."""

    def __init__(self, skeleton: Skeleton) -> None:
        self.sk = skeleton
        self.pos = rest_positions(skeleton)
        self.joints = [int(j) for j in skeleton.joint_indices]
        self.is_joint = skeleton.is_joint
        jp = self.pos[self.joints] if self.joints else self.pos
        self.height = float(np.ptp(jp[:, 1])) or 1.0
        self.floor = float(jp[:, 1].min())
        self.children: dict[int, list[int]] = {j: [] for j in range(skeleton.n_nodes)}
        for j in range(skeleton.n_nodes):
            p = int(skeleton.parents[j])
            if p >= 0:
                self.children[p].append(j)

    def ancestors(self, j: int) -> list[int]:
        return self.ancestors_of(self.sk, j)

    @staticmethod
    def ancestors_of(sk: Skeleton, j: int) -> list[int]:
        out, p = [], int(sk.parents[j])
        while p >= 0:
            out.append(p)
            p = int(sk.parents[p])
        return out

    def is_ancestor(self, a: int, j: int) -> bool:
        return a in self.ancestors(j)

    def lca(self, a: int, b: int) -> int:
        up = set([a, *self.ancestors(a)])
        for x in [b, *self.ancestors(b)]:
            if x in up:
                return x
        return -1

    def path(self, top: int, j: int) -> list[int]:
        """Nodes strictly between ``top`` and ``j`` (top-down), skin joints only."""
        chain = []
        for x in self.ancestors(j):
            if x == top:
                return [c for c in reversed(chain) if self.is_joint[c]]
            chain.append(x)
        return []

    def subtree(self, j: int) -> list[int]:
        out, stack = [], [j]
        while stack:
            x = stack.pop()
            out.append(x)
            stack.extend(self.children[x])
        return [x for x in out if self.is_joint[x]]

    def zero_length(self, j: int) -> bool:
        p = int(self.sk.parents[j])
        return p >= 0 and float(np.linalg.norm(self.pos[j] - self.pos[p])) < 1e-3 * self.height

    def left_axis(self, toes: list[tuple[int, int]]) -> np.ndarray:
        fwd = np.zeros(3)
        for foot, toe in toes:
            fwd += self.pos[toe] - self.pos[foot]
        fwd[1] = 0.0
        if np.linalg.norm(fwd) < 1e-3 * self.height:
            fwd = np.array([0.0, 0.0, 1.0])
        fwd /= np.linalg.norm(fwd)
        return np.cross([0.0, 1.0, 0.0], fwd)


def _name_roles(tree: SkeletonTree) -> dict[str, int]:
    """Roles from names; per side the arm candidates are ordered along the chain (CMU ``Shoulder`` = arm)."""
    found: dict[str, list[int]] = {}
    for j in tree.joints:
        side, key = normalise_name(tree.sk.names[j])
        role = "UpLeg" if key == "hip" and side else SYNONYMS.get(key)  # CMU's LeftHip is the thigh
        if role is None or (role in _CENTRE) != (side == ""):
            continue
        found.setdefault(side + role, []).append(j)
    roles: dict[str, int] = {}
    for side in ("Left", "Right"):
        sh = sorted(found.get(side + "Shoulder", []), key=lambda j: len(tree.ancestors(j)))
        if len(sh) == 2 and side + "Arm" not in found:  # CMU: Collar -> Shoulder -> Elbow
            found[side + "Shoulder"], found[side + "Arm"] = [sh[0]], [sh[1]]
        elif (
            len(sh) == 1
            and side + "Arm" not in found
            and any(_joint_parent(tree, f) == sh[0] for f in found.get(side + "ForeArm", []))
        ):  # a "shoulder" whose child is the elbow is the upper arm
            found[side + "Arm"] = found.pop(side + "Shoulder")
    for role, js in found.items():
        roles[role] = min(js, key=lambda j: len(tree.ancestors(j)))  # nearest the root (wrist before lhand)
    return roles


def _joint_parent(tree: SkeletonTree, j: int) -> int:
    """Nearest ancestor of ``j`` that is a skin joint away from ``j``'s own place (-1 if none)."""
    for a in tree.ancestors(j):
        if tree.is_joint[a] and not tree.zero_length(a):
            return a
    return -1


def _leg_chains(tree: SkeletonTree) -> list[list[int]]:
    """Chains that go down to near the floor from a common parent (the pelvis): joints top-down."""
    best: list[list[int]] = []
    for j in tree.joints:
        down = []
        for c in tree.children[j]:
            sub = tree.subtree(c)
            if not sub:
                continue
            low = min(sub, key=lambda x: tree.pos[x, 1])
            drop = tree.pos[j, 1] - tree.pos[low, 1]
            if drop > 0.25 * (tree.pos[j, 1] - tree.floor) > 0 and tree.pos[low, 1] < tree.floor + 0.2 * tree.height:
                down.append([x for x in [*tree.path(j, low), low] if not tree.zero_length(x)] or [low])
        if len(down) >= 2:
            best = down  # the deepest such joint wins (joints are sorted parents first)
    if len(best) > 2:
        best = sorted(best, key=lambda ch: tree.pos[ch[-1], 1])[:2]
    return best


def _assign_chain(chain: list[int], names: tuple[str, ...]) -> dict[str, int]:
    """Roles of a leg (4 names) or arm (4 names) chain listed top-down."""
    n = len(chain)
    if n >= 4:
        picked = chain[:4]
    elif names == _ARM:  # no clavicle: arm, forearm, hand
        return dict(zip(names[1 : 1 + n], chain, strict=False))
    else:
        picked = chain
    return dict(zip(names, picked, strict=False))


def _topology_roles(tree: SkeletonTree, roles: dict[str, int]) -> None:
    """Fill leg, arm and head roles the names did not give, from the shape of the tree."""
    if not all(s + r in roles for s in ("Left", "Right") for r in ("UpLeg", "Leg")):
        legs = _leg_chains(tree)
        if len(legs) == 2:
            toes = [(ch[2], ch[3]) for ch in legs if len(ch) >= 4]
            left = tree.left_axis(toes)
            pelvis = tree.lca(legs[0][0], legs[1][0])
            legs.sort(key=lambda ch: -float((tree.pos[ch[0]] - tree.pos[pelvis]) @ left))
            for side, ch in zip(("Left", "Right"), legs, strict=True):
                for r, j in _assign_chain(ch, _LEG).items():
                    roles.setdefault(side + r, j)
    if "LeftUpLeg" in roles and "RightUpLeg" in roles:
        roles["Hips"] = tree.lca(roles["LeftUpLeg"], roles["RightUpLeg"])
    hips = roles.get("Hips")
    if hips is None:
        return
    legs_set = {j for s in ("Left", "Right") for r in _LEG if (j := roles.get(s + r)) is not None}
    upper = [j for j in tree.subtree(hips) if j != hips and not any(tree.is_ancestor(u, j) or u == j for u in
             (roles.get("LeftUpLeg"), roles.get("RightUpLeg")) if u is not None) and j not in legs_set]  # fmt: skip
    if not upper:
        return
    if not all(s + r in roles for s in ("Left", "Right") for r in ("Arm", "ForeArm", "Hand")):
        toes = [(roles[s + "Foot"], roles[s + "ToeBase"]) for s in ("Left", "Right") if s + "ToeBase" in roles]
        left = tree.left_axis(toes)
        lat = (tree.pos[upper] - tree.pos[hips]) @ left
        tips = {"Left": upper[int(np.argmax(lat))], "Right": upper[int(np.argmin(lat))]}
        if lat.max() > 0.1 * tree.height and lat.min() < -0.1 * tree.height:
            chest = tree.lca(tips["Left"], tips["Right"])
            for side, tip in tips.items():
                chain = [x for x in [*tree.path(chest, tip), tip] if not tree.zero_length(x)]
                for r, j in _assign_chain(chain, _ARM).items():
                    roles.setdefault(side + r, j)
    arm_roots = [roles.get(s + r) for s in ("Left", "Right") for r in ("Shoulder", "Arm")]
    left_root = roles.get("LeftShoulder", roles.get("LeftArm"))
    right_root = roles.get("RightShoulder", roles.get("RightArm"))
    if left_root is None or right_root is None:
        return
    chest = tree.lca(left_root, right_root)
    roles["Chest"] = chest
    if "Head" not in roles:
        arms = {x for r in arm_roots if r is not None for x in tree.subtree(r)}
        above = [j for j in tree.subtree(chest) if j != chest and j not in arms]
        if above:
            head = max(above, key=lambda j: tree.pos[j, 1])
            roles["Head"] = head
            neck = [x for x in tree.path(chest, head) if not tree.zero_length(x)]
            if neck:
                roles.setdefault("Neck", neck[0])


def find_roles(skeleton: Skeleton) -> dict[str, int]:
    """Role -> node index on one skeleton (names first, the tree where names say nothing).

    Spine joints between ``Hips`` and ``Chest`` are ``Spine0``, ``Spine1`` ... top-down.
    """
    tree = SkeletonTree(skeleton)
    roles = _name_roles(tree)
    _topology_roles(tree, roles)
    if "Hips" in roles and "Chest" in roles and roles["Chest"] != roles["Hips"]:
        if tree.is_ancestor(roles["Hips"], roles["Chest"]):
            spine = [x for x in tree.path(roles["Hips"], roles["Chest"]) if not tree.zero_length(x)]
            for k, j in enumerate(spine):
                roles[f"Spine{k}"] = j
    return roles


def node_index(skeleton: Skeleton, name: str) -> int:
    """Index of the skin joint called ``name`` (a rigid mesh node may share it), else of any node; ``KeyError``."""
    hits = [i for i, n in enumerate(skeleton.names) if n == name]
    if not hits:
        raise KeyError(name)
    joints = [i for i in hits if skeleton.is_joint[i]]
    return (joints or hits)[0]
