"""The yardstick of issue 12 measures what it says: a witness camera at the angle asked, 3D errors over the eased
range, and the unedited motion beside them.

Each metric is checked against a truth found without it: the view directions' turn computed analytically, the
vertex error of a rigid shift, a root-only case whose truth differs from the unedited motion by exactly ``alpha(t)``
times the root offset, and the negative control that motivated the issue (a pose moved along the drawing camera's
view rays: nothing changes in the drawing's view, a great deal in the witness's). The demo creature at 320x240.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial import cKDTree

from drawover.demo.drawing import DrawingStyle
from drawover.demo.ground_truth import (
    case_drawing,
    case_frames,
    make_case,
    range_errors,
    range_frames,
    range_truth,
    truth_vertices,
    witness_camera,
)
from drawover.rig.skinning import pose_clip
from drawover.stylize.chamfer import coverage_mask
from drawover.stylize.pipeline import StylizeResult
from drawover.view.sequence import clip_camera
from tests.stylize._gt_cases import CREATURE_JOINTS, dancing_creature

W, H, TE = 320, 240, 30


@pytest.fixture(scope="module")
def rig():
    c = dancing_creature()
    clip = c.clip(0, 24)
    cam = clip_camera(c, clip, "auto", W, H)
    V = pose_clip(c, clip, np.arange(0, clip.n_frames, 6))
    return c, clip, cam, V


@pytest.fixture(scope="module")
def measured(rig):
    """A case of three joints and the default bulge, its truth over every 2nd frame of te-4..te+4, seen at 75°."""
    c, clip, cam, V = rig
    case = make_case(c, clip, cam, TE, 4, 4, CREATURE_JOINTS)
    frames = range_frames(case, 2)
    witness = witness_camera(cam, V, 75.0)
    return case, frames, witness, range_truth(c, case, frames, witness)


def _yaw(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])


def _in_frame(cam, P, margin_px: float = 0.0) -> bool:
    xy, depth = cam.project(P.reshape(-1, 3))
    return bool(np.all(depth > 0) and np.all(xy >= margin_px) and np.all(xy <= [cam.width - margin_px,
                                                                             cam.height - margin_px]))  # fmt: skip


@pytest.mark.parametrize("angle", [60.0, 75.0, 90.0, -75.0])
def test_the_witness_looks_from_the_angle_asked_about_the_vertical_axis(rig, angle):
    c, clip, cam, V = rig
    w = witness_camera(cam, V, angle)
    # the viewing direction is the drawing camera's turned about +Y: the horizontal part by the angle, the
    # vertical part (the elevation) kept
    np.testing.assert_allclose(w.forward, _yaw(angle) @ cam.forward, atol=1e-12)
    turn = np.degrees(np.arctan2(w.forward[0], w.forward[2]) - np.arctan2(cam.forward[0], cam.forward[2]))
    assert (turn - angle + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)
    assert w.forward[1] == pytest.approx(cam.forward[1], abs=1e-12)
    assert (w.width, w.height, w.fx, w.fy, w.cx, w.cy) == (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy)
    # the eye is on the orbit about the vertical line through the centre, or behind it along the new axis
    P = V.reshape(-1, 3)
    centre = 0.5 * (P.min(0) + P.max(0))
    on_orbit = centre + _yaw(angle) @ (cam.eye - centre)
    back = w.eye - on_orbit
    np.testing.assert_allclose(np.cross(back, w.forward), 0.0, atol=1e-9)
    assert back @ w.forward <= 1e-9
    assert _in_frame(w, P, 0.05 * H / 2 - 1e-6)


def test_the_witness_keeps_the_orbit_when_the_character_fits_and_backs_off_when_not(rig):
    c, clip, cam, V = rig
    P = V.reshape(-1, 3)
    centre = 0.5 * (P.min(0) + P.max(0))
    # only the centre given: nothing to frame, the camera stays on the orbit and the centre keeps its pixel
    w = witness_camera(cam, centre, 75.0)
    np.testing.assert_allclose(w.eye, centre + _yaw(75.0) @ (cam.eye - centre), atol=1e-12)
    np.testing.assert_allclose(w.project(centre[None])[0], cam.project(centre[None])[0], atol=1e-9)
    # a camera half as far from the character: the turned view cuts it, so the witness backs off
    near = dataclasses.replace(cam, T_world_camera=cam.T_world_camera.copy())
    near.T_world_camera[:3, 3] = centre + 0.5 * (cam.eye - centre)
    turned = witness_camera(near, centre, 75.0)
    assert not _in_frame(turned, P)
    w = witness_camera(near, V, 75.0)
    assert _in_frame(w, P, 0.05 * H / 2 - 1e-6)
    assert np.linalg.norm(w.eye - centre) > np.linalg.norm(turned.eye - centre) + 1e-3
    np.testing.assert_allclose(w.forward, turned.forward, atol=1e-12)


def test_the_witness_refuses_misuse(rig):
    c, clip, cam, V = rig
    with pytest.raises(ValueError, match="shape"):
        witness_camera(cam, np.zeros(2), 75.0)
    with pytest.raises(ValueError, match="finite"):
        witness_camera(cam, V, float("nan"))
    with pytest.raises(ValueError, match="margin"):
        witness_camera(cam, V, 75.0, margin=1.0)
    tiny_ortho = dataclasses.replace(cam, orthographic=True, fx=1e4, fy=1e4)
    with pytest.raises(ValueError, match="orthographic"):
        witness_camera(tiny_ortho, V, 75.0)


def test_the_truth_has_no_error_and_a_rigid_shift_its_length_over_the_height(rig, measured):
    c, clip, cam, _ = rig
    case, frames, witness, truth = measured
    zero = range_errors(c, truth.vertices, case, truth=truth)
    assert (zero.vertex_range, zero.vertex_te, zero.witness_range, zero.witness_te, zero.chamfer_te) == (0,) * 5
    # the same through a StylizeResult that carries the true offsets (what the pipeline returns)
    fake = StylizeResult(case.edited, case.original, cam, case.offsets_true, case.alpha,
                         np.arange(case.edited.n_frames), ())  # fmt: skip
    r = range_errors(c, fake, case, truth=truth)
    assert r.vertex_range == pytest.approx(0.0, abs=1e-12) and r.witness_range == pytest.approx(0.0, abs=1e-9)
    shift = np.array([0.03, -0.04, 0.12])
    moved = range_errors(c, truth.vertices + shift, case, truth=truth)
    assert moved.vertex_range == pytest.approx(np.linalg.norm(shift) / case.height, rel=1e-12)
    assert moved.vertex_te == pytest.approx(np.linalg.norm(shift) / case.height, rel=1e-12)
    assert moved.witness_range > 1.0 and moved.chamfer_te > 1.0


def test_the_unedited_motion_is_the_baseline_its_ratios_are_one(rig, measured):
    c, clip, cam, _ = rig
    case, frames, witness, truth = measured
    u = range_errors(c, pose_clip(c, clip, frames), case, frames, witness, truth=truth)
    assert u.unedited is truth.unedited
    for m in u.METRICS:
        assert getattr(u, m) == getattr(truth.unedited, m) > 0
        assert u.ratio(m) == 1.0
    d = u.as_dict()
    assert d["vertex_range_ratio"] == 1.0 and d["unedited"]["witness_range"] == truth.unedited.witness_range
    # computed afresh (no RangeTruth given) it is the same
    again = range_errors(c, pose_clip(c, clip, frames), case, frames, witness)
    assert again.as_dict() == d


def test_a_root_move_costs_alpha_times_its_length_against_the_unedited_motion(rig):
    """Root-only case, no image-plane change: the truth is the unedited motion moved by ``alpha(t) * r``."""
    c, clip, cam, V = rig
    r = np.array([0.04, 0.03, -0.05])
    case = make_case(c, clip, cam, TE, 4, 4, {}, field=lambda p: np.zeros_like(p), root_offset=tuple(r))
    assert case.shot.examples[0].pose.root_offset == tuple(r)
    frames = range_frames(case)
    np.testing.assert_array_equal(frames, np.arange(TE - 4, TE + 5))
    diff = truth_vertices(c, case, frames) - pose_clip(c, clip, frames)
    alpha = case.alpha[frames, 0]
    np.testing.assert_allclose(diff, np.broadcast_to(alpha[:, None, None] * r, diff.shape), atol=1e-12)
    truth = range_truth(c, case, frames, witness_camera(cam, V, 75.0))
    expect = alpha * np.linalg.norm(r) / case.height
    assert truth.unedited.vertex_range == pytest.approx(expect.mean(), rel=1e-9)
    assert truth.unedited.vertex_te == pytest.approx(np.linalg.norm(r) / case.height, rel=1e-9)


def test_a_pose_moved_along_the_view_rays_is_invisible_in_the_drawing_but_not_to_the_witness(rig, measured):
    """The negative control of issue 12: every vertex slid along its ray from the drawing's eye."""
    c, clip, cam, _ = rig
    case, frames, witness, truth = measured
    eye = cam.eye
    slid = eye + 1.15 * (truth.vertices - eye)
    np.testing.assert_allclose(cam.project(slid)[0], cam.project(truth.vertices)[0], atol=1e-9)
    e = range_errors(c, slid, case, truth=truth)
    assert e.chamfer_te < 0.05  # the drawing's view cannot tell
    assert e.witness_range > 3.0 and e.witness_te > 3.0  # the witness can
    assert e.vertex_range == pytest.approx(
        0.15 * np.linalg.norm(truth.vertices - eye, axis=2).mean() / case.height, rel=1e-9
    )
    assert e.vertex_range > truth.unedited.vertex_range  # further from the truth than doing nothing


def test_range_functions_refuse_misuse(rig, measured):
    c, clip, cam, _ = rig
    case, frames, witness, truth = measured
    with pytest.raises(ValueError, match="example frame"):
        range_truth(c, case, frames[frames != TE], witness)
    with pytest.raises(ValueError, match="original"):
        range_truth(c, dataclasses.replace(case, original=None), frames, witness)
    with pytest.raises(ValueError, match="shape"):
        range_errors(c, truth.vertices[:-1], case, truth=truth)
    with pytest.raises(ValueError, match="RangeTruth was made with"):
        range_errors(c, truth.vertices, case, frames[:-1], truth=truth)
    with pytest.raises(ValueError, match="witness"):
        range_errors(c, truth.vertices, case, frames)
    with pytest.raises(ValueError, match="step"):
        range_frames(case, 0)
    with pytest.raises(ValueError, match="metric"):
        truth.unedited.ratio("iou")


def test_stray_strokes_lie_outside_the_body_and_change_nothing_else(rig, measured):
    c, clip, cam, _ = rig
    case = measured[0]
    plain = case_drawing(c, case, seed=4)
    messy = case_drawing(c, case, seed=4, style=DrawingStyle(stray_strokes=2))
    assert len(plain.stray_xy) == 0 and len(np.unique(messy.stray_stroke)) == 2
    _, V_true = case_frames(c, case)
    body = coverage_mask(cam, V_true, c.mesh.faces)
    q = np.floor(messy.stray_xy).astype(np.int64)
    assert not body[q[:, 1], q[:, 0]].any()  # off the body
    d_line, _ = cKDTree(messy.true_xy).query(messy.stray_xy)
    assert d_line.min() >= DrawingStyle().extra_clearance_px  # no line explains it
    assert d_line.min() <= 60.0  # but near the outline
    assert np.all(messy.coverage[q[:, 1], q[:, 0]] > 0.5)  # inked
    # the lines, the interior strokes and the ink away from the stray strokes are the drawing without them
    np.testing.assert_array_equal(messy.line_points(), plain.line_points())
    np.testing.assert_array_equal(messy.extra_xy, plain.extra_xy)
    far = cKDTree(messy.stray_xy).query(np.argwhere(np.ones(body.shape))[:, ::-1] + 0.5)[0].reshape(body.shape) > 4
    np.testing.assert_array_equal(messy.coverage[far], plain.coverage[far])
    groups = {g.get("class") for g in ET.fromstring(messy.svg).iter("{http://www.w3.org/2000/svg}g")}
    assert groups == {"outline", "extra", "stray"}
