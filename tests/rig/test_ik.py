"""Damped least squares IK against an analytic two-bone arm."""

import numpy as np
import pytest

from drawover.geometry.transforms import trs_to_matrix
from drawover.rig.fk import global_transforms
from drawover.rig.ik import ik_chain, solve_ik
from drawover.rig.skeleton import Skeleton

L1, L2 = 0.7, 0.5  # upper arm and forearm lengths


def _arm(bend: float = 0.3) -> tuple[Skeleton, np.ndarray]:
    """root -> shoulder -> elbow -> wrist, along +x, the elbow slightly bent in the xy-plane."""
    names = ("root", "shoulder", "elbow", "wrist")
    parents = np.array([-1, 0, 1, 2])
    t = np.array([[0.0, 1.0, 0.0], [0.2, 0.0, 0.0], [L1, 0.0, 0.0], [L2, 0.0, 0.0]])
    q = np.tile([0.0, 0.0, 0.0, 1.0], (4, 1))
    q[2] = [0.0, 0.0, np.sin(bend / 2), np.cos(bend / 2)]  # bend about z
    s = np.ones((4, 3))
    sk = Skeleton(names, parents, t, q, s, np.array([False, True, True, True]), np.arange(4))
    return sk, trs_to_matrix(t, q, s)


def _world(sk, L):
    return global_transforms(sk, L[None])[0][:, :3, 3]


def test_reaches_a_reachable_target_like_the_analytic_two_bone_solution():
    sk, L = _arm()
    shoulder = _world(sk, L)[1]
    d = 0.9
    target = shoulder + d * np.array([np.cos(0.4), np.sin(0.4), 0.0])
    res = solve_ik(sk, L, effector=3, target_world=target, n_parents=2)
    assert res.converged and res.error < 1e-4 * (L1 + L2)
    P = _world(sk, res.T_parent_node)
    assert np.linalg.norm(P[3] - target) < 1e-4
    # bone lengths kept, and the elbow's interior angle is the law-of-cosines one
    assert np.isclose(np.linalg.norm(P[2] - P[1]), L1) and np.isclose(np.linalg.norm(P[3] - P[2]), L2)
    u, v = P[1] - P[2], P[3] - P[2]
    interior = np.arccos(np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v)))
    assert np.isclose(interior, np.arccos((L1**2 + L2**2 - d**2) / (2 * L1 * L2)), atol=1e-3)
    assert np.allclose(P[:, 2], 0.0, atol=1e-9)  # a planar problem stays planar
    assert np.allclose(res.T_parent_node[:, :3, 3], L[:, :3, 3])  # only rotations change
    assert list(res.chain) == [2, 1]


def test_unreachable_target_is_stable_and_points_the_arm_at_it():
    sk, L = _arm()
    shoulder = _world(sk, L)[1]
    direction = np.array([0.6, -0.8, 0.0])
    target = shoulder + 5.0 * (L1 + L2) * direction
    res = solve_ik(sk, L, effector=3, target_world=target, n_parents=2, max_iterations=300)
    P = _world(sk, res.T_parent_node)
    assert not res.converged and np.all(np.isfinite(res.T_parent_node))
    assert np.isclose(res.error, np.linalg.norm(target - shoulder) - (L1 + L2), rtol=1e-3)
    along = (P[3] - P[1]) / np.linalg.norm(P[3] - P[1])
    assert np.dot(along, direction) > 0.999
    # damped: solving again from the answer barely moves it (no oscillation about the straight arm)
    again = solve_ik(sk, res.T_parent_node, effector=3, target_world=target, n_parents=2, max_iterations=50)
    assert np.abs(again.T_parent_node - res.T_parent_node).max() < 1e-3


def test_parent_limit_rotates_only_the_chain():
    sk, L = _arm()
    P0 = _world(sk, L)
    target = P0[1] + np.array([0.6, 0.6, 0.0])
    res = solve_ik(sk, L, effector=3, target_world=target, n_parents=1)
    assert list(res.chain) == [2]
    P = _world(sk, res.T_parent_node)
    assert np.allclose(res.T_parent_node[:2], L[:2])  # shoulder untouched
    assert np.allclose(P[2], P0[2])
    # with only the elbow the wrist moves on a circle of radius L2 about it: the closest point to the target
    closest = P0[2] + L2 * (target - P0[2]) / np.linalg.norm(target - P0[2])
    assert np.linalg.norm(P[3] - closest) < 1e-3
    assert np.isclose(res.error, np.linalg.norm(target - P0[2]) - L2, atol=1e-3)


def test_chain_skips_helper_nodes_and_stops_at_the_root():
    sk, L = _arm()
    assert list(ik_chain(sk, 3, 10)) == [2, 1]  # the root is not a skin joint
    assert list(ik_chain(sk, 3, 10, joints_only=False)) == [2, 1, 0]
    assert list(ik_chain(sk, 3, 0)) == []
    res = solve_ik(sk, L, effector=3, target_world=[1.0, 1.0, 1.0], n_parents=0)
    assert res.iterations == 0 and np.array_equal(res.T_parent_node, L)


def test_bad_input():
    sk, L = _arm()
    with pytest.raises(ValueError, match="does not exist"):
        solve_ik(sk, L, effector=9, target_world=[0, 0, 0])
    with pytest.raises(ValueError, match="finite"):
        solve_ik(sk, L, effector=3, target_world=[0, np.nan, 0])
    with pytest.raises(ValueError, match="shape"):
        solve_ik(sk, L[:2], effector=3, target_world=[0, 0, 0])
