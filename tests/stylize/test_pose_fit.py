"""Automatic pose fit (:mod:`drawover.stylize.pose_fit`) on drawings with a known answer.

Each case is a ground-truth case of :func:`drawover.demo.ground_truth.make_case` with a known pose offset on up
to six joints (20–35° each) and no image-plane change, drawn by :func:`~drawover.demo.ground_truth.case_drawing`
(1–6 px strokes, ±1.5 px wobble, gaps, hatching inside the body), written as a PNG and read back with
:func:`~drawover.io.drawing.load_drawing`. The fit starts from the unedited clip, knows nothing of the truth and
fits every skin joint. Measured: the mean symmetric chamfer (:mod:`drawover.stylize.chamfer`) between the
visible lines of the fitted pose and the drawing's true stroke centrelines must fall by at least 70 % from the
unedited pose's. Images are 320×240 to keep the tests fast.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drawover.demo.creature import build_creature
from drawover.demo.dance import dance_animation
from drawover.demo.ground_truth import case_drawing, corrective_anchors, make_case
from drawover.errors import SolverError
from drawover.geometry.mesh import weld_by_position
from drawover.io.drawing import load_drawing
from drawover.io.images import write_png
from drawover.io.load import load_character
from drawover.rig.skinning import pose_clip
from drawover.shot import Example, Shot
from drawover.stylize.chamfer import chamfer, segment_points, visible_line_segments
from drawover.stylize.example_pose import edited_clip
from drawover.stylize.motion_edit import MotionEdit, apply_motion_edits
from drawover.stylize.pose_fit import PoseModel, fit_pose
from drawover.view.sequence import clip_camera

W, H = 320, 240
REDUCTION = 0.70


def _deg(x, y, z):
    return tuple(float(np.radians(a)) for a in (x, y, z))


def _creature(assets):
    c = build_creature()
    c = dataclasses.replace(c, animations=(dance_animation(c.skeleton),))
    joints = {"hips": _deg(-10, -25, 12), "neck": _deg(12, 8, -25), "upper_arm_L": _deg(-30, -8, 0),
              "forearm_L": _deg(0, 18, -26), "thigh_R": _deg(20, 0, 22), "antenna2_R": _deg(-12, 14, 8)}  # fmt: skip
    return c, joints, 30


def _asset(rel, joints):
    def make(assets):
        return load_character(assets / rel), joints, None

    return make


CASES = {
    "creature": _creature,
    "CesiumMan": _asset(
        "CesiumMan/CesiumMan.glb",
        {
            "Skeleton_torso_joint_2": _deg(0, 20, 12),
            "Skeleton_arm_joint_L__4_": _deg(0, 20, 25),
            "Skeleton_arm_joint_R__2_": _deg(-25, 0, 15),
            "leg_joint_L_2": _deg(28, 0, 10),
            "leg_joint_R_2": _deg(-20, 10, 0),
            "Skeleton_neck_joint_2": _deg(10, 20, 0),
        },
    ),  # fmt: skip
    "Fox": _asset(
        "Fox/Fox.glb",
        {
            "b_Neck_04": _deg(0, 20, 18),
            "b_Tail02_013": _deg(0, 25, 20),
            "b_LeftUpperArm_09": _deg(25, 0, -15),
            "b_RightLeg01_019": _deg(-20, 15, 0),
            "b_Spine02_03": _deg(0, 12, 10),
        },
    ),  # fmt: skip
    "Knight": _asset(
        "Quaternius_Knight/KnightCharacter.glb",
        {
            "UpperArm.L": _deg(20, 0, 25),
            "LowerArm.R": _deg(0, 30, -10),
            "UpperLeg.L": _deg(-25, 0, 10),
            "Neck": _deg(15, 15, 0),
            "Abdomen": _deg(0, 20, 10),
            "LowerLeg.R": _deg(30, 0, 0),
        },
    ),  # fmt: skip
    "PlatformerCharacter": _asset(
        "Quaternius_PlatformerCharacter/Character.glb",
        {
            "UpperArm.L": _deg(0, 20, 28),
            "UpperArm.R": _deg(-25, 0, -20),
            "Head": _deg(15, 25, 0),
            "Ear1.L": _deg(0, 0, 30),
            "UpperLeg.R": _deg(28, 0, 12),
            "Torso": _deg(0, 18, 12),
        },
    ),  # fmt: skip
}


@dataclasses.dataclass
class Case:
    name: str
    character: object
    clip: object
    camera: object
    te: int
    joints: dict
    truth: object
    drawing: object
    synthetic: object
    folder: object


def _chamfer(case: Case, clip) -> float:
    c = case.character
    V = pose_clip(c, clip, [case.te])[0]
    seg = visible_line_segments(case.camera, V, c.mesh.faces, weld=weld_by_position(c.mesh.positions))
    return chamfer(segment_points(seg), case.synthetic.line_points()).symmetric


def _build(name: str, request, tmp_path_factory) -> Case:
    assets = None if name == "creature" else request.getfixturevalue("assets")
    c, joints, te = CASES[name](assets)
    for n in joints:
        assert n in c.skeleton.names, f"{name}: no joint {n}; joints are {c.skeleton.names}"
    clip = c.clip(0, 24)
    te = clip.n_frames // 2 if te is None else te
    cam = clip_camera(c, clip, "auto", W, H)
    truth = make_case(c, clip, cam, te, 0, 0, joints, field=lambda p: np.zeros_like(p))
    syn = case_drawing(c, truth, seed=5)
    folder = tmp_path_factory.mktemp(f"posefit_{name}")
    files = syn.write(folder, "truth")
    return Case(name, c, clip, cam, te, joints, truth, load_drawing(files["png"], (W, H)), syn, folder)


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request, tmp_path_factory) -> Case:
    return _build(request.param, request, tmp_path_factory)


@pytest.fixture(scope="module", params=["creature", "CesiumMan"])
def mirror_case(request, tmp_path_factory) -> Case:
    """Two characters are enough for the mirrored-drawing check."""
    return _build(request.param, request, tmp_path_factory)


@pytest.fixture(scope="module")
def creature(request, tmp_path_factory) -> Case:
    return _build("creature", request, tmp_path_factory)


@pytest.fixture(scope="module")
def fits(case):
    return fit_pose(case.character, case.clip, case.te, case.camera, case.drawing)


def test_fit_recovers_the_drawn_pose(case, fits):
    fit = fits
    assert fit.converged, f"{case.name}: {fit.message}"
    before = _chamfer(case, case.clip)
    after = _chamfer(case, apply_motion_edits(case.clip, [MotionEdit(case.te, 0, 0, fit.offset)]))
    truth = _chamfer(case, case.truth.edited)
    print(f"{case.name}: chamfer unedited {before:.2f} px, fitted {after:.2f} px, true pose {truth:.2f} px; "
          f"{fit.message}; {fit.seconds:.2f} s")  # fmt: skip
    assert after <= (1.0 - REDUCTION) * before, f"{case.name}: chamfer {before:.2f} -> {after:.2f} px"
    assert fit.residual_px_after < fit.residual_px_before
    angles = np.degrees([np.linalg.norm(v) for v in fit.joints.values()])
    assert angles.max() <= 60.0 + 1e-6


# CesiumMan with the right arm swung out and both legs bent (the benchmark sweep's "CesiumMan, seed 0"): from the
# unedited pose the fit at 640x480 leaves the arm across the body, a basin it cannot see out of
ARM_OUT = {
    "leg_joint_R_2": (0.225, 0.226, 0.239),
    "leg_joint_L_2": (0.483, -0.132, 0.010),
    "leg_joint_L_1": (-0.417, 0.102, -0.215),
    "Skeleton_arm_joint_R": (0.129, -0.526, -0.270),
    "Skeleton_arm_joint_R__2_": (-0.077, -0.229, 0.503),
    "Skeleton_arm_joint_L__4_": (0.369, -0.087, 0.058),
}


@pytest.fixture(scope="module")
def arm_out(assets, tmp_path_factory) -> Case:
    """:data:`ARM_OUT` drawn at 640x480."""
    w, h = 640, 480
    c = load_character(assets / "CesiumMan/CesiumMan.glb")
    clip = c.clip(0, 24)
    te = clip.n_frames // 2
    cam = clip_camera(c, clip, "auto", w, h)
    truth = make_case(c, clip, cam, te, 0, 0, ARM_OUT, field=lambda p: np.zeros_like(p))
    syn = case_drawing(c, truth, seed=5)
    folder = tmp_path_factory.mktemp("arm_out")
    drawing = load_drawing(syn.write(folder, "truth")["png"], (w, h))
    return Case("CesiumMan arm out", c, clip, cam, te, ARM_OUT, truth, drawing, syn, folder)


def test_mirrored_drawing_of_a_hard_pose_is_refused(arm_out):
    """The mirror check fits the mirrored drawing from the unedited pose, not from the fit to the drawing as given
    (which held it in the drawn pose's basin: this mirrored drawing was accepted), and compares at full size."""
    case = arm_out
    path = case.folder / "mirrored.png"
    write_png(path, case.synthetic.rgb[:, ::-1].copy())
    fit = fit_pose(case.character, case.clip, case.te, case.camera, load_drawing(path, (640, 480)))
    assert not fit.converged, f"a mirrored drawing was fitted: {fit.message}"
    assert "mirrored" in fit.message and "px" in fit.message


def test_one_anchor_on_the_part_the_fit_missed_brings_it_back(arm_out):
    """What the issue means by "anchors only correct what the automatic step got wrong": one anchor, clicked on
    the drawing where the fitted pose is furthest off (:func:`~drawover.demo.ground_truth.corrective_anchors`),
    and the fit from the unedited pose again reaches the 70 % reduction, the anchor within 3 px of its click."""
    case = arm_out
    c, clip, te, cam, truth, syn, drawing = case.character, case.clip, case.te, case.camera, case.truth, \
        case.synthetic, case.drawing  # fmt: skip

    def fitted(fit):
        return apply_motion_edits(clip, [MotionEdit(te, 0, 0, fit.offset)])

    before = _chamfer(case, clip)
    alone = fit_pose(c, clip, te, cam, drawing)
    assert alone.converged, alone.message  # the drawing as given is not taken for a mirrored one
    anchors = corrective_anchors(c, truth, syn, pose_clip(c, fitted(alone), [te])[0], 1)
    assert len(anchors) == 1
    fit = fit_pose(c, clip, te, cam, drawing, anchors=anchors)
    assert fit.converged, fit.message
    after = _chamfer(case, fitted(fit))
    print(f"chamfer unedited {before:.2f} px, fitted alone {_chamfer(case, fitted(alone)):.2f} px, with the anchor "
          f"{after:.2f} px, true pose {_chamfer(case, truth.edited):.2f} px")  # fmt: skip
    assert after <= (1.0 - REDUCTION) * before
    xy = cam.project(pose_clip(c, fitted(fit), [te])[0][[anchors[0].vertex]])[0][0]
    assert np.linalg.norm(xy - np.asarray(anchors[0].xy)) <= 3.0


def test_mirrored_drawing_is_refused(mirror_case):
    case = mirror_case
    rgb = case.synthetic.rgb[:, ::-1].copy()
    path = case.folder / "mirrored.png"
    write_png(path, rgb)
    fit = fit_pose(case.character, case.clip, case.te, case.camera, load_drawing(path, (W, H)))
    assert not fit.converged, f"{case.name}: a mirrored drawing was fitted: {fit.message}"
    assert "could not fit" in fit.message and "px" in fit.message
    assert fit.offset.is_zero()


def test_empty_drawing_is_refused(creature, tmp_path):
    case = creature
    path = tmp_path / "white.png"
    write_png(path, np.full((H, W, 3), 255, np.uint8))
    d = load_drawing(path, (W, H), allow_empty=True)
    fit = fit_pose(case.character, case.clip, case.te, case.camera, d)
    assert not fit.converged and "could not fit" in fit.message and "no ink" in fit.message


def test_drawing_of_something_else_is_refused(creature, assets):
    case = creature
    fox = load_character(assets / "Fox/Fox.glb")
    fclip = fox.clip(0, 24)
    other = make_case(fox, fclip, case.camera, fclip.n_frames // 2, 0, 0, {}, field=lambda p: np.zeros_like(p))
    files = case_drawing(fox, other, seed=2).write(case.folder / "fox", "fox")
    fit = fit_pose(case.character, case.clip, case.te, case.camera, load_drawing(files["png"], (W, H)))
    assert not fit.converged, f"a drawing of the Fox fitted the creature: {fit.message}"
    assert "could not fit" in fit.message and "residual" in fit.message


def test_edited_clip_fits_auto_pose_and_raises_when_it_cannot(creature, tmp_path):
    case = creature
    ex = case.truth.shot.examples[0]
    auto = Example(frame=ex.frame, drawing=case.folder / "truth.png", before=4, after=4, pose="auto")
    shot = Shot(**{**case.truth.shot.__dict__, "examples": (auto,), "camera": case.truth.shot.camera})
    edited = edited_clip(shot, case.character, case.clip)
    after = _chamfer(case, edited)
    assert after <= (1.0 - REDUCTION) * _chamfer(case, case.clip)
    path = tmp_path / "white.png"
    write_png(path, np.full((H, W, 3), 255, np.uint8))
    bad = dataclasses.replace(auto, drawing=path)
    with pytest.raises(SolverError, match="could not fit"):
        edited_clip(Shot(**{**shot.__dict__, "examples": (bad,)}), case.character, case.clip)


def test_analytic_jacobian_matches_finite_differences(assets):
    """The solver's normal equations for pixel residuals (FK + skinning + projection, summed sparsely) against
    ``JᵀWJ`` and ``JᵀWr`` of central differences of the projected pixels, on CesiumMan's joints."""
    c = load_character(assets / "CesiumMan/CesiumMan.glb")
    clip = c.clip(0, 24)
    cam = clip_camera(c, clip, "auto", W, H)
    sk = c.skeleton
    js = [sk.index(n) for n in ("Skeleton_torso_joint_1", "Skeleton_arm_joint_L__4_", "leg_joint_R_2")]
    model = PoseModel(c, clip, 10, cam, js, root=True)
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(scale=0.4, size=3 * len(js)), rng.normal(scale=0.05, size=3)])
    vid = rng.choice(c.mesh.n_vertices, size=(40, 3))
    bary = rng.dirichlet(np.ones(3), size=40)

    def project(xv):  # the full map through the motion edit, FK and skinning the pipeline uses
        V = pose_clip(c, apply_motion_edits(clip, [MotionEdit(10, 0, 0, model.offset(xv))]), [10])[0]
        return cam.project(np.einsum("nk,nkc->nc", bary, V[vid]))[0]

    G = model.pose(x)
    xy, _, Dp = model.project_jacobian(model.points(G, vid, bary))
    np.testing.assert_allclose(xy, project(x), atol=1e-9)
    h = 1e-6
    fd = np.stack([(project(x + h * e) - project(x - h * e)) / (2 * h) for e in np.eye(len(x))], axis=-1)
    J = fd.reshape(-1, len(x))  # rows: x then y pixel of each point
    w, r = rng.random(len(J)), rng.normal(size=len(J))
    Hm, b = model.normal_equations(x, G, np.repeat(vid, 2, axis=0), np.repeat(bary, 2, axis=0), Dp.reshape(-1, 3), w, r)
    np.testing.assert_allclose(Hm, (J * w[:, None]).T @ J, atol=1e-5 * np.abs(Hm).max())
    np.testing.assert_allclose(b, J.T @ (w * r), atol=1e-5 * np.abs(b).max())


def test_sparse_normal_equations_match_finite_differences(assets):
    """``PoseModel.normal_equations`` (the numba sums the solver uses) against ``JᵀWJ`` and ``JᵀWr`` built from
    central differences of world points through the motion edit, FK and skinning, on the Fox's joints."""
    c = load_character(assets / "Fox/Fox.glb")
    clip = c.clip(0, 24)
    cam = clip_camera(c, clip, "auto", W, H)
    js = c.skeleton.joint_indices
    model = PoseModel(c, clip, 5, cam, js, root=True)
    rng = np.random.default_rng(1)
    x = rng.normal(scale=0.3, size=model.n_params)
    N = 60
    vid = rng.choice(c.mesh.n_vertices, size=(N, 3))
    bary = rng.dirichlet(np.ones(3), size=N)
    g = rng.normal(size=(N, 3))
    w = rng.random(N)
    r = rng.normal(size=N)

    def world(xv):
        V = pose_clip(c, apply_motion_edits(clip, [MotionEdit(5, 0, 0, model.offset(xv))]), [5])[0]
        return np.einsum("nk,nkc->nc", bary, V[vid])

    # the compiled skinning of mesh points the solver's cost uses, against the pipeline's own
    np.testing.assert_allclose(model.points(model.pose(x), vid, bary), world(x), atol=1e-9)
    h = 1e-6
    dp = np.stack([(world(x + h * e) - world(x - h * e)) / (2 * h) for e in np.eye(len(x))], axis=-1)  # (N, 3, n)
    J = np.einsum("nc,nca->na", g, dp)
    Hm, b = model.normal_equations(x, model.pose(x), vid, bary, g, w, r)
    np.testing.assert_allclose(Hm, (J * w[:, None]).T @ J, atol=1e-5 * np.abs(Hm).max())
    np.testing.assert_allclose(b, J.T @ (w * r), atol=1e-5 * np.abs(b).max())
