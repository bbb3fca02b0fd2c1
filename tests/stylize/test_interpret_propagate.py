"""Interpretation and propagation against the projection and skinning they must invert."""

import numpy as np

from drawover.geometry.transforms import look_at, rotvec_to_quat
from drawover.rig.character import Part, SkinnedMesh
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics
from drawover.rig.skeleton import Skeleton
from drawover.rig.skinning import skin_vertices
from drawover.stylize.assemble import example_weights
from drawover.stylize.interpret import disparity_to_world
from drawover.stylize.propagate import bind_space_offsets
from drawover.view.camera import look_at_camera, orthographic

rng = np.random.default_rng(1)


def test_offsets_project_exactly_to_the_disparity():
    pts = rng.normal(size=(500, 3)) * 0.5
    d = rng.normal(size=(500, 2)) * 20
    for cam in (
        look_at_camera([1.0, 0.5, 4.0], [0, 0, 0], yfov_deg=40, width=640, height=480),
        orthographic(look_at([0.5, 2.0, 5.0], [0, 0, 0], [0, 1, 0]), 320, 240, ymag=1.5),
    ):
        xy0, z0 = cam.project(pts)
        M = disparity_to_world(cam, pts, d)
        xy1, z1 = cam.project(pts + M)
        np.testing.assert_allclose(xy1 - xy0, d, atol=1e-9)
        np.testing.assert_allclose(z1, z0, atol=1e-12)  # parallel to the image plane


def _rig():
    n = 3
    sk = Skeleton(("a", "b", "c"), np.array([-1, 0, 1]), np.array([[0, 0, 0], [0, 1.0, 0], [0, 1.0, 0]]),
                  np.tile([0, 0, 0, 1.0], (n, 1)), np.ones((n, 3)), np.ones(n, bool), np.arange(n))  # fmt: skip
    rest = forward_kinematics(sk, Clip("r", 24, 0, sk.rest_rotation[None], sk.rest_translation[None],
                                       sk.rest_scale[None], np.zeros((1, 0))))[0]  # fmt: skip
    V = 200
    pos = rng.uniform([-0.3, 0, -0.3], [0.3, 2.2, 0.3], size=(V, 3))
    w = rng.dirichlet(np.ones(3), size=V)
    mesh = SkinnedMesh(pos, None, np.zeros((0, 3), np.int64), None, np.ones((V, 4)), np.tile(np.arange(3), (V, 1)),
                       w, np.arange(3), np.linalg.inv(rest), np.zeros((0, V, 3)), (), np.zeros(0),
                       np.zeros(0, np.int64), (Part("p", 0, 0, 0, 0, V, 0, 0, "", True),))  # fmt: skip
    T = 30
    q = rotvec_to_quat(rng.normal(scale=0.4, size=(T, n, 3)))
    s = 1 + 0.2 * rng.uniform(size=(T, n, 3))  # non-uniform scale: A_j is not a rotation
    clip = Clip("m", 24, 0, q, np.broadcast_to(sk.rest_translation, (T, n, 3)).copy(), s, np.zeros((T, 0)))
    return sk, mesh, clip


def test_bind_space_offset_reproduces_world_offset_at_te_and_follows_the_skin():
    sk, mesh, clip = _rig()
    G = forward_kinematics(sk, clip)
    te = 12
    M = rng.normal(size=(mesh.n_vertices, 3)) * 0.05
    d = bind_space_offsets(mesh, G[te], M)
    alpha = example_weights(clip.n_frames, [(te, 6, 8)])
    bind = mesh.positions[None] + alpha[:, 0, None, None] * d[None]  # v_hat + alpha(t) d, (T, V, 3)
    base = skin_vertices(mesh, G)
    # skin each frame's stylized bind mesh with a plain per-vertex formula written here
    Mb = G @ mesh.inverse_bind
    for t in (te, 9, 16, 2):
        S = np.einsum("vk,vkij->vij", mesh.bone_weight, Mb[t][mesh.bone_index])
        shown = np.einsum("vij,vj->vi", S[:, :3, :3], bind[t]) + S[:, :3, 3]
        if t == te:
            np.testing.assert_allclose(shown, base[t] + M, atol=1e-10)  # exactly the example's offset
        expect = base[t] + alpha[t, 0] * np.einsum("vij,vj->vi", S[:, :3, :3], d)  # M(t) = A_j(t) d_j
        np.testing.assert_allclose(shown, expect, atol=1e-10)
    np.testing.assert_allclose(bind[2], mesh.positions)  # outside the range nothing changes
