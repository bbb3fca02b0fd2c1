"""Motion edit and ease curve against their defining properties (DESIGN §4 (1), (6))."""

import numpy as np

from drawover.geometry.transforms import quat_multiply, quat_to_rotvec, rotvec_to_quat
from drawover.rig.clip import Clip
from drawover.rig.skeleton import Skeleton
from drawover.stylize.ease import ease_slope, ease_weight
from drawover.stylize.motion_edit import MotionEdit, PoseOffset, apply_motion_edits, pose_offset


def test_ease_is_one_at_te_zero_outside_and_c1():
    te, b, a = 20.0, 8.0, 10.0
    assert ease_weight(np.array([te]), te, b, a)[0] == 1.0
    out = np.array([0.0, te - b, te + a, te + a + 3])
    np.testing.assert_array_equal(ease_weight(out, te, b, a), 0.0)
    t = np.linspace(te - b - 2, te + a + 2, 20001)
    w = ease_weight(t, te, b, a)
    slope = np.gradient(w, t)
    np.testing.assert_allclose(slope, ease_slope(t, te, b, a), atol=2e-3)
    # zero slope at the three knots: C1 everywhere, including te
    for knot in (te - b, te, te + a):
        np.testing.assert_allclose(ease_slope(np.array([knot - 1e-9, knot + 1e-9]), te, b, a), 0, atol=1e-6)
    assert np.max(np.abs(np.diff(slope))) < 1e-2  # no jumps in the slope


def _clip(T=40, J=3, seed=0):
    rng = np.random.default_rng(seed)
    q = rotvec_to_quat(rng.normal(scale=0.5, size=(T, J, 3)))
    return Clip("c", 24, 0.0, q, rng.normal(size=(T, J, 3)), np.ones((T, J, 3)), np.zeros((T, 0)))


def test_offset_reached_at_te_and_vanishes_at_range_ends():
    clip = _clip()
    off = PoseOffset.zeros(3)
    off.rotvec[1] = [0.0, 0.4, -0.2]
    off.translation[0] = [0.1, 0.0, 0.0]
    off.scale[2] = [0.5, 0.5, 0.5]
    edited = apply_motion_edits(clip, [MotionEdit(20, 8, 10, off)])
    # at te: R = R0 Exp(v), exactly the offset in the joint's local frame
    local = quat_multiply(np.array([-1, -1, -1, 1.0]) * clip.rotation[20, 1], edited.rotation[20, 1])
    np.testing.assert_allclose(quat_to_rotvec(local), off.rotvec[1], atol=1e-12)
    np.testing.assert_allclose(edited.translation[20, 0] - clip.translation[20, 0], [0.1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(edited.scale[20, 2], 1.5)
    for f in list(range(0, 13)) + list(range(30, 40)):
        np.testing.assert_allclose(edited.rotation[f], clip.rotation[f], atol=1e-12)
        np.testing.assert_allclose(edited.translation[f], clip.translation[f], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(edited.rotation, axis=-1), 1.0, atol=1e-12)
    # the local displacement follows the Hermite profile exactly: d(t) = h(s) v, so d' = 0 at the knots
    d = quat_to_rotvec(quat_multiply(np.array([-1, -1, -1, 1.0]) * clip.rotation[:, 1], edited.rotation[:, 1]))
    t = np.arange(40.0)
    s = np.clip(np.where(t <= 20, (t - 12) / 8, (30 - t) / 10), 0, 1)
    np.testing.assert_allclose(d, (3 * s**2 - 2 * s**3)[:, None] * off.rotvec[1], atol=1e-12)


def test_two_examples_add():
    clip = _clip()
    o1, o2 = PoseOffset.zeros(3), PoseOffset.zeros(3)
    o1.translation[1] = [1.0, 0, 0]
    o2.translation[1] = [0, 2.0, 0]
    both = apply_motion_edits(clip, [MotionEdit(10, 5, 5, o1), MotionEdit(14, 5, 5, o2)])
    t = np.arange(40.0)
    expect = ease_weight(t, 10, 5, 5)[:, None] * [1.0, 0, 0] + ease_weight(t, 14, 5, 5)[:, None] * [0, 2.0, 0]
    np.testing.assert_allclose(both.translation[:, 1] - clip.translation[:, 1], expect, atol=1e-12)


def test_root_offset_is_world_space_under_a_rotated_parent():
    # a Z-up style parent: the root's parent is rotated -90 deg about X
    sk = Skeleton(("zup", "root"), np.array([-1, 0]), np.zeros((2, 3)),
                  np.stack([rotvec_to_quat([-np.pi / 2, 0, 0]), [0, 0, 0, 1.0]]), np.ones((2, 3)),
                  np.array([False, True]), np.arange(2))  # fmt: skip
    clip = Clip("c", 24, 0, np.tile(sk.rest_rotation, (5, 1, 1)), np.zeros((5, 2, 3)), np.ones((5, 2, 3)),
                np.zeros((5, 0)))  # fmt: skip
    off = pose_offset(sk, clip, 2, {}, root_offset=[0.0, 1.0, 0.0])
    # world +Y under a parent that maps local +Z to world +Y: local offset is +Z
    np.testing.assert_allclose(off.translation[1], [0, 0, 1.0], atol=1e-12)
