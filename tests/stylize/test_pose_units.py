"""The pose fit's parts one by one, against analytic cases and plain reference code written here: the prior
(:mod:`drawover.stylize.pose_prior`), the solver (:mod:`drawover.stylize.pose_solver`), the per-part flags
(:mod:`drawover.stylize.pose_parts`) and the depth flips and direction search (:mod:`drawover.stylize.pose_search`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from drawover.geometry.transforms import rotvec_to_matrix, rotvec_to_quat
from drawover.stylize.pose_parts import part_flags, point_parts
from drawover.stylize.pose_prior import displacement_blocks, joint_second_moments, mirror_pairs, range_prior
from drawover.stylize.pose_search import _rotation_between, depth_flips, direction_search, limb_geometry, turn_limb
from drawover.stylize.pose_solver import coarse_to_fine, levenberg_marquardt

# ---- prior ----------------------------------------------------------------------------------------


def test_second_moment_of_a_joint_turning_about_one_axis():
    """A joint turning about its local z by a_t: u_t = (0, 0, a_t - a_0), so S = diag(0, 0, mean (a_t - a_0)²)."""
    a = np.linspace(-0.6, 0.9, 31)
    q = np.zeros((31, 2, 4))
    q[:, 0] = rotvec_to_quat(np.stack([np.zeros(31), np.zeros(31), a], axis=1))
    q[:, 1] = rotvec_to_quat(np.stack([0.3 * a, np.zeros(31), np.zeros(31)], axis=1))
    f = 10
    S = joint_second_moments([q], q[f], np.array([0, 1]))
    expect0 = np.zeros((3, 3))
    expect0[2, 2] = np.mean((a - a[f]) ** 2)
    expect1 = np.zeros((3, 3))
    expect1[0, 0] = np.mean((0.3 * (a - a[f])) ** 2)
    np.testing.assert_allclose(S[0], expect0, atol=1e-12)
    np.testing.assert_allclose(S[1], expect1, atol=1e-12)


def test_mirror_pairs_by_name():
    names = ["Hips", "UpperArm.L", "UpperArm.R", "leg_joint_L_2", "leg_joint_R_2", "b_LeftUpperArm_09",
             "b_RightUpperArm_06", "Skeleton_arm_joint_L__4_", "Skeleton_arm_joint_R__4_", "Left", "Neck",
             "Lever"]  # fmt: skip
    js = np.arange(len(names))
    got = {tuple(sorted((names[a], names[b]))) for a, b in mirror_pairs(names, js)}
    assert got == {("UpperArm.L", "UpperArm.R"), ("leg_joint_L_2", "leg_joint_R_2"),
                   ("b_LeftUpperArm_09", "b_RightUpperArm_06"),
                   ("Skeleton_arm_joint_L__4_", "Skeleton_arm_joint_R__4_")}  # fmt: skip
    assert mirror_pairs(["Hips", "Spine", "Lever"], np.arange(3)) == []  # no side token, no pair


def test_range_prior_blocks():
    """A joint the clip never moves gets weight · ref² / floor² on every axis; its mirrored partner, which the clip
    turns about x by ±0.5 rad, shares that axis's range; the root block is root_weight · I."""
    names = ["arm_L", "arm_R"]
    a = 0.5 * np.sin(np.linspace(0, 2 * np.pi, 40, endpoint=False))
    q = np.zeros((40, 2, 4))
    q[:, 0] = rotvec_to_quat(np.zeros((40, 3)))
    q[:, 1] = rotvec_to_quat(np.stack([a, np.zeros(40), np.zeros(40)], axis=1))
    frame = q[0].copy()
    w, ref, floor = 2.0, 0.35, 0.25
    P = range_prior([q], frame, names, np.array([0, 1]), 2, w, 7.0, ref, floor)
    var_x = np.mean(a**2)
    expect = w * ref**2 / np.array([var_x + floor**2, floor**2, floor**2])
    np.testing.assert_allclose(np.diag(P)[:3], expect, rtol=1e-9)  # arm_L: raised to arm_R's x range
    np.testing.assert_allclose(np.diag(P)[3:6], expect, rtol=1e-9)
    np.testing.assert_allclose(P[6:, 6:], 7.0 * np.eye(2))
    # negative control: without the partner's name the unmoved joint keeps the full cost on x
    P2 = range_prior([q], frame, ["arm", "other"], np.array([0, 1]), 0, w, 1.0, ref, floor)
    assert P2[0, 0] == pytest.approx(w * ref**2 / floor**2)


def test_displacement_blocks_give_the_mean_squared_vertex_motion_of_a_small_turn():
    """Reference: turn the part's vertices by a tiny local rotation about the joint and measure the motion (all of
    it, and along each vertex's view ray) directly."""
    rng = np.random.default_rng(9)
    V = rng.normal(size=(200, 3))
    T = np.tile(np.eye(4), (3, 1, 1))
    T[1, :3, :3] = rotvec_to_matrix(np.array([[0.4, -0.2, 0.9]]))[0]
    T[1, :3, 3] = [0.3, 1.0, -0.5]
    T[2, :3, :3] = rotvec_to_matrix(np.array([[-1.0, 0.5, 0.1]]))[0] * 1.5  # a scaled frame: only its rotation counts
    T[2, :3, 3] = [-0.2, 0.1, 0.4]
    member = np.zeros((2, 200), bool)
    member[0, :120] = True
    member[1, 80:] = True
    eye = np.array([0.0, 0.5, 6.0])
    rays = (V - eye) / np.linalg.norm(V - eye, axis=1, keepdims=True)
    h = 1.7
    for f in (None, rays):
        B = displacement_blocks(T, np.array([1, 2]), V, member, h, f)
        for k, node in enumerate((1, 2)):
            u = rng.normal(size=3) * 1e-6
            R_local = rotvec_to_matrix(u[None])[0]
            A = T[node, :3, :3] / np.linalg.norm(T[node, :3, :3], axis=0)
            o = T[node, :3, 3]
            moved = o + (V[member[k]] - o) @ (A @ R_local @ A.T).T
            d = moved - V[member[k]]
            if f is not None:
                d = np.einsum("va,va->v", d, f[member[k]])[:, None]
            expect = np.sum(d**2) / (len(V) * h**2)
            assert u @ B[k] @ u == pytest.approx(expect, rel=1e-4)


# ---- solver ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Ev:
    x: np.ndarray
    cost: float


class _Quadratic:
    """``½ |A x - b|²`` as an objective of the solver's protocol (one level, no lines)."""

    def __init__(self, A, b):
        self.A, self.b = A, b

    def evaluate(self, x, ln, lv):
        r = self.A @ x - self.b
        return _Ev(x, 0.5 * float(r @ r))

    def normal(self, ev, lv):
        return self.A.T @ self.A, self.A.T @ (self.A @ ev.x - self.b)

    def level(self, s):
        return s

    def lines(self, x, s, spacing):
        return type("L", (), {"vertex": np.zeros(100)})()


def test_levenberg_marquardt_reaches_the_least_squares_solution_and_holds_fixed_parameters():
    rng = np.random.default_rng(3)
    A, b = rng.normal(size=(12, 4)), rng.normal(size=12)
    obj = _Quadratic(A, b)
    x0 = np.zeros(4)
    ev, _, _ = levenberg_marquardt(obj, obj.evaluate(x0, None, None), None, None, 1e-2, 30, lambda x: x, None)
    np.testing.assert_allclose(ev.x, np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-6)
    free = np.array([True, False, True, True])
    start = np.array([0.0, 0.7, 0.0, 0.0])
    ev, _, _ = levenberg_marquardt(obj, obj.evaluate(start, None, None), None, None, 1e-2, 30, lambda x: x, free)
    assert ev.x[1] == 0.7  # held
    sub = np.linalg.lstsq(A[:, free], b - 0.7 * A[:, 1], rcond=None)[0]
    np.testing.assert_allclose(ev.x[free], sub, atol=1e-6)


def test_coarse_to_fine_calls_the_given_solver_per_level():
    rng = np.random.default_rng(4)
    A, b = rng.normal(size=(8, 3)), rng.normal(size=8)
    seen = []

    def solver(objective, ev, ln, lv, mu, steps, clamp, free):
        seen.append(lv)
        return levenberg_marquardt(objective, ev, ln, lv, mu, steps, clamp, free)

    x, _, hist, _ = coarse_to_fine(_Quadratic(A, b), np.zeros(3), [(4, 2), (2, 1), (1, 1)], solver=solver)
    assert seen[0] == 4 and seen[-1] == 1 and set(seen) == {4, 2, 1}
    np.testing.assert_allclose(x, np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-6)


# ---- parts ----------------------------------------------------------------------------------------


@dataclass
class _Mesh:
    bone_index: np.ndarray
    bone_weight: np.ndarray
    bone_node: np.ndarray


def test_point_parts_against_a_plain_loop():
    rng = np.random.default_rng(5)
    V, B, K = 50, 6, 4
    mesh = _Mesh(rng.integers(0, B, size=(V, K)), rng.dirichlet(np.ones(K), size=V), np.arange(B)[::-1] + 10)
    vertex = rng.integers(0, V, size=(30, 3))
    bary = rng.dirichlet(np.ones(3), size=30)
    got = point_parts(mesh, vertex, bary)
    for n in range(30):  # reference: sum each bone's weight over the point's three vertices
        w = {}
        for c in range(3):
            for k in range(K):
                b = int(mesh.bone_index[vertex[n, c], k])
                w[b] = w.get(b, 0.0) + bary[n, c] * mesh.bone_weight[vertex[n, c], k]
        assert got[n] == mesh.bone_node[max(w, key=w.get)]


@dataclass
class _Lines:
    vertex: np.ndarray
    bary: np.ndarray
    xy: np.ndarray


@dataclass
class _Measure:
    lines: _Lines
    line_to_ink: np.ndarray


def _rect_case():
    """A 'figure' covering x 100-200, y 100-300 whose outline is its lines (part 0: left half, part 1: right half);
    ink on the outline, hatching inside, an arm drawn out of its side, a stray stroke far away."""
    H, W = 400, 400
    cov = np.zeros((H, W), bool)
    cov[100:300, 100:200] = True
    t = np.linspace(0, 1, 400)
    outline = np.concatenate([np.stack([100 + 100 * t, np.full_like(t, 100)], 1),
                              np.stack([100 + 100 * t, np.full_like(t, 299)], 1),
                              np.stack([np.full_like(t, 100), 100 + 200 * t], 1),
                              np.stack([np.full_like(t, 199), 100 + 200 * t], 1)])  # fmt: skip
    skel = np.zeros((H, W), bool)
    ij = np.floor(outline[:, ::-1]).astype(int)
    skel[ij[:, 0], ij[:, 1]] = True
    skel[150:160, 140] = True  # hatching inside
    skel[200, 201:280] = True  # an arm out of the right side (touching the figure)
    skel[205, 200:280] = True
    skel[30, 300:380] = True  # stray, far from everything
    part_of_point = (outline[:, 0] > 150).astype(np.int64)
    mesh = _Mesh(part_of_point[:, None], np.ones((len(outline), 1)), np.array([0, 1]))
    vertex = np.arange(len(outline))[:, None].repeat(3, 1)
    bary = np.tile([1.0, 0.0, 0.0], (len(outline), 1))
    m = _Measure(_Lines(vertex, bary, outline + 0.5), np.zeros(len(outline)))
    return ["left", "right"], mesh, m, skel, cov


def test_part_flags_find_the_drawn_arm_and_the_stray_stroke_but_not_the_hatching():
    names, mesh, m, skel, cov = _rect_case()
    flags = part_flags(names, mesh, m, skel, cov, None, explain_px=10.0, min_stroke_px=32.0, attach_px=24.0)
    kinds = sorted((f.kind, f.part) for f in flags)
    assert kinds == [("stray", "right"), ("unexplained", "right")], kinds
    arm = next(f for f in flags if f.kind == "unexplained")
    x0, y0, x1, y1 = arm.region_px
    assert x0 >= 200 and x1 <= 281 and 199 <= y0 and y1 <= 207  # the arm's place, outside the figure
    # negative control: the same drawing without the arm and the stray stroke raises nothing
    skel2 = skel.copy()
    skel2[200, 201:280] = skel2[205, 200:280] = skel2[30, 300:380] = False
    assert part_flags(names, mesh, m, skel2, cov, None, explain_px=10.0, min_stroke_px=32.0) == []


def test_part_flags_an_unsupported_part():
    names, mesh, m, skel, cov = _rect_case()
    far = m.lines.xy[:, 0] > 150
    d = np.where(far, 15.0, 0.5)  # the right half's lines lie 15 px from any ink
    m2 = _Measure(m.lines, d)
    moved = np.array([0.0, 40.0])
    flags = part_flags(names, mesh, m2, skel, cov, moved, explain_px=10.0, min_stroke_px=1e9)
    assert [(f.kind, f.part) for f in flags] == [("unsupported", "right")]
    assert part_flags(names, mesh, m2, skel, cov, np.array([0.0, 2.0]), explain_px=10.0, min_stroke_px=1e9) == []


# ---- search ---------------------------------------------------------------------------------------


def test_rotation_between():
    rng = np.random.default_rng(6)
    a = rng.normal(size=(20, 3))
    b = rng.normal(size=(20, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    b[0] = -a[0]  # antiparallel
    R = _rotation_between(a, b)
    np.testing.assert_allclose(np.einsum("nab,nb->na", R, a), b, atol=1e-9)
    np.testing.assert_allclose(np.einsum("nab,ncb->nac", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)


@pytest.fixture(scope="module")
def cesium(assets):
    from drawover.io.load import load_character
    from drawover.stylize.pose_model import PoseModel
    from drawover.view.sequence import clip_camera

    c = load_character(assets / "CesiumMan/CesiumMan.glb")
    clip = c.clip(0, 24)
    cam = clip_camera(c, clip, "auto", 640, 480)
    model = PoseModel(c, clip, 20, cam, c.skeleton.joint_indices, root=True)
    mesh = c.mesh
    vnode = mesh.bone_node[mesh.bone_index[np.arange(mesh.n_vertices), np.argmax(mesh.bone_weight, axis=1)]]
    return c, clip, cam, model, vnode


def test_turn_limb_turns_the_joint_and_its_subtree_rigidly_about_its_origin(cesium):
    c, clip, cam, model, vnode = cesium
    k = int(np.flatnonzero(model.js == c.skeleton.index("Skeleton_arm_joint_L__4_"))[0])
    x = np.zeros(model.n_params)
    G = model.pose(x)
    Rw = rotvec_to_matrix(np.array([[0.3, -1.1, 0.4]]))[0]
    x2 = turn_limb(model, x, G, k, Rw)
    G2 = model.pose(x2)
    j = int(model.js[k])
    o = G[j, :3, 3]
    np.testing.assert_allclose(G2[j, :3, 3], o, atol=1e-9)
    below = np.flatnonzero(model.desc[k])
    for n in below:  # every node below moves as the world rotation about the joint says
        # to 1e-5: the file's frames are orthonormal to about 1e-6, and turn_limb takes the parent's as a rotation
        np.testing.assert_allclose(G2[n, :3, 3], o + Rw @ (G[n, :3, 3] - o), atol=1e-5)
        np.testing.assert_allclose(G2[n, :3, :3], Rw @ G[n, :3, :3], atol=1e-5)
    other = np.setdiff1d(np.arange(len(G)), below)
    np.testing.assert_allclose(G2[other], G[other], atol=1e-9)


def test_depth_flip_keeps_the_limbs_centroid_on_the_same_pixel_and_mirrors_its_depth(cesium):
    """For an orthographic camera the reflected limb direction projects where the original does and its depth
    component changes sign (to within what skinning blends: vertices partly on the torso do not turn rigidly)."""
    import dataclasses

    from drawover.stylize.pose_model import PoseModel

    c, clip, cam, _, vnode = cesium
    ortho = dataclasses.replace(cam, orthographic=True, fx=400.0, fy=400.0)
    name = "Skeleton_arm_joint_L__4_"
    model = PoseModel(c, clip, 20, ortho, [c.skeleton.index(name)], root=False)
    x = np.array([1.0, 0.0, 0.0])  # swing the arm toward or away from the camera
    flips = depth_flips(model, x, vnode, min_lean_deg=10.0)
    assert flips, "the arm swung 57° should lean along the view ray"
    k, xf = flips[0]
    _, _, _, o, cen = limb_geometry(model, x, vnode)
    _, _, _, o2, cen2 = limb_geometry(model, xf, vnode)
    fwd = ortho.forward
    d, d2 = cen[k] - o[k], cen2[k] - o2[k]
    np.testing.assert_allclose(ortho.project(cen2[k : k + 1])[0], ortho.project(cen[k : k + 1])[0], atol=1.5)
    assert d2 @ fwd == pytest.approx(-(d @ fwd), rel=0.05)
    assert abs(d @ fwd) > 0.1 * np.linalg.norm(d)


def test_direction_search_finds_a_limb_swung_far_from_the_fit(cesium):
    """The 'drawing' is the projected arm of CesiumMan raised 100° (its vertices as the stroke, their distance as
    the ink): from the unedited pose the search's best limb is that arm, pointing within 25° of the truth."""
    from scipy.ndimage import distance_transform_edt

    c, clip, cam, model, vnode = cesium
    name = "Skeleton_arm_joint_L__4_"
    k = int(np.flatnonzero(model.js == c.skeleton.index(name))[0])
    xt = np.zeros(model.n_params)
    xt[3 * k : 3 * k + 3] = np.radians([0.0, 0.0, 100.0])
    _, Vt, member, o, cen_t = limb_geometry(model, xt, vnode)
    xy, _ = cam.project(Vt[member[k]])
    ink = np.zeros((cam.height, cam.width), bool)
    ij = np.clip(np.floor(xy[:, ::-1]).astype(int), 0, [cam.height - 1, cam.width - 1])
    ink[ij[:, 0], ij[:, 1]] = True
    res = direction_search(model, np.zeros(model.n_params), vnode, distance_transform_edt(~ink), xy)
    best_k, xs, _ = res[0]
    assert best_k == k or model.desc[k, model.js[best_k]], c.skeleton.names[model.js[best_k]]
    _, _, _, o_s, cen_s = limb_geometry(model, xs, vnode)
    dt, ds = cen_t[k] - o[k], cen_s[k] - o_s[k]
    angle = np.degrees(np.arccos(np.clip(dt @ ds / np.linalg.norm(dt) / np.linalg.norm(ds), -1, 1)))
    assert angle <= 25.0, angle
