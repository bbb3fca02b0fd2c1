"""The pose fit's prior: what a change of pose costs before any drawing is looked at.

A drawing is one view. It fixes how the character's lines move in the image, not how its joints move in depth, so
among the poses that explain it the fit must prefer the one an animator means: the least change that is plausible
for this character. The prior is a quadratic ``½ xᵀ Λ x`` on the fit's parameters (:mod:`~.pose_model`), block
diagonal, one 3×3 block per fitted joint and one for the root:

- **The character's own range of motion.** For joint ``j``, every frame ``t`` of the clip being edited (and of the
  file's other clips) gives the rotation that would take this frame's pose to that one, in the joint's local frame
  and in the fit's own parameters: ``u_t = Log(R0_jᵀ R_t)``. Their second moment ``S_j = mean_t u_t u_tᵀ`` says how
  far, and about which axes, the capture moves that joint away from this pose. The block is
  ``Λ_j = weight · ref² · (S_j + floor² I)⁻¹``: turning a joint about an axis the capture turns it about costs little,
  about an axis it never turns (a knee sideways, a spine twisted against its own range) costs up to
  ``ref² / floor²`` times as much; ``floor`` keeps a joint the clip never moves movable.
- **Left/right symmetry.** Where names pair (``_L``/``_R``, ``.L``/``.R``, ``Left``/``Right``, numbered Fox-style
  names too), each joint's per-axis range is raised to its partner's: a capture that swings only the left arm
  still says the right arm can swing. (Only the diagonal is merged: the two sides' local axes may be mirrored, and a
  variance does not see an axis's sign.)
- **Least change in 3D.** The quantity a drawing cannot see, and the one the exported animation is judged on from
  every side, is how far the surface moves. For a small turn ``u`` of joint ``j`` (local axes; world axis
  ``A_j u``) each vertex below it moves ``(A_j u) × r_v``, ``r_v`` its offset from the joint, so the mean squared
  displacement over all ``V`` vertices is ``uᵀ A_jᵀ I_j A_j u / V`` with ``I_j = Σ_v (|r_v|² I − r_v r_vᵀ)`` the
  inertia of the part about the joint (:func:`displacement_blocks`). Added with weight ``(k · h_px)²`` per squared
  fraction of the character's height (``h_px`` its height in pixels), it makes turning the whole body to chase a
  detail of the drawing dear and turning the head or a hand cheap, and a twist about a limb's own axis costs as
  little as it shows. The same with only the displacement along each vertex's view ray, ``(A_j u) · (r_v × f_v)``,
  charges what the drawing cannot see: the fit moves parts in the picture freely and in depth reluctantly
  (defaults ``k = 0.02`` for all motion, ``0.1`` for depth; measured on eight witness-camera cases and the five
  pose-fit test cases, the depth term halved the median 3D error ratio where the all-directions term alone, strong
  enough to do as much, cost the 2D fit its 70 % on two of the five).
- **The root** moves in the image plane (:class:`~.pose_model.PoseModel`'s ``root_basis``); a move of ``root_px``
  pixels at the character's depth (:class:`~.pose_fit.PoseFitSettings`, default 20) costs 1 px²: it moves when the
  whole drawing is displaced, not to fine-tune.

The same cost ranks a fit's alternatives (:mod:`~.pose_search`): of two poses with the same outline, the one nearer
the capture costs less.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from drawover.geometry.transforms import quat_conjugate, quat_multiply, quat_to_rotvec

__all__ = ["displacement_blocks", "joint_second_moments", "mirror_pairs", "range_prior"]

_SIDE = re.compile(r"(?<![A-Za-z])([LR])(?![a-z])|(Left|Right|left|right|LEFT|RIGHT)")
_SWAP = {"L": "R", "R": "L", "Left": "Right", "Right": "Left", "left": "right", "right": "left", "LEFT": "RIGHT",
         "RIGHT": "LEFT"}  # fmt: skip


def joint_second_moments(rotations_xyzw: Sequence[np.ndarray], frame_xyzw: np.ndarray,
                         joints: np.ndarray) -> np.ndarray:  # fmt: skip
    """Second moment of the rotation from this frame's pose to every frame of some clips, per joint.

    Parameters
    ----------
    rotations_xyzw : sequence of (T_c, J, 4) float
        Local joint rotations of each clip (quaternions x, y, z, w).
    frame_xyzw : (J, 4) float
        The local rotations at the frame being fitted.
    joints : (K,) int
        Node indices of the fitted joints.

    Returns
    -------
    (K, 3, 3) float64
        ``mean_t u_t u_tᵀ`` with ``u_t = Log(R0ᵀ R_t)`` (radians, the joint's local frame), over all frames of all
        clips.
    """
    js = np.asarray(joints, np.int64)
    if len(js) == 0:
        return np.zeros((0, 3, 3))
    q = np.concatenate([np.asarray(r, np.float64)[:, js] for r in rotations_xyzw], axis=0)  # (T, K, 4)
    q0 = np.broadcast_to(quat_conjugate(np.asarray(frame_xyzw, np.float64)[js])[None], q.shape)
    u = quat_to_rotvec(quat_multiply(q0, q))
    return np.einsum("tka,tkb->kab", u, u) / len(u)


def mirror_pairs(names: Sequence[str], joints: np.ndarray) -> list[tuple[int, int]]:
    """Pairs ``(a, b)`` of positions in ``joints`` whose names differ only by side (left/right).

    A name's side token (``L``/``R`` standing alone between non-letters, or ``Left``/``Right`` in any case) is
    swapped; when no joint has the swapped name, trailing numbers are ignored on both sides (the Fox's
    ``b_LeftUpperArm_09`` pairs with ``b_RightUpperArm_06``).
    """
    sub = [names[int(j)] for j in joints]
    exact = {n: i for i, n in enumerate(sub)}
    stripped: dict[str, int] = {}
    for i, n in enumerate(sub):
        stripped.setdefault(re.sub(r"[_.\d]+$", "", n), i)
    pairs = set()
    for i, n in enumerate(sub):
        if not _SIDE.search(n):
            continue
        other = _SIDE.sub(lambda m: _SWAP[m.group(0)], n)
        k = exact.get(other)
        if k is None:
            k = stripped.get(re.sub(r"[_.\d]+$", "", other))
        if k is not None and k != i:
            pairs.add((min(i, k), max(i, k)))
    return sorted(pairs)


def range_prior(
    rotations_xyzw: Sequence[np.ndarray],
    frame_xyzw: np.ndarray,
    names: Sequence[str],
    joints: np.ndarray,
    n_root: int,
    weight: float,
    root_weight: float,
    ref_rad: float = 0.35,
    floor_rad: float = 0.25,
) -> np.ndarray:
    """The prior of the module notes for the fitted ``joints`` and a root with ``n_root`` parameters.

    Parameters
    ----------
    rotations_xyzw, frame_xyzw, joints
        As :func:`joint_second_moments`.
    names : sequence of str
        Every node's name (for the left/right pairs).
    n_root : int
        Root parameters after the joints' (0 without the root).
    weight : float
        Cost (px² of mean line distance) per rad² about an axis the clips turn the joint ``ref_rad`` about.
    root_weight : float
        Cost per unit² of each root parameter.
    ref_rad, floor_rad : float
        The reference range and the least range any joint is given (radians).

    Returns
    -------
    (3K + n_root, 3K + n_root) float64
        ``Λ``, symmetric positive definite, block diagonal: a 3×3 block per fitted joint, then the root's.
    """
    js = np.asarray(joints, np.int64)
    K = len(js)
    S = joint_second_moments(rotations_xyzw, frame_xyzw, js) if K else np.zeros((0, 3, 3))
    var = np.einsum("kaa->ka", S).copy()
    for a, b in mirror_pairs(names, js):
        m = np.maximum(var[a], var[b])
        S[a] += np.diag(m - var[a])
        S[b] += np.diag(m - var[b])
        var[a] = var[b] = m
    n = 3 * K + int(n_root)
    L = np.zeros((n, n))
    if K:
        blocks = float(weight) * ref_rad**2 * np.linalg.inv(S + floor_rad**2 * np.eye(3))
        for j in range(K):  # K blocks of 3x3 (joints, not vertices)
            L[3 * j : 3 * j + 3, 3 * j : 3 * j + 3] = 0.5 * (blocks[j] + blocks[j].T)
    L[3 * K :, 3 * K :] = float(root_weight) * np.eye(int(n_root))
    return L


def displacement_blocks(T_world_node: np.ndarray, joints: np.ndarray, vertices: np.ndarray, member: np.ndarray,
                        height: float, rays: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """Per fitted joint, the 3×3 matrix giving the mean squared vertex displacement (as a squared fraction of
    ``height``) of a small local turn: ``uᵀ B_j u`` (module notes).

    Parameters
    ----------
    T_world_node : (J, 4, 4) float
        World transforms at the frame being fitted.
    joints : (K,) int
        Node indices of the fitted joints.
    vertices : (V, 3) float
        Skinned vertices at that frame (world).
    member : (K, V) bool
        Which vertices hang below each fitted joint.
    height : float
        The character's height (world units).
    rays : (V, 3) float, optional
        Unit view rays through the vertices: count only the displacement along them (depth, which the drawing
        cannot see): ``(A_j u) · (r_v × f_v)``, so the block is ``A_jᵀ Σ_v c_v c_vᵀ A_j`` with ``c_v = r_v × f_v``.

    Returns
    -------
    (K, 3, 3) float64
    """
    js = np.asarray(joints, np.int64)
    A = T_world_node[js, :3, :3]
    A = A / np.linalg.norm(A, axis=1, keepdims=True)  # rotation part (columns of unit length)
    o = T_world_node[js, :3, 3]
    m = member.astype(np.float64)
    # Σ_v |r|² I − r rᵀ with r = v − o, from the first and second moments of each part's vertices
    n = m.sum(axis=1)
    s1 = m @ vertices  # (K, 3)
    s2 = np.einsum("kv,va,vb->kab", m, vertices, vertices)
    rr = s2 - np.einsum("ka,kb->kab", s1, o) - np.einsum("ka,kb->kab", o, s1) + n[:, None, None] * \
        np.einsum("ka,kb->kab", o, o)  # fmt: skip
    inertia = np.einsum("kaa->k", rr)[:, None, None] * np.eye(3) - rr
    if rays is not None:  # c = v × f − o × f: moments of a = v × f and of f, per part
        f = np.asarray(rays, np.float64)
        a = np.cross(vertices, f)
        Saa = np.einsum("kv,va,vb->kab", m, a, a)
        Saf = np.einsum("kv,va,vb->kab", m, a, f)
        Sff = np.einsum("kv,va,vb->kab", m, f, f)
        Ox = np.zeros((len(o), 3, 3))  # [o]×
        Ox[:, 0, 1], Ox[:, 0, 2], Ox[:, 1, 2] = -o[:, 2], o[:, 1], -o[:, 0]
        Ox[:, 1, 0], Ox[:, 2, 0], Ox[:, 2, 1] = o[:, 2], -o[:, 1], o[:, 0]
        OxT = np.transpose(Ox, (0, 2, 1))
        inertia = Saa - Saf @ OxT - Ox @ np.transpose(Saf, (0, 2, 1)) + Ox @ Sff @ OxT
    B = np.einsum("kba,kbc,kcd->kad", A, inertia, A) / (len(vertices) * float(height) ** 2)
    return 0.5 * (B + np.transpose(B, (0, 2, 1)))
