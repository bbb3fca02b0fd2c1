"""The procedural demo creature: a friendly blobby cartoon character built with no input files.

A round pear-shaped body with a light belly, a big head with two eyes and a small mouth, two
antennae with a ball at each tip, two stubby arms with mitten hands and two short legs with big feet.
It is a smooth union of capsules and ellipsoids around its bones, meshed and skinned by
:func:`drawover.rig.body.build_body`. Height about 1.5 m, feet at y = 0, facing +Z, +Y up; its left
side is +X. The skeleton's rest rotations are all identity (rest translations are the offsets
between joint positions), which :func:`drawover.demo.dance.dance_animation` relies on.
"""

from __future__ import annotations

import numpy as np

from drawover.demo.dance import dance_animation
from drawover.geometry.transforms import invert_affine, trs_to_matrix
from drawover.rig.body import Blob, Paint, build_body
from drawover.rig.character import Character, SkinnedMesh
from drawover.rig.fk import global_transforms
from drawover.rig.skeleton import Skeleton

BODY = (0.30, 0.70, 0.66, 1.0)  # teal
BELLY = (0.99, 0.91, 0.72, 1.0)  # cream
FEET = (0.20, 0.52, 0.50, 1.0)  # darker teal
TIP = (1.00, 0.45, 0.62, 1.0)  # pink antenna balls
SCLERA = (0.98, 0.98, 0.96, 1.0)
PUPIL = (0.07, 0.07, 0.12, 1.0)
MOUTH = (0.42, 0.08, 0.14, 1.0)
CHEEK = (0.98, 0.60, 0.62, 1.0)

# name, parent, world rest position (metres) of the centre-line and left-side joints; right mirrors left
_CENTRE = [
    ("root", None, (0.0, 0.0, 0.0)),
    ("hips", "root", (0.0, 0.50, 0.0)),
    ("spine", "hips", (0.0, 0.66, 0.0)),
    ("chest", "spine", (0.0, 0.84, 0.0)),
    ("neck", "chest", (0.0, 0.96, 0.0)),
    ("head", "neck", (0.0, 1.04, 0.0)),
]
_SIDE = [
    ("antenna1", "head", (0.07, 1.30, -0.02)),
    ("antenna2", "antenna1", (0.12, 1.39, -0.03)),
    ("antenna3", "antenna2", (0.17, 1.46, -0.02)),
    ("shoulder", "chest", (0.08, 0.88, 0.0)),
    ("upper_arm", "shoulder", (0.22, 0.87, 0.0)),
    ("forearm", "upper_arm", (0.37, 0.76, 0.02)),
    ("hand", "forearm", (0.50, 0.66, 0.05)),
    ("thigh", "hips", (0.12, 0.42, 0.0)),
    ("shin", "thigh", (0.14, 0.23, 0.03)),
    ("foot", "shin", (0.14, 0.08, 0.0)),
]


def creature_skeleton(lift: float = 0.0) -> tuple[Skeleton, np.ndarray]:
    """The creature's skeleton and its world rest transforms ``(J, 4, 4)``.

    ``lift`` (metres) is added to the hips' rest height (the mesh is moved to stand on y = 0).
    """
    rows = list(_CENTRE)
    for suffix, sx in (("_L", 1.0), ("_R", -1.0)):
        for name, parent, (x, y, z) in _SIDE:
            par = parent if parent in ("head", "chest", "hips") else parent + suffix
            rows.append((name + suffix, par, (sx * x, y, z)))
    names = tuple(r[0] for r in rows)
    world = np.array([r[2] for r in rows], dtype=np.float64)
    world[1:] += (0.0, lift, 0.0)
    parents = np.array([-1 if r[1] is None else names.index(r[1]) for r in rows], dtype=np.int64)
    local = world - np.where(parents[:, None] >= 0, world[np.maximum(parents, 0)], 0.0)
    n = len(names)
    sk = Skeleton(
        names=names,
        parents=parents,
        rest_translation=local,
        rest_rotation=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        rest_scale=np.ones((n, 3)),
        is_joint=np.ones(n, dtype=bool),
        source_index=np.arange(n, dtype=np.int64),
    )
    T = global_transforms(sk, trs_to_matrix(sk.rest_translation, sk.rest_rotation, sk.rest_scale)[None])[0]
    return sk, T


def _body(sk: Skeleton, T: np.ndarray, resolution: int) -> SkinnedMesh:
    """Mesh and skin the creature around its rest skeleton."""
    ix = sk.index
    P = T[:, :3, 3]
    n = sk.n_nodes
    radius = np.full((n, 2), 0.05)
    segments = []

    def bone(owner: str, end: str, r0: float, r1: float) -> None:
        segments.append((ix(owner), ix(end)))
        radius[ix(owner)] = (r0, r1)

    bone("hips", "spine", 0.20, 0.21)
    bone("spine", "chest", 0.21, 0.17)
    bone("chest", "neck", 0.15, 0.10)
    bone("neck", "head", 0.09, 0.10)
    blobs = [
        Blob(ix("spine"), (0.0, 0.60, 0.04), (0.28, 0.27, 0.25)),  # round belly
        Blob(ix("head"), (0.0, 1.15, 0.01), (0.24, 0.21, 0.21)),  # big head
    ]
    for s, sx in (("_L", 1.0), ("_R", -1.0)):
        bone("head", "antenna1" + s, 0.024, 0.022)
        segments.append((ix("chest"), ix("shoulder" + s)))  # chest owns several bones at one radius
        bone("antenna1" + s, "antenna2" + s, 0.022, 0.020)
        bone("antenna2" + s, "antenna3" + s, 0.020, 0.019)
        bone("shoulder" + s, "upper_arm" + s, 0.075, 0.07)
        bone("upper_arm" + s, "forearm" + s, 0.068, 0.058)
        bone("forearm" + s, "hand" + s, 0.058, 0.05)
        segments.append((ix("hips"), ix("thigh" + s)))
        bone("thigh" + s, "shin" + s, 0.10, 0.078)
        bone("shin" + s, "foot" + s, 0.075, 0.065)
        tip = P[ix("antenna3" + s)]
        d = tip - P[ix("antenna2" + s)]
        d /= np.linalg.norm(d)
        hand = P[ix("hand" + s)]
        h = hand - P[ix("forearm" + s)]
        h /= np.linalg.norm(h)
        foot = P[ix("foot" + s)]
        blobs += [
            Blob(ix("antenna3" + s), tuple(tip + 0.035 * d), (0.05, 0.05, 0.05), TIP, blend=0.012),
            Blob(ix("hand" + s), tuple(hand + 0.045 * h), (0.075, 0.07, 0.07), blend=0.02),  # mitten
            Blob(ix("hand" + s), tuple(hand + (sx * 0.0, 0.035, 0.06)), (0.032, 0.03, 0.035), blend=0.015),  # thumb
            Blob(ix("foot" + s), (foot[0], 0.055, 0.07), (0.095, 0.06, 0.15), FEET, blend=0.03),
            Blob(ix("head"), (sx * 0.085, 1.20, 0.175), (0.065, 0.07, 0.06), SCLERA, blend=0.0),
            Blob(ix("head"), (sx * 0.080, 1.195, 0.225), (0.032, 0.038, 0.02), PUPIL, blend=0.0),
        ]
    paints = [
        Paint((0.0, 0.58, 0.20), (0.21, 0.24, 0.14), BELLY, softness=0.012),
        Paint((0.0, 1.065, 0.21), (0.055, 0.028, 0.06), MOUTH, softness=0.006),
        Paint((0.145, 1.10, 0.17), (0.04, 0.025, 0.06), CHEEK, softness=0.012),
        Paint((-0.145, 1.10, 0.17), (0.04, 0.025, 0.06), CHEEK, softness=0.012),
    ]
    return build_body(
        sk,
        T,
        radius,
        segments=np.array(segments),
        blobs=blobs,
        paints=paints,
        blend=0.06,
        resolution=resolution,
        max_triangles=30_000,
        color=BODY,
    )


def build_creature(resolution: int = 112) -> Character:
    """The demo creature with its 4-second dance loop.

    Parameters
    ----------
    resolution : int
        Marching-cubes cells along the creature's longest side (112: about 1.4 cm cells, ~14k
        vertices).

    Returns
    -------
    Character
        Named ``"creature"``; 26 joints (root, hips, spine, chest, neck, head, antenna1-3, shoulder,
        upper_arm, forearm, hand, thigh, shin, foot, with ``_L``/``_R`` suffixes), one skinned part
        with per-vertex colours, and one animation ``"dance"``.
    """
    sk, T = creature_skeleton()
    mesh = _body(sk, T, resolution)
    # stand on the floor: move the hips (and with them every joint but the root) and the mesh
    dy = float(mesh.positions[:, 1].min())
    sk, T = creature_skeleton(lift=-dy)
    positions = mesh.positions - (0.0, dy, 0.0)
    mesh = SkinnedMesh(
        positions=positions,
        normals=mesh.normals,
        faces=mesh.faces,
        uv=None,
        colors=mesh.colors,
        bone_index=mesh.bone_index,
        bone_weight=mesh.bone_weight,
        bone_node=mesh.bone_node,
        inverse_bind=invert_affine(T[mesh.bone_node]),
        morph_positions=mesh.morph_positions,
        morph_names=(),
        morph_default=np.zeros(0),
        morph_node=np.zeros(0, dtype=np.int64),
        parts=mesh.parts,
    )
    return Character(name="creature", source=None, skeleton=sk, mesh=mesh, animations=(dance_animation(sk),))
