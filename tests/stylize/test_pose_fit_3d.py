"""The pose fit judged in 3D and part by part (issue 12), on CesiumMan at 640×480, from drawings of a known pose.

- *Depth*: an arm raised sideways and pointing 40° away from the camera (the captured arm at that frame points away
  too) has a mirror pose, the arm pointing toward the camera, whose outline is nearly the same. The fit must pick
  the one nearer the capture and offer the other as an alternative with a higher prior cost.
- *A limb drawn where no line reaches*: an arm raised high over the shoulder (140°). Whatever the fit finds, it must
  not call itself fitted while the drawn arm is unexplained: either its lines come within 30 % of the unedited
  pose's distance from the drawing, or the fit is refused or "partly fitted" and names the arm's region.
- *The root stays in the image plane*: a character drawn shifted in the picture is fitted by a root offset with no
  component along the view axis.

The truth is built with :func:`~drawover.demo.ground_truth.make_case` and drawn by
:func:`~drawover.demo.ground_truth.case_drawing`; the measures are plain geometry written here.
"""

from __future__ import annotations

import numpy as np
import pytest

from drawover.demo.ground_truth import case_drawing, make_case
from drawover.geometry.mesh import weld_by_position
from drawover.geometry.transforms import rotvec_to_matrix
from drawover.io.drawing import load_drawing
from drawover.io.load import load_character
from drawover.rig.skinning import pose_clip
from drawover.stylize.chamfer import chamfer, segment_points, visible_line_segments
from drawover.stylize.motion_edit import MotionEdit, apply_motion_edits
from drawover.stylize.pose_fit import fit_pose
from drawover.stylize.pose_model import PoseModel
from drawover.stylize.pose_search import limb_geometry, turn_limb
from drawover.view.sequence import clip_camera

W, H = 640, 480
ARM = "Skeleton_arm_joint_L__4_"


@pytest.fixture(scope="module")
def cesium(assets):
    c = load_character(assets / "CesiumMan/CesiumMan.glb")
    clip = c.clip(0, 24)
    cam = clip_camera(c, clip, "auto", W, H)
    mesh = c.mesh
    vnode = mesh.bone_node[mesh.bone_index[np.arange(mesh.n_vertices), np.argmax(mesh.bone_weight, axis=1)]]
    return c, clip, cam, vnode


def _lean_deg(model, joints: dict, name: str, vnode, cam) -> float:
    """Angle (degrees) of the limb below ``name`` out of the image plane: positive pointing away from the camera."""
    x = np.zeros(model.n_params)
    for n, v in joints.items():
        i = int(np.flatnonzero(model.js == model.skeleton.index(n))[0])
        x[3 * i : 3 * i + 3] = v
    k = int(np.flatnonzero(model.js == model.skeleton.index(name))[0])
    _, _, _, o, cen = limb_geometry(model, x, vnode)
    d = (cen[k] - o[k]) / np.linalg.norm(cen[k] - o[k])
    ray = (o[k] - cam.eye) / np.linalg.norm(o[k] - cam.eye)
    return float(np.degrees(np.arcsin(d @ ray)))


def _drawing(c, clip, cam, te, joints, folder, seed, root_offset=None):
    truth = make_case(c, clip, cam, te, 0, 0, joints, field=lambda p: np.zeros_like(p))
    syn = case_drawing(c, truth, seed=seed)
    return truth, syn, load_drawing(syn.write(folder, "truth")["png"], (W, H))


# (character, clip, arm, frame where the captured arm leans far along the view ray (None: found)). The alternatives'
# tolerance was set on CesiumMan's case; the others were made after the code (PlatformerCharacter's and the Knight's
# arms; before each flip was also refined without the least-3D-change prior, the mirror came back to the fit's side
# under that prior and was not offered on any of them).
DEPTH_CASES = {
    "CesiumMan": ("CesiumMan/CesiumMan.glb", 0, ARM, 21),
    "PlatformerCharacter": ("Quaternius_PlatformerCharacter/Character.glb", "CharacterArmature|Walk", "UpperArm.L",
                            None),
    "Knight L": ("Quaternius_Knight/KnightCharacter.glb", "HumanArmature|Walking", "UpperArm.L", None),
    "Knight R": ("Quaternius_Knight/KnightCharacter.glb", "HumanArmature|Walking", "UpperArm.R", None),
}


@pytest.mark.parametrize("name", sorted(DEPTH_CASES))
def test_the_depth_mirrored_arm_is_an_alternative_and_the_one_nearer_the_capture_wins(name, assets, tmp_path):
    """The arm raised sideways about the view ray keeps the capture's lean; the fit leans the same way, the mirror
    reading is offered and costs more."""
    rel, clip_id, arm, te = DEPTH_CASES[name]
    c = load_character(assets / rel)
    clip = c.clip(clip_id, 24)
    cam = clip_camera(c, clip, "auto", W, H)
    mesh = c.mesh
    vnode = mesh.bone_node[mesh.bone_index[np.arange(mesh.n_vertices), np.argmax(mesh.bone_weight, axis=1)]]
    j = c.skeleton.index(arm)
    if te is None:  # the frame where the captured arm leans farthest along the view ray
        leans = [_lean_deg(PoseModel(c, clip, f, cam, c.skeleton.joint_indices, root=False), {}, arm, vnode, cam)
                 for f in range(clip.n_frames)]  # fmt: skip
        te = int(np.argmax(np.abs(leans)))
    one = PoseModel(c, clip, te, cam, [j], root=False)
    G, _, _, o, cen = limb_geometry(one, np.zeros(3), vnode)
    ray = (o[0] - cam.eye) / np.linalg.norm(o[0] - cam.eye)
    # raise the arm sideways by turning it 60° about the view ray through the shoulder: its lean is kept
    x_true = turn_limb(one, np.zeros(3), G, 0, rotvec_to_matrix((np.radians(-60.0) * ray)[None])[0])
    _, _, drawing = _drawing(c, clip, cam, te, {arm: tuple(x_true)}, tmp_path, seed=11)
    full = PoseModel(c, clip, te, cam, c.skeleton.joint_indices, root=False)
    lean_capture = _lean_deg(full, {}, arm, vnode, cam)
    lean_true = _lean_deg(full, {arm: x_true}, arm, vnode, cam)
    assert abs(lean_capture) > 25 and abs(lean_true - lean_capture) < 2  # the case (25°: a flip's least lean)
    fit = fit_pose(c, clip, te, cam, drawing)
    assert fit.converged and not fit.partial, fit.message
    lean_fit = _lean_deg(full, fit.joints, arm, vnode, cam)
    print(f"lean: capture {lean_capture:.1f}°, truth {lean_true:.1f}°, fit {lean_fit:.1f}°, alternatives "
          + ", ".join(f"{a.flipped} {_lean_deg(full, a.joints, arm, vnode, cam):.1f}° ({a.residual_px:.2f} px, "
                      f"prior {a.prior_cost:.2f})" for a in fit.alternatives) + f"; {fit.message}")  # fmt: skip
    assert abs(lean_fit - lean_true) <= 10.0
    # the mirror reading: the arm leaning the other way in depth by more than 20° (whichever joint was flipped for
    # it: the arm's own, or the shoulder that carries it)
    flipped = [a for a in fit.alternatives
               if (_lean_deg(full, a.joints, arm, vnode, cam) - lean_fit) * np.sign(lean_capture) < -20.0]
    assert flipped, "the arm flipped in depth is not among the alternatives"
    assert flipped[0].prior_cost > fit.prior_cost
    assert "depth alternative" in fit.message


def _line_chamfer(c, cam, clip, te, syn) -> float:
    V = pose_clip(c, clip, [te])[0]
    seg = visible_line_segments(cam, V, c.mesh.faces, weld=weld_by_position(c.mesh.positions))
    return chamfer(segment_points(seg), syn.line_points()).symmetric


def test_an_arm_raised_high_is_found_or_the_fit_says_which_stroke_it_left(cesium, tmp_path):
    c, clip, cam, vnode = cesium
    te = clip.n_frames // 2
    truth, syn, drawing = _drawing(c, clip, cam, te, {ARM: tuple(np.radians([-140.0, 0.0, 0.0]))}, tmp_path, seed=3)
    fit = fit_pose(c, clip, te, cam, drawing)
    before = _line_chamfer(c, cam, clip, te, syn)
    after = _line_chamfer(c, cam, apply_motion_edits(clip, [MotionEdit(te, 0, 0, fit.attempted or fit.offset)]),
                          te, syn)  # fmt: skip
    print(f"chamfer unedited {before:.2f} px, fitted {after:.2f} px; {fit.message}")
    found = after <= 0.3 * before
    if fit.converged and not fit.partial:
        assert found, f"reported as fitted with the lines {after:.2f} px from the drawing ({before:.2f} unedited)"
        assert fit.message.startswith("fitted")
    else:
        assert not fit.message.startswith("fitted"), fit.message
        if fit.converged:  # partly fitted: a flag's region lies on the raised arm as drawn
            arm = PoseModel(c, clip, te, cam, [c.skeleton.index(ARM)], root=False).desc[0][vnode]
            xy = cam.project(pose_clip(c, truth.edited, [te])[0][arm])[0]
            lo, hi = xy.min(0), xy.max(0)
            on_arm = [f for f in fit.flags if f.kind != "stray" and f.region_px[0] <= hi[0] and f.region_px[2] >= lo[0]
                      and f.region_px[1] <= hi[1] and f.region_px[3] >= lo[1]]  # fmt: skip
            assert on_arm, f"no flag on the raised arm (x {lo[0]:.0f}-{hi[0]:.0f}, y {lo[1]:.0f}-{hi[1]:.0f})"
            assert "not explained" in fit.message


def test_the_root_moves_in_the_image_plane(cesium, tmp_path):
    """A drawing of the unedited pose moved 12 px right and 8 px up in the picture (the truth: a root offset along
    the camera's right and up axes at the character's depth) is fitted by a root offset with no component along the
    view axis, within 25 % of the true one."""
    c, clip, cam, _ = cesium
    te = clip.n_frames // 2
    V = pose_clip(c, clip, [te])[0]
    depth = float(np.median(cam.project(V)[1]))
    T = cam.T_world_camera
    shift = (12.0 * T[:3, 0] + 8.0 * T[:3, 1]) * depth / cam.fx  # world offset moving the picture by (12, -8) px
    from drawover.demo.ground_truth import bulge_field

    field = bulge_field(np.zeros(2), 1e9, 0.0)  # nothing but the root move
    moved = apply_motion_edits(clip, [MotionEdit(te, 0, 0, _root_offset(c, clip, te, shift))])
    truth = make_case(c, moved, cam, te, 0, 0, {}, field=field)
    syn = case_drawing(c, truth, seed=4)
    drawing = load_drawing(syn.write(tmp_path, "truth")["png"], (W, H))
    fit = fit_pose(c, clip, te, cam, drawing)
    assert fit.converged, fit.message
    r = fit.root_offset
    print(f"true root offset {shift}, fitted {r}; {fit.message}")
    assert abs(r @ cam.forward) <= 1e-9 * max(1.0, np.linalg.norm(r))
    assert np.linalg.norm(r - shift) <= 0.25 * np.linalg.norm(shift)


def _root_offset(c, clip, te, world):
    from drawover.stylize.motion_edit import pose_offset

    return pose_offset(c.skeleton, clip, te, {}, tuple(world), "test")
