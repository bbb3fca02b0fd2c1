"""Rotation and rigid-transform helpers, vectorised over any leading batch shape.

Conventions (docs/conventions.md): quaternions are ``quat_xyzw`` (x, y, z, w), matrices act on column
vectors, 4x4 homogeneous transforms are named ``T_dst_src``. Every function accepts arrays with
arbitrary leading batch dimensions ``(...)`` and returns float64.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def quat_normalize(quat_xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternions. ``(..., 4) -> (..., 4)``; a zero quaternion becomes the identity."""
    q = np.asarray(quat_xyzw, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.where(n > _EPS, q / np.maximum(n, _EPS), np.array([0.0, 0.0, 0.0, 1.0]))
    return out


def quat_multiply(a_xyzw: np.ndarray, b_xyzw: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``). ``(..., 4) x (..., 4) -> (..., 4)``."""
    a = np.asarray(a_xyzw, dtype=np.float64)
    b = np.asarray(b_xyzw, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(quat_xyzw: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion). ``(..., 4) -> (..., 4)``."""
    q = np.array(quat_xyzw, dtype=np.float64, copy=True)
    q[..., :3] *= -1.0
    return q


def quat_to_matrix(quat_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices of (normalised) quaternions. ``(..., 4) -> (..., 3, 3)``."""
    q = quat_normalize(quat_xyzw)
    x, y, z, w = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack(
        [
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ],
        axis=-1,
    )  # fmt: skip
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Quaternions (w >= 0) of rotation matrices. ``(..., 3, 3) -> (..., 4)``.

    Uses the largest-diagonal branch per element (Shepperd's method), so it is stable for every
    rotation, including 180 degrees.
    """
    R = np.asarray(R, dtype=np.float64)
    batch = R.shape[:-2]
    m = R.reshape(-1, 3, 3)
    n = m.shape[0]
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    diag = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], tr], axis=1)
    k = np.argmax(diag, axis=1)
    q = np.empty((n, 4))
    # w is largest
    s = k == 3
    t = np.sqrt(np.maximum(1.0 + tr[s], _EPS)) * 2
    q[s, 3] = 0.25 * t
    q[s, 0] = (m[s, 2, 1] - m[s, 1, 2]) / t
    q[s, 1] = (m[s, 0, 2] - m[s, 2, 0]) / t
    q[s, 2] = (m[s, 1, 0] - m[s, 0, 1]) / t
    for i, (j, kk) in enumerate(((1, 2), (2, 0), (0, 1))):
        s = k == i
        t = np.sqrt(np.maximum(1.0 + m[s, i, i] - m[s, j, j] - m[s, kk, kk], _EPS)) * 2
        q[s, i] = 0.25 * t
        q[s, 3] = (m[s, kk, j] - m[s, j, kk]) / t
        q[s, j] = (m[s, j, i] + m[s, i, j]) / t
        q[s, kk] = (m[s, kk, i] + m[s, i, kk]) / t
    q = np.where(q[:, 3:4] < 0, -q, q)
    return quat_normalize(q).reshape(batch + (4,))


def rotvec_to_quat(rotvec: np.ndarray) -> np.ndarray:
    """Exponential map: rotation vectors (axis * angle, radians) to quaternions. ``(..., 3) -> (..., 4)``."""
    v = np.asarray(rotvec, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle, with its Taylor series near zero
    small = angle < 1e-6
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([v * k, np.cos(half)], axis=-1)


def quat_to_rotvec(quat_xyzw: np.ndarray) -> np.ndarray:
    """Logarithm map: quaternions to rotation vectors with angle in [0, pi]. ``(..., 4) -> (..., 3)``."""
    q = quat_normalize(quat_xyzw)
    q = np.where(q[..., 3:4] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:4])
    small = s < 1e-9
    k = np.where(small, 2.0 / np.maximum(q[..., 3:4], _EPS), angle / np.where(small, 1.0, s))
    return q[..., :3] * k


def nearest_rotation(A: np.ndarray) -> np.ndarray:
    """The rotation nearest a 3×3 matrix (its polar factor): removes scale and shear. ``(3, 3) -> (3, 3)``."""
    U, _, Vt = np.linalg.svd(A)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return R


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors. ``(..., 3) -> (..., 3, 3)``."""
    return quat_to_matrix(rotvec_to_quat(rotvec))


def axis_angle_matrix(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotation about one coordinate axis ``'X'``, ``'Y'`` or ``'Z'``. ``angle (...)`` radians -> ``(..., 3, 3)``."""
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    rows = {
        "X": [o, z, z, z, c, -s, z, s, c],
        "Y": [c, z, s, z, o, z, -s, z, c],
        "Z": [c, -s, z, s, c, z, z, z, o],
    }[axis.upper()]
    return np.stack(rows, axis=-1).reshape(a.shape + (3, 3))


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler rotation, as BVH channels define it.

    Parameters
    ----------
    angles : (..., 3) float
        Angles in radians, in the order the axes appear in ``order``.
    order : str
        Axis letters such as ``"ZXY"``: ``R = R_Z(a0) @ R_X(a1) @ R_Y(a2)``.

    Returns
    -------
    (..., 3, 3) float64
    """
    a = np.asarray(angles, dtype=np.float64)
    R = axis_angle_matrix(order[0], a[..., 0])
    for i in (1, 2):
        R = R @ axis_angle_matrix(order[i], a[..., i])
    return R


def quat_slerp(q0_xyzw: np.ndarray, q1_xyzw: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc. ``(..., 4), (..., 4), (...) -> (..., 4)``."""
    q0 = quat_normalize(q0_xyzw)
    q1 = quat_normalize(q1_xyzw)
    u = np.asarray(u, dtype=np.float64)[..., None]
    d = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-6
    safe = np.where(near, 1.0, sin_t)
    w0 = np.where(near, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(near, u, np.sin(u * theta) / safe)
    return quat_normalize(w0 * q0 + w1 * q1)


def trs_to_matrix(translation: np.ndarray, quat_xyzw: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Compose ``T @ R @ S`` (glTF node order). ``(..., 3), (..., 4), (..., 3) -> (..., 4, 4)``."""
    t = np.asarray(translation, dtype=np.float64)
    s = np.asarray(scale, dtype=np.float64)
    R = quat_to_matrix(quat_xyzw)
    batch = np.broadcast_shapes(t.shape[:-1], s.shape[:-1], R.shape[:-2])
    M = np.zeros(batch + (4, 4))
    M[..., :3, :3] = R * s[..., None, :]
    M[..., :3, 3] = t
    M[..., 3, 3] = 1.0
    return M


def matrix_to_trs(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split affine matrices into translation, rotation ``quat_xyzw`` and scale.

    Exact for ``T @ R @ S`` matrices (including negative determinants, folded into a negative x
    scale). A sheared matrix has no such split; use :func:`trs_residual` to detect it.

    ``(..., 4, 4) -> ((..., 3), (..., 4), (..., 3))``
    """
    M = np.asarray(M, dtype=np.float64)
    t = M[..., :3, 3].copy()
    A = M[..., :3, :3]
    s = np.linalg.norm(A, axis=-2)
    det = np.linalg.det(A)
    s[..., 0] = np.where(det < 0, -s[..., 0], s[..., 0])
    R = A / np.where(np.abs(s) > _EPS, s, 1.0)[..., None, :]
    # Re-orthonormalise (file matrices are float32-rounded) via the polar factor.
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    return t, matrix_to_quat(R), s


def trs_residual(M: np.ndarray) -> np.ndarray:
    """Largest absolute difference between ``M`` and its TRS re-composition. ``(..., 4, 4) -> (...)``."""
    t, q, s = matrix_to_trs(M)
    return np.max(np.abs(trs_to_matrix(t, q, s) - M), axis=(-2, -1))


def transform_points(T_dst_src: np.ndarray, points_src: np.ndarray) -> np.ndarray:
    """Apply 4x4 transforms to points. ``(..., 4, 4), (..., N, 3) -> (..., N, 3)``."""
    T = np.asarray(T_dst_src, dtype=np.float64)
    p = np.asarray(points_src, dtype=np.float64)
    return np.einsum("...ij,...nj->...ni", T[..., :3, :3], p) + T[..., None, :3, 3]


def transform_vectors(T_dst_src: np.ndarray, vectors_src: np.ndarray) -> np.ndarray:
    """Apply the linear part of 4x4 transforms to direction vectors. ``(..., 4, 4), (..., N, 3) -> (..., N, 3)``."""
    T = np.asarray(T_dst_src, dtype=np.float64)
    return np.einsum("...ij,...nj->...ni", T[..., :3, :3], np.asarray(vectors_src, np.float64))


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world transform ``T_world_camera`` looking from ``eye`` at ``target`` (gluLookAt).

    The camera looks down its local -Z with +Y up. ``(3,), (3,), (3,) -> (4, 4)``.
    """
    eye = np.asarray(eye, dtype=np.float64)
    f = np.asarray(target, dtype=np.float64) - eye
    nf = np.linalg.norm(f)
    if nf < _EPS:
        raise ValueError("look_at: eye and target coincide")
    f = f / nf
    r = np.cross(f, np.asarray(up, dtype=np.float64))
    nr = np.linalg.norm(r)
    if nr < 1e-9:
        raise ValueError("look_at: up is parallel to the viewing direction")
    r = r / nr
    u = np.cross(r, f)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = r, u, -f, eye
    return T


def invert_affine(T: np.ndarray) -> np.ndarray:
    """Inverse of affine 4x4 transforms. ``(..., 4, 4) -> (..., 4, 4)``."""
    T = np.asarray(T, dtype=np.float64)
    A_inv = np.linalg.inv(T[..., :3, :3])
    out = np.zeros_like(T)
    out[..., :3, :3] = A_inv
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", A_inv, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out
