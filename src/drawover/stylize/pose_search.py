"""Other poses than the local fit: the depth-mirrored limbs a single view cannot tell apart, and a global search for
a limb whose drawn ink no line reaches.

**Depth flips.** A limb seen along the view ray has (nearly) the same outline whether it points toward the camera or
away from it. For a fitted joint whose limb — the skinned vertices that hang below it, through their heaviest bone —
leans along the ray through the joint (``|d̂ · r̂| ≥ sin(min_lean)``, ``d`` from the joint's origin to the limb's
centroid), the alternative reflects the limb's direction about the plane through the joint perpendicular to the ray,
``d' = d − 2 (d · r̂) r̂``, by the shortest world rotation ``R_w`` from ``d`` to ``d'`` about the joint. In the
joint's local offset (the fit's parameters, ``R_local = R0 Exp(v)`` under a parent whose world rotation is ``A_p``):
``Exp(v') = R0ᵀ A_pᵀ R_w A_p R0 Exp(v)``; the joints below keep their offsets, so the limb turns rigidly.
:func:`~.pose_fit.fit_pose` refines each flip a little and ranks those that explain the drawing as well by the prior
(:mod:`~.pose_prior`): the one nearer the capture wins, the others are returned as alternatives.

**Direction search.** The local fit cannot reach a limb drawn far from where it is (an arm raised 90°: no line is
near its ink, so nothing pulls it there). For a stroke the fit leaves unexplained (:mod:`~.pose_parts`), the limbs
whose joint projects nearest to it are swung, rigidly about their joint, through directions spread evenly over the
sphere (a Fibonacci lattice, about ``step_deg`` apart). Each direction is scored in the image, without rendering:
the mean distance (capped) from the limb's projected vertices to the ink plus the mean distance from the stroke's
pixels to the projected limb. The best direction becomes a start for the local fit, which keeps it only if the
result lies closer to the drawing.

**Shift search.** A drawing that moves the whole character (drawn higher, or a step to the side) leaves most lines
far from their ink, where the robust cost is flat and the root's prior wins: the local fit turns joints instead. The
unedited lines are slid over the image on a grid of shifts ``d`` (coarse, then finer round the best) and each shift
scored by the capped symmetric chamfer ``mean_p min(D_ink(p + d), cap) + mean_q min(D_lines(q − d), cap)``, both
terms read from a distance transform taken once (``D_lines`` of the unedited lines' pixels). The best shift becomes
the root's start (:func:`~.pose_stages.shift_start`) when it clearly beats no shift.
"""

from __future__ import annotations

import numpy as np

from drawover.geometry.transforms import matrix_to_quat, quat_to_matrix, quat_to_rotvec, rotvec_to_matrix

__all__ = ["depth_flips", "direction_search", "limb_geometry", "shift_search", "turn_limb"]


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest rotations taking unit vectors ``a`` to ``b``. ``(N, 3), (N, 3) -> (N, 3, 3)``."""
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=1)
    c = np.clip(np.einsum("na,na->n", a, b), -1.0, 1.0)
    ang = np.arctan2(s, c)
    # antiparallel: any axis perpendicular to a
    perp = np.cross(a, np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    axis = np.where((s < 1e-9)[:, None], perp, axis)
    axis /= np.maximum(np.linalg.norm(axis, axis=1), 1e-12)[:, None]
    return rotvec_to_matrix(axis * ang[:, None])


def limb_geometry(model, x: np.ndarray, vertex_node: np.ndarray):
    """For each fitted joint: its world origin, its limb's vertices (by heaviest bone) and their centroid.

    Returns
    -------
    G : (J, 4, 4) world transforms at ``x``
    V : (V, 3) skinned vertices
    member : (K, V) bool
        Vertex hangs below fitted joint ``k``.
    origin, centroid : (K, 3) float
    """
    G = model.pose(x)
    V = model.vertices(G)
    member = model.desc[:, vertex_node]
    count = member.sum(axis=1)
    centroid = (member.astype(np.float64) @ V) / np.maximum(count, 1)[:, None]
    return G, V, member, G[model.js, :3, 3], centroid


def turn_limb(model, x: np.ndarray, G: np.ndarray, k: int, R_world: np.ndarray) -> np.ndarray:
    """Parameters with fitted joint ``k``'s world rotation turned by ``R_world (3, 3)`` about its origin."""
    j = int(model.js[k])
    p = int(model.skeleton.parents[j])
    Ap = G[p, :3, :3] / np.linalg.norm(G[p, :3, :3], axis=0) if p >= 0 else np.eye(3)
    R0 = quat_to_matrix(model.rot0[j][None])[0]
    v = x[3 * k : 3 * k + 3]
    E = R0.T @ Ap.T @ R_world @ Ap @ R0 @ rotvec_to_matrix(v[None])[0]
    out = x.copy()
    out[3 * k : 3 * k + 3] = quat_to_rotvec(matrix_to_quat(E[None]))[0]
    return out


def _rays(camera, points: np.ndarray) -> np.ndarray:
    """Unit view rays through world ``points (N, 3)``. ``-> (N, 3)``."""
    if camera.orthographic:
        return np.broadcast_to(camera.forward, points.shape).copy()
    r = points - camera.eye
    return r / np.maximum(np.linalg.norm(r, axis=1), 1e-12)[:, None]


def depth_flips(model, x: np.ndarray, vertex_node: np.ndarray, min_lean_deg: float = 25.0, max_flips: int = 3,
                max_share: float = 0.4, min_vertices: int = 20,
                only: np.ndarray | None = None) -> list[tuple[int, np.ndarray]]:  # fmt: skip
    """The depth-mirrored alternatives of the module notes: ``[(k, x')]`` for up to ``max_flips`` fitted joints
    whose limb leans most along the view ray (weighted by the limb's length), limbs of at most ``max_share`` of the
    vertices only (and, given ``only (K,) bool``, only those joints)."""
    G, V, member, o, cen = limb_geometry(model, x, vertex_node)
    count = member.sum(axis=1)
    d = cen - o
    length = np.linalg.norm(d, axis=1)
    dh = d / np.maximum(length, 1e-12)[:, None]
    ray = _rays(model.camera, o)
    lean = np.einsum("ka,ka->k", dh, ray)
    ok = (np.abs(lean) >= np.sin(np.radians(min_lean_deg))) & (count >= min_vertices) & \
        (count <= max_share * len(V)) & (length > 0)  # fmt: skip
    if only is not None:
        ok &= only
    order = [int(k) for k in np.argsort(-np.abs(lean) * length) if ok[k]][: int(max_flips)]
    out = []
    for k in order:  # a few joints
        d2 = dh[k] - 2.0 * lean[k] * ray[k]
        out.append((k, turn_limb(model, x, G, k, _rotation_between(dh[k][None], d2[None])[0])))
    return out


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / n)
    th = np.pi * (1.0 + 5.0**0.5) * i
    return np.stack([np.cos(th) * np.sin(phi), np.cos(phi), np.sin(th) * np.sin(phi)], axis=1)


def direction_search(model, x: np.ndarray, vertex_node: np.ndarray, edt: np.ndarray, stroke_xy: np.ndarray, *,
                     step_deg: float = 15.0, cap_px: float = 40.0, cell_px: float = 8.0, max_points: int = 300,
                     max_share: float = 0.4,
                     min_vertices: int = 20) -> list[tuple[int, np.ndarray, float]]:  # fmt: skip
    """Starts for a stroke no line explains: ``[(k, x', score)]``, one per limb, best score first.

    Every limb (a fitted joint with at least ``min_vertices`` and at most ``max_share`` of the vertices below it) is
    swung through the trial directions; its score is the mean capped distance from its projected vertices to the
    ink plus ``cap_px`` times the share of the stroke (on a grid of ``cell_px`` cells) that no projected vertex of
    the limb comes within a cell of.

    Parameters
    ----------
    model : PoseModel
    x : (n,) float
        The fitted parameters.
    vertex_node : (V,) int
        Each vertex's heaviest bone's node.
    edt : (H, W) float
        Distance (px) to the ink's centre line.
    stroke_xy : (S, 2) float
        The unexplained stroke's centre-line pixels.
    step_deg : float
        Spacing of the trial directions.
    cap_px : float
        Distances are capped here (a robust score).
    """
    G, V, member, o, cen = limb_geometry(model, x, vertex_node)
    count = member.sum(axis=1)
    cam = model.camera
    H, W = edt.shape
    gh, gw = int(np.ceil(H / cell_px)), int(np.ceil(W / cell_px))
    cells = np.unique(np.clip((stroke_xy // cell_px).astype(np.int64), 0, [gw - 1, gh - 1]), axis=0)
    if len(cells) == 0:
        return []
    n_dir = max(8, int(round(4.0 * np.pi / np.radians(step_deg) ** 2)))
    dirs = _fibonacci_sphere(n_dir)
    D = len(dirs)
    ok = (count >= min_vertices) & (count <= max_share * len(V))
    out = []
    for k in np.flatnonzero(ok):  # limbs (joints); directions and points are vectorised
        pts = V[member[k]]
        pts = pts[:: max(1, len(pts) // max_points)]
        d0 = cen[k] - o[k]
        d0 /= max(np.linalg.norm(d0), 1e-12)
        R = _rotation_between(np.broadcast_to(d0, dirs.shape).copy(), dirs)  # (D, 3, 3)
        P = o[k] + np.einsum("dab,nb->dna", R, pts - o[k])  # (D, N, 3)
        xy, z = cam.project(P.reshape(-1, 3))
        xy, z = xy.reshape(D, -1, 2), z.reshape(D, -1)
        inside = (xy[..., 0] >= 0) & (xy[..., 0] < W) & (xy[..., 1] >= 0) & (xy[..., 1] < H) & (z > 0)
        ij = np.clip(np.floor(xy[..., ::-1]).astype(np.int64), 0, [H - 1, W - 1])
        on_ink = np.where(inside, np.minimum(edt[ij[..., 0], ij[..., 1]], cap_px), cap_px).mean(axis=1)
        grid = np.zeros((D, gh + 2, gw + 2), bool)  # limb cells, one cell of margin for the 3x3 growth
        g = np.clip((xy // cell_px).astype(np.int64), -1, [gw, gh]) + 1
        dd = np.broadcast_to(np.arange(D)[:, None], inside.shape)
        grid[dd[inside], g[..., 1][inside], g[..., 0][inside]] = True
        near = np.zeros_like(grid)
        for a in (-1, 0, 1):  # 3x3 growth by shifts
            for b in (-1, 0, 1):
                near[:, 1:-1, 1:-1] |= grid[:, 1 + a : gh + 1 + a, 1 + b : gw + 1 + b]
        missed = 1.0 - near[:, cells[:, 1] + 1, cells[:, 0] + 1].mean(axis=1)
        score = on_ink + cap_px * missed
        b = int(np.argmin(score))
        out.append((int(k), turn_limb(model, x, G, int(k), R[b]), float(score[b])))
    return sorted(out, key=lambda t: t[2])


def shift_search(edt_ink: np.ndarray, line_xy: np.ndarray, ink_xy: np.ndarray, max_shift_px: float, *,
                 step_px: float = 6.0, cap_px: float = 30.0) -> tuple[np.ndarray, float, float]:
    """The image shift that lays the lines best on the ink (module notes, shift search).

    Parameters
    ----------
    edt_ink : (H, W) float
        Distance (px) to the ink's centre line.
    line_xy : (N, 2) float
        The lines' points (px, x right, y down).
    ink_xy : (M, 2) float
        The ink's centre-line samples (px).
    max_shift_px : float
        Largest shift tried along each axis.
    step_px : float
        Spacing of the coarse grid; a second pass at a third of it round the best.
    cap_px : float
        Distances are capped here.

    Returns
    -------
    shift : (2,) float
        The best shift (px).
    score, score_zero : float
        Its capped symmetric chamfer, and that of no shift.
    """
    from scipy.ndimage import distance_transform_edt

    H, W = edt_ink.shape
    if len(line_xy) == 0 or len(ink_xy) == 0:
        return np.zeros(2), np.inf, np.inf
    occupied = np.zeros((H, W), bool)
    ij = np.clip(np.floor(line_xy[:, ::-1]).astype(np.int64), 0, [H - 1, W - 1])
    occupied[ij[:, 0], ij[:, 1]] = True
    edt_lines = distance_transform_edt(~occupied)

    def score(shifts: np.ndarray) -> np.ndarray:  # (S, 2) -> (S,); shifts and points vectorised
        out = np.empty(len(shifts))
        for s0 in range(0, len(shifts), 256):  # chunks bound the (S, N) temporaries
            d = shifts[s0 : s0 + 256, None, :]
            out[s0 : s0 + 256] = _capped(edt_ink, line_xy[None] + d, cap_px) + _capped(edt_lines, ink_xy[None] - d,
                                                                                       cap_px)
        return out

    n = int(np.ceil(max_shift_px / step_px))
    g = np.arange(-n, n + 1) * step_px
    coarse = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    sc = score(coarse)
    best = coarse[int(np.argmin(sc))]
    f = np.arange(-3, 4) * (step_px / 3.0)
    fine = best + np.stack(np.meshgrid(f, f), axis=-1).reshape(-1, 2)
    sf = score(fine)
    b = int(np.argmin(sf))
    return fine[b].copy(), float(sf[b]), float(score(np.zeros((1, 2)))[0])


def _capped(edt: np.ndarray, xy: np.ndarray, cap: float) -> np.ndarray:
    """Mean of ``min(edt, cap)`` at points ``xy (S, N, 2)``, ``cap`` outside the image. ``-> (S,)``"""
    H, W = edt.shape
    c = np.floor(xy).astype(np.int64)
    inside = (c[..., 0] >= 0) & (c[..., 0] < W) & (c[..., 1] >= 0) & (c[..., 1] < H)
    v = edt[np.clip(c[..., 1], 0, H - 1), np.clip(c[..., 0], 0, W - 1)]
    return np.where(inside, np.minimum(v, cap), cap).mean(axis=-1)
