"""The editor's hand pose edits as pure functions (no HTTP, no session): each against what it must do to the frame.

Every operation's result is played through the motion edit (the shot's own path: ``pose_offset`` +
``apply_motion_edits``) and measured on the skeleton: a turn about the view axis turns the child bone by exactly
that world rotation, a root drag moves the root's image by exactly the pixels dragged, a length factor scales the
bone, an IK drag puts the end joint on the target pixel.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from drawover.editor.pose_ops import PoseView, apply_pose_op, empty_pose
from drawover.rig.fk import forward_kinematics
from drawover.stylize.motion_edit import MotionEdit, apply_motion_edits, pose_offset, root_joint
from drawover.view.sequence import clip_camera

FRAME = 12


@pytest.fixture(scope="module")
def scene():
    """The demo creature dancing, and an automatic camera on it."""
    import dataclasses

    from drawover.demo.creature import build_creature
    from drawover.demo.dance import dance_animation

    c = build_creature()
    c = dataclasses.replace(c, animations=(dance_animation(c.skeleton),))
    clip = c.clip(0, 24)
    return c, clip, clip_camera(c, clip, "auto", 320, 240)


def _shown(character, clip, pose):
    """The clip with ``pose`` (a shot-file pose entry) at FRAME, as the shot plays it."""
    joints = {n: types.SimpleNamespace(**{k: tuple(v) for k, v in o.items()}) for n, o in pose["joints"].items()}
    off = pose_offset(character.skeleton, clip, FRAME, joints, pose["root_offset"])
    return apply_motion_edits(clip, [MotionEdit(FRAME, 4, 4, off)])


def _view(scene, pose):
    c, clip, cam = scene
    sk = c.skeleton
    return PoseView(sk, clip, _shown(c, clip, pose), cam, FRAME, root_joint(sk))


def _G(character, clip):
    return forward_kinematics(character.skeleton, clip.frames([FRAME]))[0]


def _joint_with_child(sk):
    """A joint (not the root) with a child joint, and that child."""
    for c in range(sk.n_nodes):
        p = int(sk.parents[c])
        if p > 0 and sk.is_joint[p] and sk.is_joint[c]:
            return p, c
    raise AssertionError("no joint with a child")


def _rodrigues(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def test_a_turn_about_the_view_axis_turns_the_bone_by_that_world_rotation(scene):
    c, clip, cam = scene
    j, child = _joint_with_child(c.skeleton)
    start = empty_pose()
    G0 = _G(c, _shown(c, clip, start))
    new = apply_pose_op(_view(scene, start), start, "rotate", j, {"angles": {"view": 0.4}})
    G1 = _G(c, _shown(c, clip, new))
    R = _rodrigues(-cam.T_world_camera[:3, 2], 0.4)
    bone0 = G0[child, :3, 3] - G0[j, :3, 3]
    bone1 = G1[child, :3, 3] - G1[j, :3, 3]
    assert np.allclose(G1[j, :3, 3], G0[j, :3, 3], atol=1e-9)  # turned about its own origin
    assert np.allclose(bone1, R @ bone0, atol=1e-5 * np.linalg.norm(bone0))
    assert start == empty_pose()  # the input is not changed
    # a second turn composes with the first (totals are applied to the pose before the gesture by the caller)
    again = apply_pose_op(_view(scene, new), new, "rotate", j, {"angles": {"view": -0.4}})
    G2 = _G(c, _shown(c, clip, again))
    assert np.allclose(G2[child, :3, 3], G0[child, :3, 3], atol=1e-5)


def test_a_root_drag_moves_the_roots_image_by_the_pixels_dragged(scene):
    c, clip, cam = scene
    r = root_joint(c.skeleton)
    start = empty_pose()
    xy0 = cam.project(_G(c, _shown(c, clip, start))[r, :3, 3][None])[0][0]
    new = apply_pose_op(_view(scene, start), start, "root", None, {"delta": [12.0, -7.0]})
    xy1 = cam.project(_G(c, _shown(c, clip, new))[r, :3, 3][None])[0][0]
    assert np.allclose(xy1 - xy0, [12.0, -7.0], atol=0.02), xy1 - xy0


def test_a_length_factor_scales_the_bone(scene):
    c, clip, _ = scene
    j, child = _joint_with_child(c.skeleton)
    start = empty_pose()
    G0 = _G(c, _shown(c, clip, start))
    new = apply_pose_op(_view(scene, start), start, "length", child, {"value": 1.5})
    G1 = _G(c, _shown(c, clip, new))
    d0 = np.linalg.norm(G0[child, :3, 3] - G0[j, :3, 3])
    d1 = np.linalg.norm(G1[child, :3, 3] - G1[j, :3, 3])
    assert d1 == pytest.approx(1.5 * d0, rel=1e-5)


def test_an_ik_drag_puts_the_end_joint_on_the_target(scene):
    c, clip, cam = scene
    sk = c.skeleton
    end = sk.index("foot_L")  # a foot dragged sideways: the thigh and shin turn (a bent, reachable chain)
    start = empty_pose()
    xy0 = cam.project(_G(c, _shown(c, clip, start))[end, :3, 3][None])[0][0]
    target = xy0 + [12.0, 0.0]
    new = apply_pose_op(_view(scene, start), start, "ik", end, {"target": target.tolist(), "chain": 2})
    xy1 = cam.project(_G(c, _shown(c, clip, new))[end, :3, 3][None])[0][0]
    assert np.linalg.norm(xy1 - target) <= 1.0, (xy0, target, xy1)
    hips = sk.index("hips")
    assert np.allclose(_G(c, _shown(c, clip, new))[hips], _G(c, _shown(c, clip, start))[hips], atol=1e-9)


def test_reset_and_refusals(scene):
    c, clip, _ = scene
    j, child = _joint_with_child(c.skeleton)
    start = empty_pose()
    view = _view(scene, start)
    turned = apply_pose_op(view, start, "rotate", j, {"angles": {"right": 0.2}})
    assert c.skeleton.names[j] in turned["joints"]
    assert apply_pose_op(view, turned, "reset", j, {})["joints"] == {}
    assert apply_pose_op(view, turned, "reset", None, {}) == empty_pose()
    for op, body, words in [("rotate", {"angles": {"view": "a lot"}}, "numbers"),
                            ("rotate", {"angles": [1, 2]}, "angles must be"),
                            ("ik", {"target": ["x", 1]}, "target"),
                            ("ik", {"target": [1, 2], "chain": 0}, "chain"),
                            ("root", {"delta": [1]}, "delta"),
                            ("length", {"value": 0}, "factor")]:  # fmt: skip
        with pytest.raises(ValueError, match=words):
            apply_pose_op(view, turned, op, None if op == "root" else child, body)
