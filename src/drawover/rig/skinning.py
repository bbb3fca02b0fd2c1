"""Linear blend skinning with morph targets, vectorised over frames and vertices."""

from __future__ import annotations

import numba
import numpy as np

from drawover.rig.character import SkinnedMesh


def skinning_matrices(mesh: SkinnedMesh, T_world_node: np.ndarray) -> np.ndarray:
    """Per-bone skinning matrices ``M_b = G[bone_node[b]] @ inverse_bind[b]``.

    ``T_world_node (T, J, 4, 4) -> (T, B, 4, 4)`` float64.
    """
    return T_world_node[:, mesh.bone_node] @ mesh.inverse_bind


def blended_matrices(mesh: SkinnedMesh, M_bone: np.ndarray) -> np.ndarray:
    """Per-vertex blend ``S_j = sum_k w_jk M_{b_jk}`` (top 3 rows). ``(T, B, 4, 4) -> (T, V, 3, 4)``."""
    S = np.zeros((M_bone.shape[0], mesh.n_vertices, 3, 4))
    for k in range(mesh.bone_index.shape[1]):  # K <= 4 influences (more for odd files)
        S += mesh.bone_weight[None, :, k, None, None] * M_bone[:, mesh.bone_index[:, k], :3, :]
    return S


def morphed_positions(mesh: SkinnedMesh, morph_weights: np.ndarray | None) -> np.ndarray:
    """Bind positions with morph targets applied. ``(T, M) -> (T, V, 3)`` (``(1, V, 3)`` if None)."""
    base = mesh.positions[None]
    if morph_weights is None or mesh.n_morph == 0:
        return base
    w = np.asarray(morph_weights, dtype=np.float64)
    return base + np.einsum("tm,mvc->tvc", w, mesh.morph_positions)


def skin_vertices(
    mesh: SkinnedMesh,
    T_world_node: np.ndarray,
    morph_weights: np.ndarray | None = None,
) -> np.ndarray:
    """World positions of the skinned, morphed mesh.

    Parameters
    ----------
    mesh : SkinnedMesh
    T_world_node : (T, J, 4, 4) float
        Node world transforms from forward kinematics.
    morph_weights : (T, M) float, optional

    Returns
    -------
    (T, V, 3) float64, world space.
    """
    return skin_positions(mesh, T_world_node, morphed_positions(mesh, morph_weights))


def skin_positions(
    mesh: SkinnedMesh,
    T_world_node: np.ndarray,
    positions: np.ndarray,
    offsets: np.ndarray | None = None,
    alpha: np.ndarray | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Linear blend skinning of explicit bind-space positions, optionally plus weighted offsets.

    Skins ``positions[t] + sum_k alpha[t, k] * offsets[k]`` for every frame without building that
    ``(T, V, 3)`` array (the stylized animation: morph-target offsets weighted per frame).

    Parameters
    ----------
    mesh : SkinnedMesh
        Supplies the skin (bones, weights, inverse bind matrices).
    T_world_node : (T, J, 4, 4) float
    positions : (V, 3), (1, V, 3) or (T, V, 3) float
        Bind-space positions to skin (e.g. with morph targets applied).
    offsets : (K, V, 3) float, optional
        Bind-space offsets.
    alpha : (T, K) float, optional
        Their weight at each frame (required with ``offsets``).
    out : (T, V, 3) float64, optional
        Where to write the result (C-contiguous rows, e.g. a slice of frames of a baked array), so that
        baking many frames writes each vertex once instead of filling a temporary and copying it.

    Returns
    -------
    (T, V, 3) float64
        ``out`` when given.
    """
    M = np.ascontiguousarray(skinning_matrices(mesh, np.asarray(T_world_node, dtype=np.float64)))
    p = np.asarray(positions, dtype=np.float64)
    p = np.ascontiguousarray(p[None] if p.ndim == 2 else p)
    if p.shape[0] not in (1, M.shape[0]) or p.shape[1:] != (mesh.n_vertices, 3):
        raise ValueError(f"positions must be (V, 3), (1, V, 3) or (T, V, 3) with V={mesh.n_vertices}, got {p.shape}")
    if offsets is None:
        d = np.zeros((0, mesh.n_vertices, 3))
        a = np.zeros((M.shape[0], 0))
    else:
        d = np.ascontiguousarray(offsets, dtype=np.float64)
        a = np.ascontiguousarray(alpha, dtype=np.float64)
        if d.shape[1:] != (mesh.n_vertices, 3) or a.shape != (M.shape[0], d.shape[0]):
            raise ValueError(f"offsets (K, V, 3) and alpha (T, K) do not match: {d.shape}, {a.shape}")
    shape = (M.shape[0], mesh.n_vertices, 3)
    if out is None:
        out = np.empty(shape)
    elif out.shape != shape or out.dtype != np.float64 or not out.flags.c_contiguous or not out.flags.writeable:
        raise ValueError(f"out must be a writeable, C-contiguous float64 array of shape {shape}, got {out.dtype} "
                         f"{out.shape}{'' if out.flags.c_contiguous else ', not contiguous'}"
                         f"{'' if out.flags.writeable else ', read-only'}")  # fmt: skip
    # tasks: blocks of vertices x runs of frames, enough of them to keep every thread busy on small meshes
    n_blocks = -(-mesh.n_vertices // _LBS_BLOCK)
    runs = max(1, min(shape[0], -(-4 * numba.get_num_threads() // max(n_blocks, 1))))
    _lbs_kernel(M, np.ascontiguousarray(mesh.bone_index), np.ascontiguousarray(mesh.bone_weight, np.float64), p, d, a,
                out, -(-shape[0] // runs))  # fmt: skip
    return out


_LBS_BLOCK = 512  # vertices per task: their weights, indices and bind positions stay in cache over the frames


@numba.njit(cache=True, fastmath={"contract"})  # fused multiply-adds; NaN/inf kept
def _lbs_kernel(M, idx, w, P, D, A, out, frames_per_task):  # pragma: no cover - compiled
    """``out[t, v] = sum_k w[v, k] M[t, idx[v, k]] @ (P[t or 0, v] + sum_e A[t, e] D[e, v], 1)``.

    No blended matrix and no per-frame bind array is ever stored. A task is a block of vertices over a run
    of ``frames_per_task`` frames, so a vertex's inputs are read from memory once per run, not once per frame.
    """
    T, V = out.shape[0], out.shape[1]
    K = idx.shape[1]
    E = D.shape[0]
    one_pose = P.shape[0] == 1
    n_blocks = (V + _LBS_BLOCK - 1) // _LBS_BLOCK
    n_runs = (T + frames_per_task - 1) // frames_per_task
    for task in numba.prange(n_blocks * n_runs):
        blk = task % n_blocks
        v0 = blk * _LBS_BLOCK
        v1 = min(V, v0 + _LBS_BLOCK)
        t0 = (task // n_blocks) * frames_per_task
        for t in range(t0, min(T, t0 + frames_per_task)):
            pt = 0 if one_pose else t
            for v in range(v0, v1):
                px, py, pz = P[pt, v, 0], P[pt, v, 1], P[pt, v, 2]
                for e in range(E):
                    a = A[t, e]
                    if a != 0.0:
                        px += a * D[e, v, 0]
                        py += a * D[e, v, 1]
                        pz += a * D[e, v, 2]
                x = 0.0
                y = 0.0
                z = 0.0
                for k in range(K):
                    wk = w[v, k]
                    if wk == 0.0:
                        continue
                    m = M[t, idx[v, k]]
                    x += wk * (m[0, 0] * px + m[0, 1] * py + m[0, 2] * pz + m[0, 3])
                    y += wk * (m[1, 0] * px + m[1, 1] * py + m[1, 2] * pz + m[1, 3])
                    z += wk * (m[2, 0] * px + m[2, 1] * py + m[2, 2] * pz + m[2, 3])
                out[t, v, 0] = x
                out[t, v, 1] = y
                out[t, v, 2] = z


def skin_normals(mesh: SkinnedMesh, T_world_node: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """World unit normals: the inverse transpose of each vertex's blended matrix. ``(V, 3) -> (T, V, 3)``.

    The inverse transpose is taken as the cofactor matrix times the sign of the determinant: the same direction
    where the matrix is invertible, and still defined where it is not (a part hidden with a scale of 0, two
    bones blended half and half across 180°), where it leaves the normal the surface still has, or zero.
    """
    S = blended_matrices(mesh, skinning_matrices(mesh, T_world_node))[..., :3]
    a, b, c = S[..., :, 0], S[..., :, 1], S[..., :, 2]  # the columns: cof(S) has columns b×c, c×a, a×b
    bc, ca, ab = np.cross(b, c), np.cross(c, a), np.cross(a, b)
    nrm = np.asarray(normals, dtype=np.float64)
    n = nrm[:, 0, None] * bc + nrm[:, 1, None] * ca + nrm[:, 2, None] * ab
    n *= np.where(np.einsum("...i,...i->...", a, bc) < 0, -1.0, 1.0)[..., None]  # a mirroring matrix: keep the side
    # a nearly collapsed part has a tiny cofactor: still a direction; only an exact zero stays zero
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), np.finfo(np.float64).tiny)


def pose_clip(character, clip, frames: np.ndarray | slice | None = None) -> np.ndarray:
    """World vertex positions of ``character`` posed by ``clip``.

    Parameters
    ----------
    character : drawover.rig.character.Character
    clip : drawover.rig.clip.Clip
    frames : slice or (T',) int, optional
        Frames of the clip to pose (default all).

    Returns
    -------
    (T', V, 3) float64
    """
    from drawover.rig.fk import forward_kinematics

    sub = clip if frames is None else clip.frames(frames)
    G = forward_kinematics(character.skeleton, sub)
    return skin_vertices(character.mesh, G, sub.morph_weights)
