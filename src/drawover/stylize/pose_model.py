"""The pose fit's model: posed mesh points and their analytic image Jacobian as functions of the fit parameters.

The parameters are ``x = (v_1, ..., v_K, r)``: a rotation vector ``v_j`` for each fitted joint, applied in the
joint's local frame after its clip rotation exactly as :mod:`~drawover.stylize.motion_edit` applies it
(``R_j = R0_j · Exp(v_j)``), and the root offset ``r`` in the coordinates of ``root_basis`` (three world axes, or
the camera's right and up axes: a move in the image plane at the character's depth, which a single drawing can
see; the world offset is ``root_basis @ r``).

**Vectorised FK and the analytic Jacobian.** Forward kinematics is one batched product per tree level
(:func:`~drawover.rig.fk.global_transforms`). For a point skinned as ``p = Σ_b w_b p_b``, ``p_b = M_b x̂`` (``M_b``
bone ``b``'s skinning matrix, ``x̂`` the bind position), perturb joint ``j``'s local rotation on the right,
``R0_j Exp(v_j) Exp(u)``. Let ``o_j`` be the joint's world origin and ``A_j`` the linear part of its world frame
without its own scale (``G_j`` with the columns divided by the joint's local scale). Every bone in the joint's
subtree moves rigidly with that frame, so

    ∂p_b/∂u = −A_j [q_bj]×,   q_bj = A_j⁻¹ (p_b − o_j),

which for a rotation (or uniform scale) ``A_j = s R_j`` is the familiar ``∂p_b/∂θ_axis = ω_world × (p_b − o_j)``
with ``ω_world = R_j u``. Bones outside the subtree do not move. Blending by the skin weights (and by the
barycentric weights of the mesh point) is linear, so with ``P_j = Σ_b w_b [b ∈ subtree(j)] (p_b − o_j)`` and
``Q_j = A_j⁻¹ P_j``, ``∂p/∂u = −A_j [Q_j]×``. For an image-space residual with world gradient ``g = (∂r/∂x_img)
(∂x_img/∂p)`` (the projection's Jacobian: ``f/z`` and ``f x/z²`` terms for a pinhole), ``∂r/∂u = Q_j × (A_jᵀ g)``,
a cross product for all points and joints at once. The rotation vector's own coordinates enter through the
right Jacobian of SO(3), ``Exp(v + δ) ≈ Exp(v) Exp(J_r(v) δ)``, ``J_r(v) = I − (1 − cos θ)/θ² [v]× +
(θ − sin θ)/θ³ [v]×²``, so ``∂r/∂v_j = (∂r/∂u) J_r(v_j)``. The root offset moves every bone under the root by
``r``: ``∂p/∂r = Σ_b w_b [b ∈ subtree(root)] I``. No finite differences, no per-joint Python objects. A point
only moves with the joints above its bones, so the normal equations ``JᵀWJ`` and ``JᵀWr`` are summed in one
compiled pass that touches, per residual, only those joints' columns (:meth:`PoseModel.normal_equations`):
about ten times faster than the dense products for a 26-joint character.

With a ``root_basis`` ``B`` (3×k) the root columns are those of the world offset times ``B`` (a linear change of
parameters): the kernel sums the three world columns and :meth:`PoseModel.normal_equations` maps them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from drawover.geometry.transforms import quat_multiply, rotvec_to_quat, trs_to_matrix
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics, global_transforms
from drawover.rig.skinning import morphed_positions, skin_positions
from drawover.stylize.motion_edit import PoseOffset, root_joint
from drawover.view.camera import Camera

__all__ = ["PoseModel"]


class PoseModel:
    """Posed mesh points and their analytic image Jacobian as functions of the fit parameters.

    The parameters are ``x = (v_1, ..., v_K, r)`` (``3K + k``, or ``3K`` without the root): a local rotation
    vector per fitted joint and the root offset in the ``k`` coordinates of ``root_basis``. See the module notes for
    the derivative.

    Parameters
    ----------
    character : Character
    clip : Clip
        The clip whose frame ``frame`` is the starting pose.
    frame : int
    camera : Camera
    joints : sequence of int
        Skeleton node indices of the fitted joints.
    root : bool
        Fit the root offset too.
    root_basis : (3, k) array, optional
        World directions the root may move along (columns; default the three world axes). The camera's right and
        up axes keep the root in the image plane.
    """

    def __init__(self, character: Character, clip: Clip, frame: int, camera: Camera, joints: Sequence[int],
                 root: bool = True, root_basis: np.ndarray | None = None) -> None:  # fmt: skip
        sk, mesh = character.skeleton, character.mesh
        self.character, self.camera = character, camera
        self._T_camera_world = camera.T_camera_world  # inverted once, not per evaluation
        self.skeleton, self.mesh = sk, mesh
        f = int(frame)
        self.rot0 = clip.rotation[f].copy()
        self.tra0 = clip.translation[f].copy()
        self.sca0 = clip.scale[f].copy()
        self.bind = np.ascontiguousarray(morphed_positions(mesh, clip.morph_weights[f : f + 1])[0])
        self._bi = np.ascontiguousarray(mesh.bone_index, np.int64)
        self._bw = np.ascontiguousarray(mesh.bone_weight, np.float64)
        self.js = np.asarray(joints, dtype=np.int64).reshape(-1)
        self.K = len(self.js)
        self.root = bool(root)
        self.root_basis = np.eye(3) if root_basis is None else np.asarray(root_basis, np.float64).reshape(3, -1)
        self.n_root = self.root_basis.shape[1] if self.root else 0
        self.n_params = 3 * self.K + self.n_root
        J = sk.n_nodes
        parents = sk.parents
        # desc[i, n]: node n is joint js[i] or below it (nodes are sorted parent-first)
        desc = np.zeros((self.K, J), bool)
        desc[np.arange(self.K), self.js] = True
        self.root_node = root_joint(sk)
        rdesc = np.zeros(J, bool)
        rdesc[self.root_node] = True
        for n in range(J):  # one pass over nodes, not vertices
            p = parents[n]
            if p >= 0:
                desc[:, n] |= desc[:, p]
                rdesc[n] |= rdesc[p]
        self.desc = desc  # (K, J): node n hangs below fitted joint k (or is it)
        self.bone_root = rdesc[mesh.bone_node]  # (B,)
        # for each bone, the fitted joints it hangs below (CSR), for the sparse normal equations
        bj, jj = np.nonzero(desc[:, mesh.bone_node].T)
        self.anc_start = np.concatenate([[0], np.cumsum(np.bincount(bj, minlength=len(mesh.bone_node)))])
        self.anc_joint = jj.astype(np.int64)
        G0 = forward_kinematics(sk, clip.frames(f))[0]
        p = parents[self.root_node]
        # world offset -> the root's parent frame, as pose_offset converts it (the parent never moves here)
        self.root_to_local = np.linalg.inv(G0[p, :3, :3]) if p >= 0 else np.eye(3)
        self.G0 = G0

    # ---- pose ---------------------------------------------------------------------------------------
    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``x -> (rotvecs (K, 3), world root offset (3,))``."""
        x = np.asarray(x, dtype=np.float64)
        v = x[: 3 * self.K].reshape(self.K, 3)
        r = self.root_basis @ x[3 * self.K :] if self.root else np.zeros(3)
        return v, r

    def pose(self, x: np.ndarray) -> np.ndarray:
        """World transforms of every node at parameters ``x``. ``-> (J, 4, 4)``."""
        v, r = self.split(x)
        rot = self.rot0.copy()
        if self.K:
            rot[self.js] = quat_multiply(self.rot0[self.js], rotvec_to_quat(v))
        tra = self.tra0.copy()
        if self.root:
            tra[self.root_node] += self.root_to_local @ r
        L = trs_to_matrix(tra, rot, self.sca0)
        return global_transforms(self.skeleton, L[None])[0]

    def vertices(self, G: np.ndarray) -> np.ndarray:
        """All skinned vertices at world transforms ``G``. ``-> (V, 3)``."""
        return skin_positions(self.mesh, G[None], self.bind)[0]

    def offset(self, x: np.ndarray) -> PoseOffset:
        """Dense :class:`PoseOffset` of parameters ``x`` (root offset in the root's parent frame)."""
        v, r = self.split(x)
        off = PoseOffset.zeros(self.skeleton.n_nodes)
        off.rotvec[self.js] = v
        if self.root:
            off.translation[self.root_node] += self.root_to_local @ r
        return off

    # ---- points and Jacobian ------------------------------------------------------------------------
    def points(self, G: np.ndarray, vertex: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Mesh points ``Σ bary · skinned vertex`` at world transforms ``G``. ``(N, 3), (N, 3) -> (N, 3)``."""
        out = np.empty((len(vertex), 3))
        _skinned_points(np.ascontiguousarray(vertex, np.int64), np.ascontiguousarray(bary, np.float64), self._bi,
                        self._bw, self._skin_matrices(G), self.bind, out)  # fmt: skip
        return out

    def _skin_matrices(self, G: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(G[self.mesh.bone_node] @ self.mesh.inverse_bind)

    def project_jacobian(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixels, depth and ``∂xy/∂p`` of world points with the full camera. ``-> (N,2), (N,), (N,2,3)``."""
        cam = self.camera
        T = self._T_camera_world
        R = T[:3, :3]
        pc = np.einsum("ab,nb->na", R, p) + T[:3, 3]
        z = -pc[:, 2]
        D = np.zeros((len(p), 2, 3))
        if cam.orthographic:
            X, Y = pc[:, 0], pc[:, 1]
            D[:, 0, 0] = cam.fx
            D[:, 1, 1] = -cam.fy
        else:
            iz = 1.0 / np.where(np.abs(z) > 1e-12, z, 1e-12)
            X, Y = pc[:, 0] * iz, pc[:, 1] * iz
            D[:, 0, 0] = cam.fx * iz
            D[:, 0, 2] = cam.fx * pc[:, 0] * iz * iz
            D[:, 1, 1] = -cam.fy * iz
            D[:, 1, 2] = -cam.fy * pc[:, 1] * iz * iz
        xy = np.stack([cam.cx + cam.fx * X, cam.cy - cam.fy * Y], axis=1)
        return xy, z, np.einsum("nab,bc->nac", D, R)

    def normal_equations(
        self, x: np.ndarray, G: np.ndarray, vertex: np.ndarray, bary: np.ndarray, g: np.ndarray, w: np.ndarray,
        r: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``Jᵀ diag(w) J`` and ``Jᵀ diag(w) r`` for residuals ``r`` with world gradients ``g`` at mesh points.

        Row ``n`` is ``∂r_n/∂v_j = (Q_j × A_jᵀ g_n) J_r(v_j)`` and ``∂r_n/∂r_root = w_root g_n`` (module notes);
        each point only touches the joints its bones hang below, so the sums cost ``O(N · (3a + 3)²)`` for
        ``a`` such joints instead of ``O(N · n_params²)``.

        Parameters
        ----------
        x : (n_params,) float
        G : (J, 4, 4) float
            ``self.pose(x)``.
        vertex, bary : (N, 3) int, (N, 3) float
            Mesh points (one per residual; repeat a point for each of its residuals).
        g : (N, 3) float
            World gradient of each residual.
        w, r : (N,) float
            Weight and value of each residual.

        Returns
        -------
        H : (n_params, n_params) float64
        b : (n_params,) float64
        """
        v, _ = self.split(x)
        A = np.ascontiguousarray(G[self.js, :3, :3] / self.sca0[self.js][:, None, :])
        Ainv = np.ascontiguousarray(np.linalg.inv(A)) if self.K else A
        Jr = np.ascontiguousarray(_right_jacobian(v))
        o = np.ascontiguousarray(G[self.js, :3, 3])
        n3 = 3 * self.K + (3 if self.root else 0)  # the kernel's columns: three world axes for the root
        H = np.zeros((n3, n3))
        b = np.zeros(n3)
        _normal_equations_kernel(
            np.ascontiguousarray(vertex, np.int64), np.ascontiguousarray(bary, np.float64), self._bi, self._bw,
            self._skin_matrices(G), self.bind, self.anc_start, self.anc_joint, self.bone_root, o, A, Ainv, Jr,
            np.ascontiguousarray(g, np.float64), np.ascontiguousarray(w, np.float64),
            np.ascontiguousarray(r, np.float64), self.root, H, b,
        )  # fmt: skip
        if self.root and not np.array_equal(self.root_basis, np.eye(3)):
            m, B = 3 * self.K, self.root_basis  # x_world_root = B x_root: map the root's rows and columns by B
            out = np.empty((self.n_params, self.n_params))
            out[:m, :m] = H[:m, :m]
            out[:m, m:] = np.einsum("ia,ak->ik", H[:m, m:], B)
            out[m:, :m] = out[:m, m:].T
            out[m:, m:] = np.einsum("ak,ab,bl->kl", B, H[m:, m:], B)
            H, b = out, np.concatenate([b[:m], B.T @ b[m:]])
        return H, b


@numba.njit(cache=True, inline="always")
def _affine(m, x0, x1, x2):
    """``m[:3, :3] · x + m[:3, 3]`` for a 4×4 matrix, as three scalars."""
    return (m[0, 0] * x0 + m[0, 1] * x1 + m[0, 2] * x2 + m[0, 3], m[1, 0] * x0 + m[1, 1] * x1 + m[1, 2] * x2 + m[1, 3],
            m[2, 0] * x0 + m[2, 1] * x1 + m[2, 2] * x2 + m[2, 3])  # fmt: skip


@numba.njit(cache=True)
def _skinned_points(vertex, bary, bi, bw, Mb, bind, out):  # pragma: no cover - compiled
    """``out[n] = Σ_c bary[n, c] Σ_k bw[v, k] Mb[bi[v, k]] · (bind[v], 1)`` with ``v = vertex[n, c]``."""
    nk = bi.shape[1]
    for n in range(vertex.shape[0]):
        x = 0.0
        y = 0.0
        z = 0.0
        for c in range(3):
            bc = bary[n, c]
            if bc == 0.0:
                continue
            vi = vertex[n, c]
            x0, x1, x2 = bind[vi, 0], bind[vi, 1], bind[vi, 2]
            for k in range(nk):
                wt = bw[vi, k] * bc
                if wt == 0.0:
                    continue
                p0, p1, p2 = _affine(Mb[bi[vi, k]], x0, x1, x2)
                x += wt * p0
                y += wt * p1
                z += wt * p2
        out[n, 0] = x
        out[n, 1] = y
        out[n, 2] = z


@numba.njit(cache=True)
def _normal_equations_kernel(vertex, bary, bi, bw, Mb, bind, anc_start, anc_joint, bone_root, o, A, Ainv, Jr, g, w,
                             r, root, H, b):  # pragma: no cover - compiled  # fmt: skip
    """Accumulate ``H += w J_nᵀ J_n`` and ``b += w r J_n`` over residuals, touching only each row's joints."""
    K = o.shape[0]
    nk = bi.shape[1]
    P = np.zeros((K, 3))
    act = np.zeros(K, np.bool_)
    cols = np.empty(3 * K + 3, np.int64)
    vals = np.empty(3 * K + 3)
    for n in range(vertex.shape[0]):
        wn = w[n]
        if wn == 0.0:
            continue
        wr = 0.0
        for c in range(3):
            bc = bary[n, c]
            if bc == 0.0:
                continue
            vi = vertex[n, c]
            x0, x1, x2 = bind[vi, 0], bind[vi, 1], bind[vi, 2]
            for k in range(nk):
                wt = bw[vi, k] * bc
                if wt == 0.0:
                    continue
                bb = bi[vi, k]
                p0, p1, p2 = _affine(Mb[bb], x0, x1, x2)
                for q in range(anc_start[bb], anc_start[bb + 1]):
                    j = anc_joint[q]
                    act[j] = True
                    P[j, 0] += wt * (p0 - o[j, 0])
                    P[j, 1] += wt * (p1 - o[j, 1])
                    P[j, 2] += wt * (p2 - o[j, 2])
                if bone_root[bb]:
                    wr += wt
        gx, gy, gz = g[n, 0], g[n, 1], g[n, 2]
        na = 0
        for j in range(K):
            if not act[j]:
                continue
            q0 = Ainv[j, 0, 0] * P[j, 0] + Ainv[j, 0, 1] * P[j, 1] + Ainv[j, 0, 2] * P[j, 2]
            q1 = Ainv[j, 1, 0] * P[j, 0] + Ainv[j, 1, 1] * P[j, 1] + Ainv[j, 1, 2] * P[j, 2]
            q2 = Ainv[j, 2, 0] * P[j, 0] + Ainv[j, 2, 1] * P[j, 1] + Ainv[j, 2, 2] * P[j, 2]
            a0 = A[j, 0, 0] * gx + A[j, 1, 0] * gy + A[j, 2, 0] * gz
            a1 = A[j, 0, 1] * gx + A[j, 1, 1] * gy + A[j, 2, 1] * gz
            a2 = A[j, 0, 2] * gx + A[j, 1, 2] * gy + A[j, 2, 2] * gz
            d0 = q1 * a2 - q2 * a1
            d1 = q2 * a0 - q0 * a2
            d2 = q0 * a1 - q1 * a0
            for e in range(3):
                cols[na] = 3 * j + e
                vals[na] = d0 * Jr[j, 0, e] + d1 * Jr[j, 1, e] + d2 * Jr[j, 2, e]
                na += 1
            act[j] = False
            P[j, 0] = 0.0
            P[j, 1] = 0.0
            P[j, 2] = 0.0
        if root:
            cols[na], vals[na] = 3 * K, wr * gx
            cols[na + 1], vals[na + 1] = 3 * K + 1, wr * gy
            cols[na + 2], vals[na + 2] = 3 * K + 2, wr * gz
            na += 3
        wrn = wn * r[n]
        for a in range(na):
            ca, va = cols[a], vals[a]
            b[ca] += wrn * va
            wva = wn * va
            for e in range(na):
                H[ca, cols[e]] += wva * vals[e]


def _right_jacobian(v: np.ndarray) -> np.ndarray:
    """Right Jacobian of SO(3): ``Exp(v + δ) ≈ Exp(v) Exp(J_r(v) δ)``. ``(K, 3) -> (K, 3, 3)``."""
    th = np.linalg.norm(v, axis=1)
    Kx = np.zeros((len(v), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    Kx[:, 1, 0], Kx[:, 2, 0], Kx[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    small = th < 1e-6
    ts = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    b = np.where(small, 1.0 / 6.0 - th**2 / 120.0, (ts - np.sin(ts)) / ts**3)
    return np.eye(3)[None] - a[:, None, None] * Kx + b[:, None, None] * (Kx @ Kx)
