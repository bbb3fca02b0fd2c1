"""Rotation helpers against scipy's Rotation (an independent implementation) and analytic cases."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from drawover.geometry import transforms as tf

rng = np.random.default_rng(7)
Q = Rotation.random(200, random_state=3).as_quat()  # x, y, z, w


def test_quat_to_matrix_matches_scipy():
    np.testing.assert_allclose(tf.quat_to_matrix(Q), Rotation.from_quat(Q).as_matrix(), atol=1e-12)


def test_matrix_to_quat_round_trip_including_half_turns():
    R = Rotation.from_quat(Q).as_matrix()
    half = Rotation.from_rotvec(np.pi * np.eye(3)).as_matrix()
    R = np.concatenate([R, half])
    q = tf.matrix_to_quat(R)
    np.testing.assert_allclose(tf.quat_to_matrix(q), R, atol=1e-10)


def test_rotvec_maps_match_scipy_and_invert():
    axis = rng.normal(size=(100, 3))
    v = axis / np.linalg.norm(axis, axis=1, keepdims=True) * rng.uniform(0, 3.1, size=(100, 1))  # angle < pi
    v = np.concatenate([v, np.zeros((1, 3)), [[1e-9, 0, 0]]])
    q = tf.rotvec_to_quat(v)
    ref = Rotation.from_rotvec(v).as_quat()
    dots = np.abs(np.sum(q * ref, axis=1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-12)
    np.testing.assert_allclose(tf.quat_to_rotvec(q), v, atol=1e-9)


def test_quat_multiply_is_composition():
    a, b = Q[:50], Q[50:100]
    ab = tf.quat_multiply(a, b)
    ref = (Rotation.from_quat(a) * Rotation.from_quat(b)).as_matrix()
    np.testing.assert_allclose(tf.quat_to_matrix(ab), ref, atol=1e-12)


@pytest.mark.parametrize("order", ["XYZ", "ZXY", "ZYX", "YXZ"])
def test_intrinsic_euler_matches_scipy(order):
    ang = rng.uniform(-np.pi, np.pi, size=(30, 3))
    ref = Rotation.from_euler(order, ang).as_matrix()  # upper case: intrinsic
    np.testing.assert_allclose(tf.euler_to_matrix(ang, order), ref, atol=1e-12)


def test_slerp_halfway_and_endpoints():
    q0, q1 = Q[:20], Q[20:40]
    np.testing.assert_allclose(np.abs(np.sum(tf.quat_slerp(q0, q1, 0.0) * q0, axis=1)), 1, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(tf.quat_slerp(q0, q1, 1.0) * q1, axis=1)), 1, atol=1e-12)
    mid = tf.quat_slerp(q0, q1, 0.5)
    # halfway: equal angle to both ends
    a0 = (Rotation.from_quat(mid).inv() * Rotation.from_quat(q0)).magnitude()
    a1 = (Rotation.from_quat(mid).inv() * Rotation.from_quat(q1)).magnitude()
    np.testing.assert_allclose(a0, a1, atol=1e-9)


def test_trs_round_trip_and_shear_detection():
    t = rng.normal(size=(40, 3))
    s = rng.uniform(0.2, 3.0, size=(40, 3))
    M = tf.trs_to_matrix(t, Q[:40], s)
    t2, q2, s2 = tf.matrix_to_trs(M)
    np.testing.assert_allclose(tf.trs_to_matrix(t2, q2, s2), M, atol=1e-10)
    assert np.all(tf.trs_residual(M) < 1e-10)
    sheared = np.eye(4)
    sheared[0, 1] = 0.5
    assert tf.trs_residual(sheared) > 0.1


def test_look_at_points_minus_z_at_target():
    T = tf.look_at([3.0, 2.0, 5.0], [0.0, 1.0, 0.0], [0, 1, 0])
    f = -T[:3, 2]
    expect = np.array([-3.0, -1.0, -5.0]) / np.linalg.norm([3, 1, 5])
    np.testing.assert_allclose(f, expect, atol=1e-12)
    assert T[:3, 1] @ [0, 1, 0] > 0  # camera up keeps world up
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(tf.invert_affine(T) @ T, np.eye(4), atol=1e-12)
