"""The generated body: closed and oriented, skinned sensibly, within its bones' radii, fast enough."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from drawover.geometry.transforms import trs_to_matrix
from drawover.rig.body import build_body
from drawover.rig.fk import global_transforms
from drawover.rig.skeleton import Skeleton
from drawover.rig.skinning import skin_vertices


def _humanoid(scale: float = 1.0) -> tuple[Skeleton, np.ndarray]:
    """A CMU-like 31-joint skeleton: a zero-length hip joint, tiny fingers and thumbs."""
    rows = [("Hips", -1, (0, 0.95, 0)), ("LowerBack", 0, (0, 0.1, 0)), ("Spine", 1, (0, 0.12, 0)),
            ("Spine1", 2, (0, 0.12, 0)), ("Neck", 3, (0, 0.1, 0)), ("Neck1", 4, (0, 0.06, 0)),
            ("Head", 5, (0, 0.06, 0)), ("HeadEnd", 6, (0, 0.2, 0))]  # fmt: skip
    for s in (1.0, -1.0):
        rows += [(f"HipJoint{s}", 0, (0, 0, 0)), (f"UpLeg{s}", len(rows), (s * 0.1, -0.05, 0)),
                 (f"Leg{s}", len(rows) + 1, (0, -0.42, 0)), (f"Foot{s}", len(rows) + 2, (0, -0.42, 0)),
                 (f"Toe{s}", len(rows) + 3, (0, -0.04, 0.12))]  # fmt: skip
        base = len(rows)
        rows += [(f"Shoulder{s}", 3, (s * 0.05, 0.08, 0)), (f"Arm{s}", base, (s * 0.14, 0, 0)),
                 (f"ForeArm{s}", base + 1, (s * 0.28, 0, 0)), (f"Hand{s}", base + 2, (s * 0.25, 0, 0)),
                 (f"Fingers{s}", base + 3, (s * 0.04, 0, 0)), (f"Thumb{s}", base + 3, (s * 0.02, 0, 0.02))]  # fmt: skip
    names = tuple(r[0] for r in rows)
    n = len(names)
    sk = Skeleton(
        names=names,
        parents=np.array([r[1] for r in rows]),
        rest_translation=np.array([r[2] for r in rows], dtype=float) * scale,
        rest_rotation=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        rest_scale=np.ones((n, 3)),
        is_joint=np.array([not r[0].endswith("End") for r in rows]),
        source_index=np.arange(n),
    )
    L = trs_to_matrix(sk.rest_translation, sk.rest_rotation, sk.rest_scale)[None]
    return sk, global_transforms(sk, L)[0]


def _check_closed_oriented(verts: np.ndarray, faces: np.ndarray) -> None:
    # every directed edge once, and its reverse once: closed, manifold, consistently oriented
    d = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = d[:, 0] * len(verts) + d[:, 1]
    rev = d[:, 1] * len(verts) + d[:, 0]
    assert len(np.unique(key)) == len(key), "a directed edge is used twice (inconsistent orientation)"
    assert np.all(np.isin(rev, key)), "an edge has only one face (the surface is open)"
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0 > 0, "faces are clockwise seen from outside"


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-30), 0, 1)
    return np.linalg.norm(p - a - t[:, None] * ab, axis=1)


@pytest.mark.parametrize("scale", [0.5 / 1.9, 1.0, 2.0 / 1.9])
def test_body_closed_skinned_within_radius(scale: float) -> None:
    sk, G = _humanoid(scale)
    height = 1.9 * scale
    radius = np.full(sk.n_nodes, 0.045 * height)
    mesh = build_body(sk, G, radius)
    _check_closed_oriented(mesh.positions, mesh.faces)
    assert 2000 < mesh.n_faces <= 30_000
    # weights: at most 4 influences, non-negative, rows sum to 1, on joints only
    assert mesh.bone_index.shape[1] <= 4
    assert np.all(mesh.bone_weight >= 0)
    np.testing.assert_allclose(mesh.bone_weight.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(sk.is_joint[mesh.bone_node])
    np.testing.assert_allclose(
        mesh.inverse_bind @ G[mesh.bone_node], np.broadcast_to(np.eye(4), G[mesh.bone_node].shape), atol=1e-9
    )
    # each vertex lies within the radius (+ blend bulge + a grid cell) of a bone of its dominant joint
    dom = mesh.bone_node[mesh.bone_index[np.arange(mesh.n_vertices), np.argmax(mesh.bone_weight, axis=1)]]
    P = G[:, :3, 3]
    best = np.full(mesh.n_vertices, np.inf)
    for j in range(sk.n_nodes):  # test-side truth: the joint's segments to its children, or a stub
        kids = np.flatnonzero(sk.parents == j)
        ends = [P[k] for k in kids] or [P[j] + 0.4 * (P[j] - P[sk.parents[j]])]
        sel = dom == j
        for e in ends:
            best[sel] = np.minimum(best[sel], _segment_distance(mesh.positions[sel], P[j], e))
    tol = 0.03 * height + 0.03 * height  # blend width (default 3 %) + about two grid cells
    assert np.all(best <= radius[0] + tol), float(np.max(best - radius[0]))
    # most vertices hug their bone closely
    assert np.median(np.abs(best - radius[0])) < 0.01 * height
    # the rest pose skins to the bind mesh
    np.testing.assert_allclose(skin_vertices(mesh, G[None])[0], mesh.positions, atol=1e-9)
    n = mesh.normals
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)


def test_auto_radius_real_bvh(assets: Path) -> None:
    from drawover.io.bvh import read_bvh, rest_world_transforms

    for name in ("bvh_cmu_131_01_walk/131_01.bvh", "bvh_animdrawings_jesse_dance/jesse_dance.bvh"):
        sk, _, _ = read_bvh(assets / name)
        G = rest_world_transforms(sk)
        t0 = time.perf_counter()
        mesh = build_body(sk, G, None)
        dt = time.perf_counter() - t0
        assert dt < 2.0, f"{name}: build_body took {dt:.2f} s"
        assert mesh.n_faces <= 30_000
        _check_closed_oriented(mesh.positions, mesh.faces)
        np.testing.assert_allclose(mesh.bone_weight.sum(axis=1), 1.0, atol=1e-12)
        # the body wraps the skeleton: its box covers every joint, and is not much bigger
        P = G[sk.joint_indices, :3, 3]
        lo, hi = mesh.positions.min(0), mesh.positions.max(0)
        size = np.max(P.max(0) - P.min(0))
        assert np.all(lo <= P.min(0)) and np.all(hi >= P.max(0))
        assert np.all(lo > P.min(0) - 0.15 * size) and np.all(hi < P.max(0) + 0.15 * size)


def test_bad_radius_shape() -> None:
    sk, G = _humanoid()
    with pytest.raises(ValueError, match="radius"):
        build_body(sk, G, np.ones(3))
