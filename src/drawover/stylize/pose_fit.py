"""Automatic pose fit (the paper's "could be automated", §3.1): joint rotations that make R(te) match a drawing.

The unknowns are a rotation vector ``v_j`` for each fitted joint, applied in the joint's local frame after
its clip rotation exactly as :mod:`~drawover.stylize.motion_edit` applies it (``R_j = R0_j · Exp(v_j)``), and a
world-space root offset ``r`` (the shot's ``root_offset``). Together they are ``x = (v_1, ..., v_K, r)``.

**Residuals.** The visible silhouette, crease and boundary points of the posed mesh
(:func:`~drawover.view.silhouettes.extract_chains`) are mesh points (barycentric combinations of vertices), so
their image positions ``x_i(x)`` are a smooth function of the pose. Three kinds of residual, each robust:

- *line → ink*: ``d(x_i)``, the distance to the drawing's ink (:func:`scipy.ndimage.distance_transform_edt`
  of the ink mask), sampled bilinearly; its gradient ``∇d`` is sampled from the same (lightly blurred) map;
- *ink → line*: for a subsample of the ink's centre line, the distance to the nearest projected line point
  (a KD-tree, re-matched every step, as in ICP), so lines cannot shrink into ink-dense areas and drawn parts
  pull the mesh parts nearest them;
- *anchors*: the projected anchor mesh point minus its drawing position, weighted ``anchor_weight`` each.

Line and ink residuals are mean-normalised and weighted by a Cauchy loss through IRLS weights
``1 / (1 + (d / c)²)``. A Tikhonov prior ``prior · |v_j|²`` (px² per rad²) pulls towards no change, and a
weak one the root offset (measured in pixels at the character's depth).

**Coarse to fine, from three starts.** For each level ``s`` the lines are found on an image ``s`` times
smaller (so fewer, cheaper line points) and the distance map is the block minimum of the full-resolution one over
``s × s`` blocks, blurred by one block; the Cauchy scale grows with ``s``. A pose far from the drawing is thus
pulled by broad, smooth distances first and refined on sharp ones last. Residuals are always in
full-resolution pixels, projected with the full camera. Which coarse level leads to the right basin depends on
the pose (a limb swung far out needs a very coarse view; a body whose parts overlap is better served by a finer
one), so three coarse schedules run from the unedited pose — 1/8 then 1/4, 1/4 alone, 1/2 alone, for a
320×240 image. The two whose visible lines have the smallest symmetric chamfer to the ink (the second only
when within ``carry_ratio`` of the first) go on through the finer levels to full size, and the one closer to the
ink there is kept: a coarse view cannot tell two near basins apart (measured on the Fox with four anchors, the
start that led at 1/2 size ended 3.60 px from the ink and the runner-up 3.18 px, 1.74 against 1.25 px from the
true lines). The scales are of a 320×240 picture: at 640×480 each is doubled and the tail
runs 1/4, 1/2, 1 (the basin is a share of the picture, not a number of pixels; measured, absolute scales lost
the Fox's head and the Knight's arm at 640×480 that they found at 320×240).

**Solver.** Levenberg–Marquardt on the normal equations ``(JᵀWJ + Λ + μ diag) δ = −(JᵀWr + Λx)``, a step
accepted only where the robust cost falls (``μ`` shrinks on success, grows on failure). Visibility changes with
the pose, so each outer iteration re-rasterises and re-extracts the visible lines, then takes a few LM steps
with those mesh points fixed. Joint angles are clamped to ``max_angle``.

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

**Failing safely.** The result's residual is the mean distance from the visible lines of the fitted pose to the
ink's centre line. Above ``fail_px`` (default 0.6 % of the image diagonal, about 4.8 px at 640×480), or when the
lines explain less than ``min_explained`` of the ink, the fit reports ``converged=False`` with a "could not fit"
message naming the residual; so does a drawing without ink. A drawing of something else ends there instead of in a
contorted pose (the angle clamp bounds what the solver may try). A near-symmetric character can bend into a drawing
mirrored left to right, so the mirrored drawing is fitted too, from the unedited pose (whatever ``start`` says),
from the second coarse start alone and with at most ``mirror_outer`` outer iterations a finer level, but to full
size; when its residual is clearly lower (below ``mirror_ratio`` times the drawing's own) and it passes the
acceptance test itself, the drawing is refused as flipped. Compared at full size because half way the hatching and
the last pixels of a limb still decide: compared there, a mirrored drawing of CesiumMan could score as well as the
right one. On the benchmark's sweep (25 cases at 320×240, 25 at 640×480) the mirrored fit's residual over the fit's
own was at least 1.32 on the drawings as drawn and at most 0.82 on the mirrored ones.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numba
import numpy as np

from drawover.geometry.mesh import weld_by_position
from drawover.geometry.transforms import quat_multiply, rotvec_to_quat, trs_to_matrix
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics, global_transforms
from drawover.rig.skinning import morphed_positions
from drawover.stylize.motion_edit import PoseOffset, root_joint
from drawover.view.camera import Camera
from drawover.view.lines import line_topology
from drawover.view.raster import rasterize
from drawover.view.silhouettes import extract_chains

__all__ = ["PoseFit", "PoseModel", "fit_pose"]

_MAX_INK_POINTS = 2500  # ink centre-line samples per level (a grid subsample)
_MIN_LINE_POINTS = 8
_FIT_SPACING_PX = 2
_REFERENCE_DIAG_PX = 400.0  # the default schedules are in scales of a 320x240 image


@dataclass(frozen=True, eq=False)
class PoseFit:
    """The result of :func:`fit_pose`.

    Attributes
    ----------
    offset : PoseOffset
        Dense offsets (rotation vectors on the fitted joints, the root offset in the root's local
        translation), ready for :class:`~drawover.stylize.motion_edit.MotionEdit`.
    joints : dict of str to (3,) ndarray
        Fitted rotation vector (radians, local frame) of every fitted joint that moved.
    root_offset : (3,) ndarray
        World-space root offset (file units), as a shot's ``pose.root_offset``.
    residual_px_before, residual_px_after : float
        Mean distance (pixels) from the visible lines to the ink's centre line, at the unedited
        pose and at the fitted one (``inf`` for a drawing without ink).
    converged : bool
        False when the drawing could not be fitted (see ``message``); the offsets are then not to be used.
    message : str
        One line: what the fit reached, or why it could not fit.
    iterations : int
        LM steps taken over all levels.
    seconds : float
        Wall time of the fit.
    mirror_residual_px : float
        The residual of the fit to the drawing mirrored left to right (``nan`` when it was not checked); the
        drawing is refused as flipped when this is below ``mirror_ratio`` times ``residual_px_after``.
    """

    offset: PoseOffset
    joints: dict[str, np.ndarray]
    root_offset: np.ndarray
    residual_px_before: float
    residual_px_after: float
    converged: bool
    message: str
    iterations: int = 0
    seconds: float = 0.0
    history: tuple = field(default=(), repr=False)
    attempted: PoseOffset | None = field(default=None, repr=False)
    mirror_residual_px: float = float("nan")


class PoseModel:
    """Posed mesh points and their analytic image Jacobian as functions of the fit parameters.

    The parameters are ``x = (v_1, ..., v_K, r)`` (``3K + 3``, or ``3K`` without the root): a local rotation
    vector per fitted joint and a world root offset. See the module notes for the derivative.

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
    """

    def __init__(self, character: Character, clip: Clip, frame: int, camera: Camera, joints: Sequence[int],
                 root: bool = True) -> None:  # fmt: skip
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
        self.n_params = 3 * self.K + (3 if root else 0)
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
        """``x -> (rotvecs (K, 3), root offset (3,))``."""
        x = np.asarray(x, dtype=np.float64)
        v = x[: 3 * self.K].reshape(self.K, 3)
        r = x[3 * self.K :] if self.root else np.zeros(3)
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
        from drawover.rig.skinning import skin_positions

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
        H = np.zeros((self.n_params, self.n_params))
        b = np.zeros(self.n_params)
        _normal_equations_kernel(
            np.ascontiguousarray(vertex, np.int64), np.ascontiguousarray(bary, np.float64), self._bi, self._bw,
            self._skin_matrices(G), self.bind, self.anc_start, self.anc_joint, self.bone_root, o, A, Ainv, Jr,
            np.ascontiguousarray(g, np.float64), np.ascontiguousarray(w, np.float64),
            np.ascontiguousarray(r, np.float64), self.root, H, b,
        )  # fmt: skip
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


# --------------------------------------------------------------------------------------------------
# Distance maps
# --------------------------------------------------------------------------------------------------


class _DistanceMap:
    """Distance to ink at one level: block minimum of the full-resolution EDT over ``s × s``, blurred."""

    def __init__(self, edt: np.ndarray, s: int) -> None:
        from scipy.ndimage import gaussian_filter

        H, W = edt.shape
        Hs, Ws = -(-H // s), -(-W // s)
        pad = np.full((Hs * s, Ws * s), np.inf)
        pad[:H, :W] = edt
        pad[:H, W:] = edt[:, -1:]
        pad[H:, :] = pad[H - 1 : H, :]
        d = pad.reshape(Hs, s, Ws, s).min(axis=(1, 3))
        if s > 1:
            d = gaussian_filter(d, 1.0, mode="nearest")
        else:
            d = gaussian_filter(d, 0.5, mode="nearest")
        self.s = s
        self.d = d
        gy, gx = np.gradient(d)
        self.gx, self.gy = gx / s, gy / s  # per full-resolution pixel

    def sample(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (full-resolution px) and its gradient at full-resolution pixels. ``-> (N,), (N, 2)``."""
        s = self.s
        Hs, Ws = self.d.shape
        u = np.clip(xy[:, 0] / s - 0.5, 0.0, Ws - 1.0)
        w = np.clip(xy[:, 1] / s - 0.5, 0.0, Hs - 1.0)
        i0 = np.minimum(np.floor(w).astype(np.int64), Hs - 2) if Hs > 1 else np.zeros(len(w), np.int64)
        j0 = np.minimum(np.floor(u).astype(np.int64), Ws - 2) if Ws > 1 else np.zeros(len(u), np.int64)
        i1, j1 = np.minimum(i0 + 1, Hs - 1), np.minimum(j0 + 1, Ws - 1)
        fy, fx = w - i0, u - j0

        def bil(m):
            return (m[i0, j0] * (1 - fx) + m[i0, j1] * fx) * (1 - fy) + (m[i1, j0] * (1 - fx) + m[i1, j1] * fx) * fy

        return bil(self.d), np.stack([bil(self.gx), bil(self.gy)], axis=1)


# --------------------------------------------------------------------------------------------------
# The fit
# --------------------------------------------------------------------------------------------------


def _cauchy(r: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray]:
    """Cauchy loss ``ρ = c²/2 log(1 + (r/c)²)`` and its IRLS weight ``1/(1 + (r/c)²)``."""
    q = (r / c) ** 2
    return 0.5 * c * c * np.log1p(q), 1.0 / (1.0 + q)


def _ink_points(skel: np.ndarray, s: int) -> np.ndarray:
    """Centre-line pixels ``skel (H, W) bool``, one per ``s × s`` cell (at most about :data:`_MAX_INK_POINTS`)."""
    r, c = np.nonzero(skel)
    xy = np.stack([c + 0.5, r + 0.5], axis=1).astype(np.float64)
    if len(xy) == 0:
        return xy
    step = float(s)
    while True:
        cell = np.floor(xy / step).astype(np.int64)
        _, first = np.unique(cell[:, 0] * 1_000_003 + cell[:, 1], return_index=True)
        if len(first) <= _MAX_INK_POINTS:
            return xy[np.sort(first)]
        step *= 1.4


@dataclass
class _InkState:
    """A drawing's ink as the fit uses it: mask, centre line, distance to it, and centre-line samples."""

    mask: np.ndarray
    skeleton: np.ndarray
    edt: np.ndarray
    tree: object
    _points: dict

    @classmethod
    def of(cls, mask: np.ndarray, skeleton: np.ndarray) -> _InkState:
        from scipy.ndimage import distance_transform_edt
        from scipy.spatial import cKDTree

        ink = cls(mask, skeleton, distance_transform_edt(~skeleton), None, {})
        ink.tree = cKDTree(ink.points(1))
        return ink

    def points(self, s: int) -> np.ndarray:
        """Centre-line samples one per ``s × s`` cell (:func:`_ink_points`), cached."""
        if s not in self._points:
            self._points[s] = _ink_points(self.skeleton, s)
        return self._points[s]


@dataclass
class _Lines:
    """Visible line points as mesh points, their pixels where extracted, and the image offset of each from
    its flat support (a refined silhouette lies on the smooth patch, off the flat face; held fixed while the
    pose moves a little)."""

    vertex: np.ndarray
    bary: np.ndarray
    xy: np.ndarray
    offset: np.ndarray


@dataclass(frozen=True, eq=False)
class _Eval:
    """One evaluation of the fit's cost: the pose and projected points it was taken at, the residuals and their
    robust weights. An accepted LM step's evaluation gives the next normal equations without recomputing it."""

    cost: float
    x: np.ndarray
    G: np.ndarray
    allv: np.ndarray
    allb: np.ndarray
    xy: np.ndarray
    Dp: np.ndarray
    li: np.ndarray
    d: np.ndarray
    gd: np.ndarray
    w_f: np.ndarray
    dist_b: np.ndarray
    m: np.ndarray
    w_b: np.ndarray
    a_res: np.ndarray


def _schedules(levels, outer, W: int, H: int) -> tuple[list[list[tuple[int, int]]], list[tuple[int, int]]]:
    """Coarse-to-fine plans as ``(starts, tail)``: alternative coarse prefixes and the shared finer levels.

    Each is a list of ``(scale, outer iterations)``. The default, for a 320×240 image, tries three coarse starts
    (from 1/8 then 1/4, from 1/4, from 1/2), and the fit refines the two whose lines lie best on the ink at
    1/2 and full size; for larger images every coarse scale is multiplied by the nearest power of two of the
    size ratio (so the basin is the same share of the picture) and the tail gains the levels in between.
    """
    if levels is not None:
        lv = [int(s) for s in levels]
        out = list(outer) if outer is not None else [4] + [3] * (len(lv) - 1)
        plan = list(zip(lv, out, strict=False))
        return [plan[:-1]], plan[-1:]
    f = int(2 ** max(0, round(np.log2(np.hypot(W, H) / _REFERENCE_DIAG_PX))))
    tail = [(2**k, 3) for k in range(int(np.log2(2 * f)), -1, -1)]
    return [[(8 * f, 2), (4 * f, 4)], [(4 * f, 4)], [(2 * f, 4)]], tail


def fit_pose(
    character: Character,
    clip: Clip,
    frame: int,
    camera: Camera,
    drawing,
    *,
    anchors: Sequence = (),
    joints: Sequence[str] | None = None,
    root: bool = True,
    max_angle: float = np.radians(60.0),
    prior: float = 0.3,
    levels: Sequence[int] | None = None,
    anchor_weight: float = 1.0,
    ink_weight: float = 0.3,
    robust_px: float = 2.5,
    fail_px: float | None = None,
    steps: int = 4,
    outer: Sequence[int] | None = None,
    prior_growth: float = 4.0,
    min_explained: float = 0.5,
    start: Mapping[str, Sequence[float]] | None = None,
    check_mirror: bool = True,
    mirror_ratio: float = 0.9,
    mirror_outer: int = 2,
    carry: int = 2,
    carry_ratio: float = 1.5,
) -> PoseFit:
    """Fit joint rotation offsets (and a root offset) so that R(te)'s visible lines lie on the drawing's ink.

    Parameters
    ----------
    character : Character
    clip : Clip
        The clip to start from (with any other edits already applied); frame ``frame`` is the example frame.
    frame : int
    camera : Camera
        The camera the drawing was made from; the drawing is ``camera.height × camera.width``.
    drawing : Drawing or None
        A :class:`~drawover.io.drawing.Drawing` (its ``mask`` and ``skeleton`` are used) or anything with a
        boolean ``mask``; None or no ink gives a failed fit.
    anchors : sequence of Anchor
        Mesh points (vertex, or ``t`` along an edge) with drawing positions; heavily weighted residuals.
    joints : sequence of str, optional
        Names of the joints to fit; None: every skin joint.
    root : bool
        Also fit a world-space root offset.
    max_angle : float
        Largest rotation (radians) any fitted joint may turn.
    prior : float
        Tikhonov weight toward no change, in px² of mean line distance per rad² of each joint's offset.
    levels : sequence of int, optional
        Image down-scaling factors, coarse to fine, ending at 1 (one schedule). Default: three coarse starts
        (see the module notes), the best two of which go on to full size.
    anchor_weight : float
        Weight of each anchor's squared pixel error against the mean-normalised line terms.
    ink_weight : float
        Weight of the ink → line term against the line → ink term.
    robust_px : float
        Cauchy scale at the finest level (pixels); level ``s`` uses ``s`` times it.
    fail_px : float, optional
        Largest residual (symmetric chamfer, px) a fit may leave and still count as converged; default
        0.6 % of the image diagonal.
    steps : int
        LM steps per outer iteration (between line re-extractions).
    outer : sequence of int, optional
        Outer iterations per level of ``levels`` (default 4 at the coarsest, 3 at the others; the default
        schedules use 2 at 1/8, 4 at a start's own level and 3 in the tail).
    prior_growth : float
        The prior is ``prior_growth ** log2(s)`` times stronger at level ``s`` (a continuation: the coarse
        levels move the big joints, the fine ones the rest).
    min_explained : float
        Least fraction of the ink's centre line within ``2 robust_px`` of the fitted lines.
    start : mapping of joint name to rotation vector, optional
        Starting offsets (default none).
    carry : int
        How many of the best coarse starts are refined to full size (the best at full size is kept).
    carry_ratio : float
        A start beyond the first is refined only when its coarse chamfer is within this factor of the best's.
    check_mirror : bool
        Also fit the drawing mirrored left to right (a second fit from the unedited pose, one coarse start, to
        full size); when that fits clearly better (residual below ``mirror_ratio`` times the drawing's own), the
        drawing is taken for a mirrored one and refused.
    mirror_ratio : float
    mirror_outer : int
        Outer iterations per finer level of the mirrored fit (at most; it only needs to be near its end to
        compare).

    Returns
    -------
    PoseFit
    """
    from scipy.spatial import cKDTree

    t_start = time.perf_counter()
    sk, mesh = character.skeleton, character.mesh
    if joints is None:
        js = sk.joint_indices
    else:
        js = np.array([sk.index(n) for n in joints], dtype=np.int64)
    model = PoseModel(character, clip, frame, camera, js, root=root)
    n = model.n_params
    x = np.zeros(n)
    for name, rv in (start or {}).items():
        i = int(np.flatnonzero(model.js == sk.index(name))[0])
        x[3 * i : 3 * i + 3] = rv
    H, W = camera.height, camera.width
    diag = float(np.hypot(W, H))
    fail = 0.006 * diag if fail_px is None else float(fail_px)
    zero = PoseFit(PoseOffset.zeros(sk.n_nodes), {}, np.zeros(3), np.inf, np.inf, False, "", 0, 0.0)

    def failed(msg: str, before: float = np.inf, after: float = np.inf) -> PoseFit:
        return PoseFit(zero.offset, {}, np.zeros(3), before, after, False, msg, 0, time.perf_counter() - t_start)

    mask = None if drawing is None else np.asarray(drawing.mask, bool)
    if mask is None or not mask.any():
        return failed("could not fit the pose: the drawing has no ink (residual inf px)")
    if mask.shape != (H, W):
        return failed(f"could not fit the pose: the drawing is {mask.shape[1]}x{mask.shape[0]}, the camera "
                      f"{W}x{H}")  # fmt: skip

    skel = getattr(drawing, "skeleton", None)
    if skel is None or not np.any(skel):
        from skimage.morphology import skeletonize

        skel = skeletonize(mask)
    skel = np.asarray(skel, bool)
    ink = _InkState.of(mask, skel)
    weld = weld_by_position(mesh.positions)
    topo = line_topology(mesh.positions, mesh.faces, weld)
    faces = mesh.faces

    # anchors as mesh points
    if anchors:
        from drawover.stylize.correspond import anchor_mesh_points

        av, ab = anchor_mesh_points(list(anchors))
        axy = np.array([a.xy for a in anchors], dtype=np.float64).reshape(-1, 2)
    else:
        av, ab, axy = np.zeros((0, 3), np.int64), np.zeros((0, 3)), np.zeros((0, 2))
    n_anchor = len(axy)

    # prior: rotations in px² per rad²; the root offset in pixels at the character's depth (10 px costs 1 px²)
    depth0 = float(np.median(camera.project(model.vertices(model.G0)[:: max(1, mesh.n_vertices // 500)])[1]))
    px_per_unit = camera.fx / max(depth0, 1e-9) if not camera.orthographic else camera.fx
    lam0 = np.full(n, float(prior))
    if root:
        lam0[3 * model.K :] = (0.1 * px_per_unit) ** 2

    def lines_at(xv: np.ndarray, s: int, spacing_px: float = 1.0) -> _Lines:
        G = model.pose(xv)
        V = model.vertices(G)
        cam_s = camera if s == 1 else camera.with_size(max(1, -(-W // s)), max(1, -(-H // s)))
        buf = rasterize(cam_s, V, faces, barycentrics=False)
        ch = extract_chains(cam_s, V, faces, buf, topology=topo, spacing_px=spacing_px, refine=None if s == 1 else 1)
        offset = np.zeros((len(ch.vertex), 2))
        if getattr(ch, "lift", None) is not None and len(ch.vertex):
            offset = ch.xy - cam_s.project(np.einsum("pk,pkc->pc", ch.bary, V[ch.vertex]))[0]
        return _Lines(ch.vertex, ch.bary, ch.xy * s, offset * s)

    def measure(xv: np.ndarray, ink: _InkState) -> tuple[float, float, float]:
        """Mean distance of the visible lines to the ink's centre line, the fraction of ink they explain, and
        the symmetric mean chamfer."""
        ln = lines_at(xv, 1)
        if len(ln.vertex) < _MIN_LINE_POINTS:
            return np.inf, 0.0, np.inf
        xy = ln.xy  # visible lines are in front of the camera
        d_f, _ = ink.tree.query(xy)
        d_b, _ = cKDTree(xy).query(ink.points(1))
        return float(d_f.mean()), float(np.mean(d_b <= explain_px)), 0.5 * float(d_f.mean() + d_b.mean())

    explain_px = 2.0 * robust_px
    before, _, _ = measure(x, ink)
    if not np.isfinite(before):
        return failed("could not fit the pose: no visible lines of the character at this frame")

    def evaluate(xv, ln: _Lines, dmap: _DistanceMap, ink_xy: np.ndarray, c: float, lam) -> _Eval | None:
        """Robust cost at ``xv`` with the line points ``ln`` held, and what :func:`normal` needs (None when
        too few line points are in front of the camera)."""
        G = model.pose(xv)
        allv = np.concatenate([ln.vertex, av]) if n_anchor else ln.vertex
        allb = np.concatenate([ln.bary, ab]) if n_anchor else ln.bary
        p = model.points(G, allv, allb)
        xy, z, Dp = model.project_jacobian(p)
        nl = len(ln.vertex)
        xy[:nl] += ln.offset
        li = np.flatnonzero(z[:nl] > 0)
        if len(li) < _MIN_LINE_POINTS:
            return None
        d, gd = dmap.sample(xy[li])
        rho_f, w_f = _cauchy(d, c)
        cost = rho_f.mean()
        # ink -> nearest line point
        dist_b, nb = cKDTree(xy[li]).query(ink_xy)
        rho_b, w_b = _cauchy(dist_b, c)
        cost += ink_weight * rho_b.mean()
        a_res = xy[nl:] - axy if n_anchor else np.zeros((0, 2))
        cost += anchor_weight * float(np.sum(a_res**2))
        cost += 0.5 * float(np.sum(lam * xv * xv))
        return _Eval(float(cost), xv, G, allv, allb, xy, Dp, li, d, gd, w_f, dist_b, li[nb], w_b, a_res)

    def normal(e: _Eval, ink_xy: np.ndarray, lam) -> tuple[np.ndarray, np.ndarray]:
        """The normal equations ``(H, g)`` of the robust cost at an evaluation, its IRLS weights held."""
        # one residual per row: line -> ink (r = d, pixel gradient ∇d), ink -> its nearest line point
        # (r = distance, gradient the unit vector), and each anchor's x and y
        nl, li, m = len(e.xy) - n_anchor, e.li, e.m
        u = (e.xy[m] - ink_xy) / np.maximum(e.dist_b, 1e-9)[:, None]
        ia = np.repeat(np.arange(nl, nl + n_anchor), 2)
        rows = np.concatenate([li, m, ia])
        g = np.concatenate([np.einsum("na,nab->nb", e.gd, e.Dp[li]), np.einsum("na,nab->nb", u, e.Dp[m]),
                            e.Dp[nl:].reshape(-1, 3)])  # fmt: skip
        w = np.concatenate([e.w_f / len(li), ink_weight * e.w_b / len(ink_xy),
                            np.full(2 * n_anchor, 2.0 * anchor_weight)])  # fmt: skip
        r = np.concatenate([e.d, e.dist_b, e.a_res.reshape(-1)])
        Hm, gv = model.normal_equations(e.x, e.G, e.allv[rows], e.allb[rows], g, w, r)
        Hm += np.diag(lam)
        gv += lam * e.x
        return Hm, gv

    def clamp(xv: np.ndarray) -> np.ndarray:
        if model.K == 0:
            return xv
        v = xv[: 3 * model.K].reshape(-1, 3)
        ang = np.linalg.norm(v, axis=1)
        scale = np.where(ang > max_angle, max_angle / np.maximum(ang, 1e-12), 1.0)
        out = xv.copy()
        out[: 3 * model.K] = (v * scale[:, None]).reshape(-1)
        return out

    def descend(xv: np.ndarray, schedule: Sequence[tuple[int, int]], mu: float, ink: _InkState):
        """LM over the levels of ``schedule`` ((scale, outer iterations) pairs), coarse to fine."""
        n_steps, hist = 0, []
        for s, n_outer in schedule:
            lam = lam0 * (prior_growth ** np.log2(s))
            dmap = _DistanceMap(ink.edt, s)
            # line and ink samples no closer than _FIT_SPACING_PX full-resolution pixels
            ink_xy = ink.points(max(s, _FIT_SPACING_PX))
            c = robust_px * s
            for _ in range(int(n_outer)):
                ln = lines_at(xv, s, max(1.0, _FIT_SPACING_PX / s))
                if len(ln.vertex) < _MIN_LINE_POINTS:
                    break
                ev = evaluate(xv, ln, dmap, ink_xy, c, lam)
                if ev is None:
                    break
                start_cost = cost = ev.cost
                for _ in range(int(steps)):
                    Hm, gv = normal(ev, ink_xy, lam)
                    D = np.diag(Hm).copy()
                    accepted = False
                    for _ in range(6):
                        try:
                            delta = np.linalg.solve(Hm + mu * np.diag(np.maximum(D, 1e-9)), -gv)
                        except np.linalg.LinAlgError:
                            mu *= 10.0
                            continue
                        ev_new = evaluate(clamp(xv + delta), ln, dmap, ink_xy, c, lam)
                        n_steps += 1
                        if ev_new is not None and ev_new.cost < cost:
                            ev, xv, cost = ev_new, ev_new.x, ev_new.cost
                            mu = max(mu / 3.0, 1e-7)
                            accepted = True
                            break
                        mu *= 4.0
                    if not accepted:
                        break
                hist.append((s, start_cost, cost))
                if start_cost - cost < 1e-4 * max(start_cost, 1e-9):
                    break
        return xv, n_steps, hist, mu

    starts, tail = _schedules(levels, outer, W, H)
    mirror_tail = [(s, min(int(n_outer), int(mirror_outer))) for s, n_outer in tail]

    def solve(ink: _InkState, x_start: np.ndarray, one_start: bool = False):
        """Fit to ``ink`` from ``x_start``: every coarse start (or, with ``one_start``, one
        alone, the second of the default three, and ``mirror_outer`` iterations a level after it), the
        ``carry`` best by symmetric chamfer through the finer levels to full size, the best of those at the
        end (one that passes the acceptance test before one that does not, then the smaller symmetric
        chamfer).

        Returns the parameters, :func:`measure` at the end, the steps taken in all, and the history of the coarse
        starts and of the kept refinement.
        """
        n_steps, history, found = 0, [], []
        for plan in [starts[min(1, len(starts) - 1)]] if one_start else starts:
            xc, k, hist, mu_c = descend(x_start, plan, 1e-2, ink)
            n_steps += k
            history += hist
            score = measure(xc, ink)[2] if len(starts) > 1 and not one_start else 0.0
            found.append((score, xc, mu_c))
        found.sort(key=lambda f: f[0])
        best = None
        for score, xc, mu_c in found[: max(1, int(carry))]:
            if best is not None and not score <= carry_ratio * found[0][0]:
                break
            xc, k, hist, _ = descend(xc, mirror_tail if one_start else tail, mu_c, ink)
            n_steps += k
            end = measure(xc, ink)
            rank = (not (end[0] <= fail and end[1] >= min_explained), end[2])
            if best is None or rank < best[0]:
                best = (rank, end, xc, hist)
        _, end, xs, hist = best
        history += hist
        return xs, end, n_steps, history

    x, (after, explained, _), n_steps, history = solve(ink, x)
    v, r = model.split(x)
    names = sk.names
    fitted = {names[j]: v[i].copy() for i, j in enumerate(model.js) if np.any(np.abs(v[i]) > 1e-9)}
    seconds = time.perf_counter() - t_start
    big = [f"{names[j]} {np.degrees(np.linalg.norm(v[i])):.0f}°" for i, j in enumerate(model.js)
           if np.linalg.norm(v[i]) > np.radians(5)]  # fmt: skip
    if not (after <= fail and explained >= min_explained):
        why = (f"the residual is {after:.2f} px after the fit ({before:.2f} px before; at most {fail:.2f} px counts "
               "as a fit)" if not after <= fail else
               f"the residual is {after:.2f} px but the lines explain only {100 * explained:.0f} % of the ink "
               f"(at least {100 * min_explained:.0f} % needed)")  # fmt: skip
        msg = (f"could not fit the pose to the drawing: {why}; check that the drawing shows this character at "
               "this frame from the shot's camera, or place anchors")  # fmt: skip
        return PoseFit(
            zero.offset,
            {},
            np.zeros(3),
            before,
            after,
            False,
            msg,
            n_steps,
            seconds,
            tuple(history),
            attempted=model.offset(x),
        )
    if check_mirror:
        # the drawing mirrored left to right, fitted from the unedited pose (not from ``start``, which may be near
        # the drawn pose) to full size, one coarse start: a clearly better match that itself passes the acceptance
        # test means the drawing is flipped (a near-symmetric character can otherwise bend into it)
        flipped = _InkState.of(mask[:, ::-1].copy(), skel[:, ::-1].copy())
        _, (alt, alt_explained, _), k, _ = solve(flipped, np.zeros(n), one_start=True)
        n_steps += k
        if alt < mirror_ratio * after and alt_explained >= min_explained:
            msg = (f"could not fit the pose to the drawing: it matches the character better mirrored left to right "
                   f"(residual {alt:.2f} px mirrored, {after:.2f} px as drawn); check that the drawing is "
                   "not flipped")  # fmt: skip
            return PoseFit(zero.offset, {}, np.zeros(3), before, after, False, msg, n_steps,
                           time.perf_counter() - t_start, tuple(history), attempted=model.offset(x),
                           mirror_residual_px=alt)  # fmt: skip
        seconds = time.perf_counter() - t_start
    msg = (f"fitted {len(fitted)} joint(s) in {n_steps} steps: residual {before:.2f} px -> {after:.2f} px, "
           f"{100 * explained:.0f} % of the ink explained"
           + (f" ({', '.join(big)})" if big else ""))  # fmt: skip
    return PoseFit(model.offset(x), fitted, r.copy(), before, after, True, msg, n_steps, seconds, tuple(history),
                   mirror_residual_px=alt if check_mirror else float("nan"))  # fmt: skip
