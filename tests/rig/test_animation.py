"""Keyframe sampling against hand-computed values (glTF spec interpolation formulas)."""

import numpy as np

from drawover.geometry.transforms import rotvec_to_quat
from drawover.rig.animation import Animation, Channel, evaluate_channel, frame_times, sample_animation
from drawover.rig.skeleton import Skeleton


def _skeleton(n=2):
    return Skeleton(
        names=tuple(f"j{i}" for i in range(n)),
        parents=np.arange(n) - 1,
        rest_translation=np.zeros((n, 3)),
        rest_rotation=np.tile([0, 0, 0, 1.0], (n, 1)),
        rest_scale=np.ones((n, 3)),
        is_joint=np.ones(n, bool),
        source_index=np.arange(n),
    )


def test_linear_translation_and_clamping():
    ch = Channel(0, "translation", "LINEAR", np.array([1.0, 3.0]), np.array([[0.0, 0, 0], [2.0, 4, 6]]))
    v = evaluate_channel(ch, np.array([0.0, 1.0, 2.0, 3.0, 9.0]))
    np.testing.assert_allclose(v, [[0, 0, 0], [0, 0, 0], [1, 2, 3], [2, 4, 6], [2, 4, 6]])


def test_step_holds_until_next_key():
    ch = Channel(0, "scale", "STEP", np.array([0.0, 1.0, 2.0]), np.array([[1.0] * 3, [2.0] * 3, [3.0] * 3]))
    v = evaluate_channel(ch, np.array([0.5, 0.999, 1.0, 1.5, 2.5]))
    np.testing.assert_allclose(v[:, 0], [1, 1, 2, 2, 3])


def test_cubicspline_matches_hermite_formula():
    # one component: value p0=1 at t=0 with out-tangent b0=2, value p1=3 at t=2 with in-tangent a1=-1
    vals = np.array([[[0.0], [1.0], [2.0]], [[-1.0], [3.0], [0.0]]])
    ch = Channel(0, "weights", "CUBICSPLINE", np.array([0.0, 2.0]), vals, targets=np.array([0]))
    t = np.array([0.5])
    s, dt = 0.25, 2.0
    expect = (
        (2 * s**3 - 3 * s**2 + 1) * 1.0
        + (s**3 - 2 * s**2 + s) * dt * 2.0
        + (-2 * s**3 + 3 * s**2) * 3.0
        + (s**3 - s**2) * dt * -1.0
    )
    np.testing.assert_allclose(evaluate_channel(ch, t)[:, 0], expect)


def test_rotation_slerp_constant_angular_speed():
    q0 = rotvec_to_quat([0, 0, 0])
    q1 = rotvec_to_quat([0, 0, 2.0])  # 2 rad about z
    ch = Channel(1, "rotation", "LINEAR", np.array([0.0, 1.0]), np.stack([q0, q1]))
    q = evaluate_channel(ch, np.array([0.25]))
    np.testing.assert_allclose(q[0], rotvec_to_quat([0, 0, 0.5]), atol=1e-12)


def test_clip_starting_after_zero_keeps_its_start():
    ch = Channel(0, "translation", "LINEAR", np.array([1 / 24, 2.0]), np.array([[0.0, 0, 0], [1.0, 0, 0]]))
    anim = Animation("walk", (ch,))
    t = frame_times(anim, 24)
    assert np.isclose(t[0], 1 / 24) and np.isclose(t[-1], 2.0) and len(t) == 48
    clip = sample_animation(anim, _skeleton(), 24)
    assert clip.n_frames == 48 and np.isclose(clip.start_time, 1 / 24)
    np.testing.assert_allclose(clip.translation[0, 0], [0, 0, 0])
    np.testing.assert_allclose(clip.translation[-1, 0], [1, 0, 0])
    # the undriven joint keeps its rest pose
    np.testing.assert_allclose(clip.rotation[:, 1], np.tile([0, 0, 0, 1.0], (48, 1)))


def test_float32_key_times_keep_the_last_frame():
    # a glTF clip of 125 frames at 30 fps: its last key, 124/30 s, is stored as float32
    last = float(np.float32(124 / 30))
    assert last * 30 < 124  # the rounding that dropped the last frame
    ch = Channel(0, "translation", "LINEAR", np.array([0.0, last]), np.array([[0.0, 0, 0], [1.0, 0, 0]]))
    t = frame_times(Animation("walk", (ch,)), 30)
    assert len(t) == 125 and abs(t[-1] - last) < 1e-5
    # the negative control: a clip a tenth of a frame short of 125 frames has 124
    ch = Channel(0, "translation", "LINEAR", np.array([0.0, 123.9 / 30]), np.array([[0.0, 0, 0], [1.0, 0, 0]]))
    assert len(frame_times(Animation("walk", (ch,)), 30)) == 124
