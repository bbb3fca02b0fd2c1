"""Analytic two-bone IK (hip, knee, ankle), vectorised over frames.

:func:`drawover.rig.ik.solve_ik` is the editor's general damped solver for one pose; planting feet over a
whole clip needs the closed form instead. For a limb with joints ``a`` (hip), ``b`` (knee) and ``c``
(ankle) and a goal ``g`` for ``c``:

1. the knee turns about the limb plane's normal ``n = (a - b) x (c - b)`` so that the angle at the knee
   gives ``|c - a| = |g - a|`` (law of cosines), the distance clamped to what the limb can reach;
2. the whole limb turns about ``a`` by the smallest rotation taking ``c - a`` to ``g - a``.

The knee stays in the plane it was in (no swivel), so the knee points where the motion had it. For a
straight limb the plane is undefined; ``hinge`` gives the axis to bend about then.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rotation_between", "rotation_about", "two_bone_ik"]

_EPS = 1e-12


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, _EPS)


def rotation_about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about unit ``axis`` ``(..., 3)`` by ``angle`` ``(...)`` radians (Rodrigues)."""
    k = _unit(np.asarray(axis, dtype=np.float64))
    a = np.asarray(angle, dtype=np.float64)[..., None, None]
    K = np.zeros(k.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -k[..., 2], k[..., 1]
    K[..., 1, 0], K[..., 1, 2] = k[..., 2], -k[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -k[..., 1], k[..., 0]
    return np.eye(3) + np.sin(a) * K + (1.0 - np.cos(a)) * (K @ K)


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotations taking directions ``u`` to ``v``. ``(..., 3), (..., 3) -> (..., 3, 3)``.

    Opposite directions turn by pi about an axis perpendicular to ``u``.
    """
    u, v = _unit(np.asarray(u, dtype=np.float64)), _unit(np.asarray(v, dtype=np.float64))
    axis = np.cross(u, v)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(u * v, axis=-1)
    # a perpendicular axis for (anti)parallel pairs: u x (the world axis least aligned with u)
    least = np.eye(3)[np.argmin(np.abs(u), axis=-1)]
    axis = np.where((s > 1e-9)[..., None], axis, np.cross(u, least))
    return rotation_about(axis, np.arctan2(s, c))


def two_bone_ik(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, goal: np.ndarray, hinge: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World rotations that bring the end ``c`` of the limb ``a - b - c`` to ``goal``.

    Parameters
    ----------
    a, b, c : (T, 3) float
        Hip, knee and ankle positions, world space.
    goal : (T, 3) float
        Where ``c`` should go; goals out of reach are approached along the line from ``a``.
    hinge : (T, 3) float
        Axis to bend a straight limb about (a humanoid's knee: its lateral axis).

    Returns
    -------
    R_upper : (T, 3, 3)
        World rotation about ``a`` to apply to the upper bone (and everything below it).
    R_lower : (T, 3, 3)
        World rotation about ``b`` to apply to the lower bone before ``R_upper``; the lower bone's new
        world rotation is ``R_upper @ R_lower @ old``.
    """
    a, b, c, goal = (np.asarray(x, dtype=np.float64) for x in (a, b, c, goal))
    l1 = np.linalg.norm(b - a, axis=-1)
    l2 = np.linalg.norm(c - b, axis=-1)
    d = np.linalg.norm(goal - a, axis=-1)
    d = np.clip(d, np.abs(l1 - l2) + 1e-6 * (l1 + l2), (l1 + l2) * (1.0 - 1e-6))
    cos_now = np.sum(_unit(a - b) * _unit(c - b), axis=-1)
    cos_goal = (l1**2 + l2**2 - d**2) / np.maximum(2.0 * l1 * l2, _EPS)
    theta_now = np.arccos(np.clip(cos_now, -1.0, 1.0))
    theta_goal = np.arccos(np.clip(cos_goal, -1.0, 1.0))
    n = np.cross(a - b, c - b)
    straight = np.linalg.norm(n, axis=-1) < 1e-6 * np.maximum(l1 * l2, _EPS)
    n = np.where(straight[..., None], np.asarray(hinge, dtype=np.float64), n)
    R_lower = rotation_about(n, theta_goal - theta_now)
    c1 = b + np.einsum("tij,tj->ti", R_lower, c - b)
    R_upper = rotation_between(c1 - a, goal - a)
    return R_upper, R_lower
