"""Inverse kinematics by damped least squares (DLS), pure numpy.

The editor's "drag an end effector" tool: move one node's origin towards a world-space target by
rotating a limited number of its ancestors (the *chain*). Each iteration linearises the effector
position about the current pose: rotating chain joint ``i`` by a small world-space rotation vector
``w_i`` about its own origin ``p_i`` moves the effector ``p_e`` by ``w_i x (p_e - p_i)``, so the Jacobian
block of joint ``i`` is ``-[p_e - p_i]_x`` (3 x 3). The damped step (Wampler; Buss, "Introduction to
inverse kinematics with Jacobian transpose, pseudoinverse and damped least squares methods", 2004) is

    dw = J^T (J J^T + lambda^2 I)^-1 e,

with ``e`` the (clamped) error to the target. Damping keeps the step bounded near singular poses (a
straight arm) and for unreachable targets, where the chain then points at the target and stays still
instead of oscillating. Each joint's step is also capped at ``max_angle`` and a step that would move the
effector away from the target is halved until it does not (backtracking), so the error never grows.
Only the chain's local rotations change; translations and scales are kept.

Conventions (docs/conventions.md): 4x4 matrices act on column vectors, ``T_parent_node`` are local
transforms, world space is the skeleton's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drawover.geometry.transforms import nearest_rotation, rotvec_to_matrix
from drawover.rig.fk import global_transforms
from drawover.rig.skeleton import Skeleton

__all__ = ["IKResult", "ik_chain", "solve_ik"]


@dataclass(frozen=True, eq=False)
class IKResult:
    """The outcome of :func:`solve_ik`.

    Attributes
    ----------
    T_parent_node : (J, 4, 4) float64
        Local transforms after the solve; only the chain's rotation parts differ from the input.
    chain : (C,) int64
        The nodes that were rotated, nearest the effector first.
    error : float
        Final distance from the effector to the target (world units).
    iterations : int
        Iterations run.
    converged : bool
        True when ``error`` is within the tolerance (False for an unreachable target).
    """

    T_parent_node: np.ndarray
    chain: np.ndarray
    error: float
    iterations: int
    converged: bool


def ik_chain(skeleton: Skeleton, effector: int, n_parents: int, joints_only: bool = True) -> np.ndarray:
    """The ancestors of ``effector`` that IK may rotate, nearest first.

    Parameters
    ----------
    skeleton : Skeleton
    effector : int
        Node whose origin is dragged.
    n_parents : int
        How many ancestors to use (fewer near the root). ``0`` gives an empty chain.
    joints_only : bool
        Count only skin joints (``skeleton.is_joint``), skipping helper nodes such as a ``Z_UP`` root.

    Returns
    -------
    (C,) int64
    """
    if not 0 <= effector < skeleton.n_nodes:
        raise ValueError(f"ik_chain: node {effector} does not exist (the skeleton has {skeleton.n_nodes})")
    chain: list[int] = []
    p = int(skeleton.parents[effector])
    while p >= 0 and len(chain) < n_parents:
        if skeleton.is_joint[p] or not joints_only:
            chain.append(p)
        p = int(skeleton.parents[p])
    return np.asarray(chain, dtype=np.int64)


def _skew(v: np.ndarray) -> np.ndarray:
    """``[v]_x`` for rows of ``v``. ``(N, 3) -> (N, 3, 3)``."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def solve_ik(
    skeleton: Skeleton,
    T_parent_node: np.ndarray,
    effector: int,
    target_world: np.ndarray,
    n_parents: int = 2,
    *,
    damping: float = 0.1,
    tolerance: float = 1e-5,
    max_iterations: int = 100,
    max_step: float = 0.1,
    max_angle: float = 0.3,
    joints_only: bool = True,
) -> IKResult:
    """Rotate up to ``n_parents`` ancestors of ``effector`` so its origin reaches ``target_world``.

    Parameters
    ----------
    skeleton : Skeleton
    T_parent_node : (J, 4, 4) float
        Local transforms of one pose (e.g. :func:`~drawover.rig.fk.local_transforms` of a one-frame clip).
    effector : int
        Node index whose origin is moved.
    target_world : (3,) float
        Where the effector's origin should go, world space.
    n_parents : int
        Chain length (see :func:`ik_chain`).
    damping : float
        Damping factor ``lambda`` as a fraction of the chain's reach (its summed segment lengths), so the
        solver behaves the same in metres and in centimetres.
    tolerance : float
        Stop when the effector is this close to the target, as a fraction of the chain's reach.
    max_iterations : int
    max_step : float
        Largest error followed in one step, as a fraction of the reach (clamping keeps the
        linearisation valid for far targets).
    max_angle : float
        Largest rotation of one joint in one step, radians.
    joints_only : bool
        See :func:`ik_chain`.

    Returns
    -------
    IKResult
        With the new local transforms. An empty chain (the root, or ``n_parents = 0``) returns the input.

    Raises
    ------
    ValueError
        For a node that does not exist or a target that is not three finite numbers.
    """
    L = np.array(T_parent_node, dtype=np.float64, copy=True)
    if L.shape != (skeleton.n_nodes, 4, 4):
        raise ValueError(f"solve_ik: T_parent_node must have shape ({skeleton.n_nodes}, 4, 4), got {L.shape}")
    target = np.asarray(target_world, dtype=np.float64).reshape(-1)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise ValueError(f"solve_ik: target must be three finite numbers, got {target_world!r}")
    chain = ik_chain(skeleton, effector, n_parents, joints_only)
    G_all = global_transforms(skeleton, L[None])[0]
    if len(chain) == 0:
        err = float(np.linalg.norm(G_all[effector, :3, 3] - target))
        return IKResult(L, chain, err, 0, err <= tolerance)

    # the path from the top of the chain down to the effector; the top's parent stays fixed
    top = int(chain[-1])
    path = [effector]
    while path[-1] != top:
        path.append(int(skeleton.parents[path[-1]]))
    path.reverse()  # top ... effector
    parent_of_top = int(skeleton.parents[top])
    G_fixed = G_all[parent_of_top] if parent_of_top >= 0 else np.eye(4)
    slot = {node: i for i, node in enumerate(path)}
    chain_slots = np.array([slot[int(c)] for c in chain])

    def path_globals() -> np.ndarray:
        G = np.empty((len(path), 4, 4))
        prev = G_fixed
        for i, node in enumerate(path):
            prev = prev @ L[node]
            G[i] = prev
        return G

    G = path_globals()
    pts = G[:, :3, 3]
    reach = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    scale = reach if reach > 1e-12 else 1.0
    lam2 = (damping * scale) ** 2
    tol = tolerance * scale
    e = target - pts[-1]
    err = float(np.linalg.norm(e))
    it = 0
    while it < max_iterations and err > tol:
        it += 1
        r = pts[-1][None, :] - pts[chain_slots]  # (C, 3) from each chain joint to the effector
        Jm = np.concatenate(list(-_skew(r)), axis=1)  # (3, 3C): dp = -[r]x w
        n_e = np.linalg.norm(e)
        step = e if n_e <= max_step * scale else e * (max_step * scale / n_e)
        dw = Jm.T @ np.linalg.solve(Jm @ Jm.T + lam2 * np.eye(3), step)
        dw = dw.reshape(-1, 3)
        big = np.linalg.norm(dw, axis=1).max()
        if big > max_angle:  # near a singular pose even a damped step can swing a joint far
            dw *= max_angle / big
        # backtracking: never accept a step that moves the effector away from the target
        L0 = L[chain].copy()
        for _ in range(6):
            for k, (c, s, w) in enumerate(zip(chain, chain_slots, dw, strict=True)):
                Gp = G[s - 1] if s > 0 else G_fixed
                Rp = nearest_rotation(Gp[:3, :3])
                M = Rp.T @ rotvec_to_matrix(w) @ Rp  # world rotation about the joint, in its parent's frame
                L[c, :3, :3] = M @ L0[k, :3, :3]
            G_new = path_globals()
            err_new = float(np.linalg.norm(target - G_new[-1, :3, 3]))
            if err_new <= err:
                break
            dw *= 0.5
        else:
            L[chain] = L0  # no step helps: the target is out of reach, the chain already points at it
            break
        progress = err - err_new
        G = G_new
        pts = G[:, :3, 3]
        e, err = target - pts[-1], err_new
        if progress < 1e-9 * scale:
            break
    return IKResult(L, chain, err, it, err <= tol)
