"""FK and skinning on an analytic two-bone chain."""

import numpy as np

from drawover.geometry.transforms import rotvec_to_quat
from drawover.rig.character import Part, SkinnedMesh
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics
from drawover.rig.skeleton import Skeleton
from drawover.rig.skinning import skin_normals, skin_vertices


def _chain():
    sk = Skeleton(
        names=("root", "elbow"),
        parents=np.array([-1, 0]),
        rest_translation=np.array([[0.0, 0, 0], [1.0, 0, 0]]),
        rest_rotation=np.tile([0, 0, 0, 1.0], (2, 1)),
        rest_scale=np.ones((2, 3)),
        is_joint=np.ones(2, bool),
        source_index=np.arange(2),
    )
    # bind pose = rest pose; inverse bind = inverse of rest world transforms
    ibm = np.tile(np.eye(4), (2, 1, 1))
    ibm[1, 0, 3] = -1.0
    pos = np.array([[0.5, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 0.1, 0.0]])
    mesh = SkinnedMesh(
        positions=pos,
        normals=np.array([[0, 1.0, 0]] * 3),
        faces=np.array([[0, 1, 2]]),
        uv=None,
        colors=np.ones((3, 4)),
        bone_index=np.array([[0, 1], [1, 0], [0, 1]]),
        bone_weight=np.array([[1.0, 0.0], [1.0, 0.0], [0.5, 0.5]]),
        bone_node=np.array([0, 1]),
        inverse_bind=ibm,
        morph_positions=np.zeros((1, 3, 3)),
        morph_names=("m",),
        morph_default=np.zeros(1),
        morph_node=np.array([0]),
        parts=(Part("p", 0, 0, 0, 0, 3, 0, 1, "", True),),
    )
    return sk, mesh


def test_elbow_bend_moves_forearm_vertices_analytically():
    sk, mesh = _chain()
    q = np.stack([[0, 0, 0, 1.0], rotvec_to_quat([0, 0, np.pi / 2])])
    clip = Clip("bend", 24, 0, q[None], sk.rest_translation[None], np.ones((1, 2, 3)), np.zeros((1, 1)))
    G = forward_kinematics(sk, clip)
    np.testing.assert_allclose(G[0, 1, :3, 3], [1, 0, 0])
    V = skin_vertices(mesh, G)[0]
    np.testing.assert_allclose(V[0], [0.5, 0, 0], atol=1e-12)  # on the upper bone only
    np.testing.assert_allclose(V[1], [1.0, 1.0, 0], atol=1e-12)  # forearm tip rotated 90 deg about z at x=1
    # half/half: the average of both bones' transforms of the bind position
    np.testing.assert_allclose(V[2], 0.5 * np.array([1.0, 0.1, 0]) + 0.5 * np.array([0.9, 0.0, 0]), atol=1e-12)
    n = skin_normals(mesh, G, mesh.normals)[0]
    np.testing.assert_allclose(n[1], [-1, 0, 0], atol=1e-12)


def test_rest_pose_returns_bind_mesh_and_morphs_apply_before_skinning():
    sk, mesh = _chain()
    clip = Clip("rest", 24, 0, sk.rest_rotation[None], sk.rest_translation[None], np.ones((1, 2, 3)), np.zeros((1, 1)))
    G = forward_kinematics(sk, clip)
    np.testing.assert_allclose(skin_vertices(mesh, G)[0], mesh.positions, atol=1e-12)
    mp = mesh.morph_positions.copy()
    mp[0, 1] = [0.0, 0.5, 0.0]
    m2 = SkinnedMesh(**{**mesh.__dict__, "morph_positions": mp})
    q = np.stack([[0, 0, 0, 1.0], rotvec_to_quat([0, 0, np.pi / 2])])
    bent = Clip("bend", 24, 0, q[None], sk.rest_translation[None], np.ones((1, 2, 3)), np.ones((1, 1)))
    V = skin_vertices(m2, forward_kinematics(sk, bent), bent.morph_weights)[0]
    # the delta (0, 0.5, 0) in bind space is rotated by the elbow: it becomes (-0.5, 0, 0)
    np.testing.assert_allclose(V[1], [1.0 - 0.5, 1.0, 0], atol=1e-12)


def test_offsets_weighted_per_frame_are_skinned_into_a_given_array():
    """``skin_positions(..., offsets, alpha, out=)`` against the textbook sum over influences, frame by frame."""
    import pytest

    from drawover.rig.skinning import skin_positions, skinning_matrices

    sk, mesh = _chain()
    rng = np.random.default_rng(3)
    T = 5
    q = np.stack([np.tile([0, 0, 0, 1.0], (T, 1)), rotvec_to_quat(rng.normal(0, 0.8, (T, 3)))], 1)
    clip = Clip("wave", 24, 0, q, np.broadcast_to(sk.rest_translation, (T, 2, 3)).copy(), np.ones((T, 2, 3)),
                np.zeros((T, 1)))  # fmt: skip
    G = forward_kinematics(sk, clip)
    offsets = rng.normal(0, 0.2, (2, 3, 3))
    alpha = rng.uniform(0, 1, (T, 2))
    M = skinning_matrices(mesh, G)
    truth = np.zeros((T, 3, 3))
    for t in range(T):
        for v in range(3):
            p = np.append(mesh.positions[v] + alpha[t] @ offsets[:, v], 1.0)
            for b, w in zip(mesh.bone_index[v], mesh.bone_weight[v], strict=True):
                truth[t, v] += w * (M[t, b] @ p)[:3]
    baked = np.full((T + 2, 3, 3), np.nan)
    got = skin_positions(mesh, G, mesh.positions, offsets, alpha, out=baked[1 : T + 1])
    assert np.shares_memory(got, baked)
    np.testing.assert_allclose(baked[1 : T + 1], truth, atol=1e-12)
    assert np.isnan(baked[0]).all() and np.isnan(baked[-1]).all()  # nothing written outside the slice
    with pytest.raises(ValueError, match="out must be"):
        skin_positions(mesh, G, mesh.positions, offsets, alpha, out=np.zeros((T, 3, 3), np.float32))


def test_many_vertices_and_frames_match_the_dense_blend():
    """Past one task's block of vertices and with more tasks than frames: against numpy's dense blend."""
    import dataclasses

    from drawover.rig.skinning import skin_positions, skinning_matrices

    sk, mesh = _chain()
    rng = np.random.default_rng(11)
    V, T = 1300, 7
    w = rng.uniform(0.0, 1.0, (V, 2))
    w[::5, 1] = 0.0  # some one-bone vertices
    big = dataclasses.replace(mesh, positions=rng.normal(0, 1, (V, 3)), normals=None, faces=np.zeros((0, 3), np.int64),
                              colors=np.ones((V, 4)), bone_index=np.tile([0, 1], (V, 1)),
                              bone_weight=w / w.sum(1, keepdims=True), morph_positions=np.zeros((1, V, 3)))  # fmt: skip
    q = np.stack([rotvec_to_quat(rng.normal(0, 0.5, (T, 3))), rotvec_to_quat(rng.normal(0, 0.8, (T, 3)))], 1)
    clip = Clip("wave", 24, 0, q, np.broadcast_to(sk.rest_translation, (T, 2, 3)).copy(), np.ones((T, 2, 3)),
                np.zeros((T, 1)))  # fmt: skip
    G = forward_kinematics(sk, clip)
    offsets = rng.normal(0, 0.1, (1, V, 3))
    alpha = rng.uniform(0, 1, (T, 1))
    M = skinning_matrices(big, G)
    S = np.einsum("vb,tbij->tvij", big.bone_weight, M[:, big.bone_index[0]])  # bones 0 and 1 for every vertex
    p = big.positions[None] + alpha[:, :, None] * offsets
    want = np.einsum("tvij,tvj->tvi", S[..., :3, :3], p) + S[..., :3, 3]
    np.testing.assert_allclose(skin_positions(big, G, big.positions, offsets, alpha), want, atol=1e-12)


def test_skinned_normals_are_the_inverse_transpose_and_survive_a_zero_scale():
    """Against a plain inverse-transpose per vertex (invertible case), a mirror, and a collapsed axis."""
    from types import SimpleNamespace

    from drawover.rig import skinning

    rng = np.random.default_rng(7)
    M = rng.normal(size=(2, 5, 3, 3)) + 3 * np.eye(3)
    M[1, 0] = np.diag([1.0, -1.0, 1.0])  # a mirror: the normal flips with the surface, not twice
    M[1, 1] = np.diag([1.0, 0.0, 1.0])  # a part squashed flat along y
    normals = rng.normal(size=(5, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    A = np.zeros((2, 5, 3, 4))  # blended affine matrices, (T, V, 3, 4)
    A[..., :3, :3] = M
    orig = skinning.blended_matrices, skinning.skinning_matrices
    try:
        skinning.blended_matrices = lambda mesh, S: S
        skinning.skinning_matrices = lambda mesh, T: T
        n = skinning.skin_normals(SimpleNamespace(), A, normals)
    finally:
        skinning.blended_matrices, skinning.skinning_matrices = orig
    ref = np.stack([np.linalg.inv(M[0, v]).T @ normals[v] for v in range(5)])  # the plain reference
    np.testing.assert_allclose(n[0], ref / np.linalg.norm(ref, axis=-1, keepdims=True), atol=1e-12)
    np.testing.assert_allclose(n[1, 0], normals[0] * [1, -1, 1], atol=1e-12)
    assert np.isfinite(n).all()
    # flattened along y, a surface keeps only its normal along y (the x/z parts of it have no area left)
    np.testing.assert_allclose(np.abs(n[1, 1]), [0, 1, 0], atol=1e-12)
