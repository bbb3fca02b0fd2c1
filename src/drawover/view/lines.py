"""Toon lines: visible silhouettes, creases and boundaries as 2D segments, and their anti-aliased strokes.

Lines are found on the *welded* topology (vertices at the same position merged), because many assets are
unwelded for flat shading and would otherwise show every triangle edge as a boundary:

- **silhouette**: an edge between a front-facing and a back-facing face;
- **crease**: an edge whose two faces meet at a dihedral angle above a threshold (default 60°);
- **boundary**: an edge with one face.

Visibility is tested against the rasteriser's buffers at samples every half pixel along each projected
edge, and segments are split where it changes. A sample at depth ``z`` is visible if some pixel in its
3×3 neighbourhood does not hide it: that pixel is background (for silhouettes and boundaries, which can
lie on the outline), or shows one of the edge's own faces, or its depth is at least ``z - tol`` with
``tol`` a pixel footprint and a half at that depth. Looking at the
neighbourhood (and not only at the pixel under the sample) is what keeps silhouettes: a silhouette lies
on the border of its own surface, next to pixels of whatever is behind it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from drawover.geometry.mesh import face_normals, unique_edges, weld_by_position
from drawover.view.camera import Camera
from drawover.view.raster import RasterBuffers

__all__ = [
    "BOUNDARY",
    "CREASE",
    "SILHOUETTE",
    "LineSet",
    "LineTopology",
    "auto_line_width",
    "draw_lines",
    "extract_lines",
    "line_topology",
]

SILHOUETTE, CREASE, BOUNDARY = 0, 1, 2
KIND_NAMES = ("silhouette", "crease", "boundary")

_STEP_PX = 0.5  # visibility sample spacing along an edge, pixels
_TOL_PX = 1.5  # depth tolerance, in pixel footprints at the sample's depth


@dataclass(frozen=True, eq=False)
class LineTopology:
    """Edges of the welded mesh and their faces; depends on the faces and the weld only, not the pose.

    Attributes
    ----------
    edges : (E, 2) int64
        Vertex ids of each edge (the first vertex of each welded group represents it), ``a < b``.
    faces_of_edge : (E, 2) int64
        Indices into the original ``faces`` of the (first) two faces on each edge; ``-1`` in column 1 on a
        boundary.
    face_vertex : (F, 3) int64 or None
        Welded representative vertex of each corner of every face (what ``edges`` are made of).
    face_edge : (F, 3) int64 or None
        Edge index of each face's sides ``(v0 v1), (v1 v2), (v2 v0)``; ``-1`` for faces that welding makes
        degenerate (two corners at one position).
    """

    edges: np.ndarray
    faces_of_edge: np.ndarray
    face_vertex: np.ndarray | None = None
    face_edge: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class LineSet:
    """Visible line segments in pixel coordinates.

    Attributes
    ----------
    segments : (S, 2, 2) float64
        End points ``(x, y)`` in pixels (x right, y down).
    kind : (S,) int8
        :data:`SILHOUETTE`, :data:`CREASE` or :data:`BOUNDARY`.
    edge : (S, 2) int64
        The mesh edge (vertex ids, see :class:`LineTopology`) each segment lies on.
    t : (S, 2) float64
        Position of each end point on its 3D edge, as the fraction from ``edge[:, 0]`` to ``edge[:, 1]``.
    """

    segments: np.ndarray
    kind: np.ndarray
    edge: np.ndarray
    t: np.ndarray

    def __len__(self) -> int:
        return len(self.segments)


def line_topology(vertices: np.ndarray, faces: np.ndarray, weld: np.ndarray | None = None) -> LineTopology:
    """Welded edge adjacency for line extraction.

    Parameters
    ----------
    vertices : (V, 3) float
        Any pose (only used to weld when ``weld`` is None; use the bind pose for a stable weld).
    faces : (F, 3) int
    weld : (V,) int, optional
        From :func:`~drawover.geometry.mesh.weld_by_position`; computed here when omitted.

    Returns
    -------
    LineTopology
    """
    f = np.asarray(faces, dtype=np.int64)
    w = weld_by_position(vertices) if weld is None else np.asarray(weld, dtype=np.int64)
    if len(w) != len(np.asarray(vertices)):
        raise ValueError(f"line_topology: weld has {len(w)} entries for {len(vertices)} vertices")
    rep = np.zeros(int(w.max(initial=-1)) + 1, np.int64)
    rep[w[::-1]] = np.arange(len(w))[::-1]  # first vertex of each welded group
    wf = rep[w[f]] if len(f) else f
    ok = (wf[:, 0] != wf[:, 1]) & (wf[:, 1] != wf[:, 2]) & (wf[:, 2] != wf[:, 0])
    keep = np.flatnonzero(ok)
    face_edge = np.full((len(f), 3), -1, np.int64)
    if len(keep) == 0:
        return LineTopology(np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64), wf, face_edge)
    edges, fe_keep = unique_edges(wf[keep], len(w))
    # the first two faces on each edge (as edge_faces does, without sorting the sides twice)
    flat = fe_keep.ravel()
    order = np.argsort(flat, kind="stable")
    first = np.searchsorted(flat[order], np.arange(len(edges)))
    count = np.bincount(flat, minlength=len(edges))
    face_of_side = keep[order // 3]
    fe = np.full((len(edges), 2), -1, dtype=np.int64)
    fe[:, 0] = face_of_side[first]
    has2 = count >= 2
    fe[has2, 1] = face_of_side[first[has2] + 1]
    face_edge[keep] = fe_keep
    return LineTopology(edges, fe, np.ascontiguousarray(wf), face_edge)


def auto_line_width(width: int, height: int) -> float:
    """Default stroke width in pixels: 2.0 at 640×480, scaled with the image diagonal."""
    return 2.0 * float(np.hypot(width, height)) / 800.0


def extract_lines(
    camera: Camera,
    vertices_world: np.ndarray,
    faces: np.ndarray,
    buffers: RasterBuffers,
    topology: LineTopology | None = None,
    crease_deg: float = 60.0,
    kinds: tuple[int, ...] = (SILHOUETTE, CREASE, BOUNDARY),
    min_silhouette_px: float = 0.0,
) -> LineSet:
    """Visible silhouette, crease and boundary segments of a posed mesh.

    Parameters
    ----------
    camera : Camera
    vertices_world : (V, 3) float
        Posed vertices, the ones ``buffers`` were rasterised from.
    faces : (F, 3) int
    buffers : RasterBuffers
        From :func:`~drawover.view.raster.rasterize` (depth and face id are used).
    topology : LineTopology, optional
        From :func:`line_topology`; computed (welding by position) when omitted. Pass it to save time
        when rendering many frames of one mesh.
    crease_deg : float
        Dihedral angle (degrees between the two face normals) above which an edge is a crease.
    kinds : tuple of int
        Which kinds to return.
    min_silhouette_px : float
        Visible silhouette pieces are chained through the mesh vertices they share; a chain shorter
        than this (total length in pixels) that nowhere comes within a pixel of the background is
        dropped. These are the little loops that small bumps of a marching-cubes or coarse mesh show
        inside the body ("dashes"); the outline and long inner contours stay. 0 keeps everything.

    Returns
    -------
    LineSet
        Visible pieces, split where visibility changes.
    """
    v = np.asarray(vertices_world, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    topo = line_topology(v, f) if topology is None else topology
    if len(topo.edges) == 0:
        return _empty()
    fn_raw = face_normals(v, f, unit=False)
    fn_len = np.linalg.norm(fn_raw, axis=1)
    good = fn_len > 1e-12 * max(float(np.max(fn_len, initial=0.0)), 1e-300)
    fn = fn_raw / np.maximum(fn_len, 1e-300)[:, None]
    if camera.orthographic:
        facing = fn @ (-camera.forward)
    else:
        facing = np.einsum("ij,ij->i", fn, camera.eye - v[f[:, 0]])
    front = facing > 0.0

    fa, fb = topo.faces_of_edge[:, 0], topo.faces_of_edge[:, 1]
    has2 = fb >= 0
    fb_ = np.maximum(fb, 0)
    both_good = has2 & good[fa] & good[fb_]
    sil = both_good & (front[fa] != front[fb_])
    cos_dihedral = np.einsum("ij,ij->i", fn[fa], fn[fb_])
    crease = both_good & ~sil & (cos_dihedral < np.cos(np.radians(crease_deg)))
    kind = np.full(len(topo.edges), -1, np.int8)
    kind[~has2] = BOUNDARY
    kind[crease] = CREASE
    kind[sil] = SILHOUETTE
    wanted = np.isin(kind, np.asarray(kinds, np.int8))
    ids = np.flatnonzero(wanted)
    if len(ids) == 0:
        return _empty()

    # clip each edge to the near plane in camera space, then project its ends
    e = topo.edges[ids]
    pc = camera.to_camera(v[e.reshape(-1)]).reshape(-1, 2, 3)
    za, zb = -pc[:, 0, 2], -pc[:, 1, 2]
    znear = camera.znear * (1.0 + 1e-6)
    keep = np.maximum(za, zb) > znear
    ids, e, pc, za, zb = ids[keep], e[keep], pc[keep], za[keep], zb[keep]
    with np.errstate(divide="ignore", invalid="ignore"):
        tcut = np.where(za != zb, (znear - za) / (zb - za), 0.0)
    ta = np.where(za < znear, tcut, 0.0)
    tb = np.where(zb < znear, tcut, 1.0)
    pa = pc[:, 0] + ta[:, None] * (pc[:, 1] - pc[:, 0])
    pb = pc[:, 0] + tb[:, None] * (pc[:, 1] - pc[:, 0])
    ends = np.stack([pa, pb], axis=1)
    xy, z = _project_camera(camera, ends.reshape(-1, 3))
    xy, z = xy.reshape(-1, 2, 2), z.reshape(-1, 2)

    # keep the part of each projected segment near the image (Liang-Barsky on the screen parameter)
    H, W = buffers.shape
    s0, s1 = _clip_to_box(xy, -2.0, -2.0, W + 2.0, H + 2.0)
    inside = s1 > s0
    ids, e, ta, tb, xy, z, s0, s1 = (a[inside] for a in (ids, e, ta, tb, xy, z, s0, s1))
    if len(ids) == 0:
        return _empty()
    length = np.linalg.norm(xy[:, 1] - xy[:, 0], axis=1) * (s1 - s0)
    n_s = np.maximum(2, np.ceil(length / _STEP_PX).astype(np.int64) + 1)
    seg = np.repeat(np.arange(len(ids)), n_s)
    first = np.concatenate([[0], np.cumsum(n_s)[:-1]])
    local = np.arange(len(seg)) - first[seg]
    s = s0[seg] + (s1 - s0)[seg] * local / (n_s[seg] - 1)
    pxy = xy[seg, 0] + s[:, None] * (xy[seg, 1] - xy[seg, 0])
    if camera.orthographic:
        pz = z[seg, 0] + s * (z[seg, 1] - z[seg, 0])
        foot = np.full(len(s), 1.0 / camera.fx)
    else:
        pz = 1.0 / ((1.0 - s) / z[seg, 0] + s / z[seg, 1])
        foot = pz / camera.fx
    tol = _TOL_PX * foot + 1e-6 * pz
    fe = topo.faces_of_edge[ids]
    # a crease is never part of the outline, so background next to it does not make it visible
    outline = kind[ids] != CREASE
    vis = _visible(pxy, pz, tol, fe[seg, 0], fe[seg, 1], outline[seg], buffers.depth, buffers.face_id)

    # runs of visible samples; a run ends halfway to the neighbouring hidden sample
    last = np.zeros(len(seg), bool)
    last[np.cumsum(n_s) - 1] = True
    is_first = local == 0
    prev_vis = np.concatenate([[False], vis[:-1]]) & ~is_first
    next_vis = np.concatenate([vis[1:], [False]]) & ~last
    run_start = np.flatnonzero(vis & ~prev_vis)
    run_end = np.flatnonzero(vis & ~next_vis)
    if len(run_start) == 0:
        return _empty()
    s_prev = np.concatenate([[0.0], s[:-1]])
    s_next = np.concatenate([s[1:], [0.0]])
    sa = np.where(is_first[run_start], s[run_start], 0.5 * (s[run_start] + s_prev[run_start]))
    sb = np.where(last[run_end], s[run_end], 0.5 * (s[run_end] + s_next[run_end]))
    r = seg[run_start]
    p0 = xy[r, 0] + sa[:, None] * (xy[r, 1] - xy[r, 0])
    p1 = xy[r, 0] + sb[:, None] * (xy[r, 1] - xy[r, 0])
    if camera.orthographic:
        ua, ub = sa, sb
    else:  # screen parameter -> parameter along the (clipped) 3D edge: interpolate u/z linearly
        ua = sa / z[r, 1] / ((1.0 - sa) / z[r, 0] + sa / z[r, 1])
        ub = sb / z[r, 1] / ((1.0 - sb) / z[r, 0] + sb / z[r, 1])
    t = np.stack([ta[r] + ua * (tb[r] - ta[r]), ta[r] + ub * (tb[r] - ta[r])], axis=1)
    out = LineSet(
        segments=np.stack([p0, p1], axis=1),
        kind=kind[ids[r]].astype(np.int8),
        edge=e[r].astype(np.int64),
        t=t,
    )
    if min_silhouette_px > 0:
        out = _drop_short_silhouettes(out, buffers.face_id < 0, float(min_silhouette_px))
    return out


def _drop_short_silhouettes(lines: LineSet, background: np.ndarray, min_px: float) -> LineSet:
    """Remove chains of silhouette segments shorter than ``min_px`` that do not reach the background.

    Segments chain where one ends on a mesh vertex (``t`` at 0 or 1) that another also ends on; a piece
    cut by a visibility change ends there. A chain reaches the background if a pixel within one pixel
    of one of its segments' ends or middles is background.
    """
    sil = np.flatnonzero(lines.kind == SILHOUETTE)
    if len(sil) == 0:
        return lines
    from scipy.ndimage import binary_dilation
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    t = lines.t[sil]
    e = lines.edge[sil]
    # (segment, vertex) incidences where a segment reaches an end of its edge
    ends = np.concatenate([np.where(np.minimum(t[:, 0], t[:, 1]) <= 1e-6, e[:, 0], -1),
                           np.where(np.maximum(t[:, 0], t[:, 1]) >= 1.0 - 1e-6, e[:, 1], -1)])  # fmt: skip
    seg_id = np.concatenate([np.arange(len(sil)), np.arange(len(sil))])
    ok = ends >= 0
    vert, vinv = np.unique(ends[ok], return_inverse=True)
    n = len(sil) + len(vert)
    g = coo_matrix((np.ones(ok.sum()), (seg_id[ok], len(sil) + vinv)), shape=(n, n))
    _, label = connected_components(g, directed=False)
    chain = label[: len(sil)]
    seg = lines.segments[sil]
    length = np.bincount(chain, np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1), minlength=label.max() + 1)
    near_bg = binary_dilation(background, np.ones((3, 3), bool))
    H, W = background.shape
    probe = np.concatenate([seg, 0.5 * (seg[:, :1] + seg[:, 1:])], axis=1)  # (S, 3, 2): ends and middle
    px = np.clip(np.floor(probe[..., 0]).astype(np.int64), 0, W - 1)
    py = np.clip(np.floor(probe[..., 1]).astype(np.int64), 0, H - 1)
    inside = (probe[..., 0] >= 0) & (probe[..., 0] < W) & (probe[..., 1] >= 0) & (probe[..., 1] < H)
    touch = np.any(near_bg[py, px] | ~inside, axis=1)  # the image border counts as background
    chain_touch = np.bincount(chain, touch, minlength=len(length)) > 0
    drop = np.zeros(len(lines), dtype=bool)
    drop[sil] = (length[chain] < min_px) & ~chain_touch[chain]
    keep = ~drop
    return LineSet(lines.segments[keep], lines.kind[keep], lines.edge[keep], lines.t[keep])


def draw_lines(
    segments: np.ndarray | LineSet,
    shape: tuple[int, int],
    width_px: float | None = None,
) -> np.ndarray:
    """Anti-aliased strokes of constant width with round caps.

    Parameters
    ----------
    segments : (S, 2, 2) float or LineSet
        End points in pixels.
    shape : (H, W)
        Output size.
    width_px : float, optional
        Stroke width in pixels; default :func:`auto_line_width`.

    Returns
    -------
    (H, W) float32
        Coverage in [0, 1]: ``clip(width / 2 + 0.5 - distance to the nearest segment, 0, 1)`` at each
        pixel centre.
    """
    seg = segments.segments if isinstance(segments, LineSet) else np.asarray(segments, np.float64)
    H, W = int(shape[0]), int(shape[1])
    if seg.size and (seg.ndim != 3 or seg.shape[1:] != (2, 2)):
        raise ValueError(f"draw_lines: segments must have shape (S, 2, 2), got {seg.shape}")
    width = auto_line_width(W, H) if width_px is None else float(width_px)
    if not width > 0:
        raise ValueError(f"draw_lines: width_px must be positive, got {width_px}")
    out = np.zeros((H, W), np.float32)
    if seg.size:
        _draw(np.ascontiguousarray(seg.reshape(-1, 2, 2), dtype=np.float64), 0.5 * width, out)
    return out


def _empty() -> LineSet:
    return LineSet(np.zeros((0, 2, 2)), np.zeros(0, np.int8), np.zeros((0, 2), np.int64), np.zeros((0, 2)))


def _project_camera(camera: Camera, pc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-space points ``(N, 3)`` to pixels ``(N, 2)`` and depth ``(N,)``."""
    z = -pc[:, 2]
    if camera.orthographic:
        X, Y = pc[:, 0], pc[:, 1]
    else:
        X, Y = pc[:, 0] / z, pc[:, 1] / z
    return np.stack([camera.cx + camera.fx * X, camera.cy - camera.fy * Y], axis=1), z


def _clip_to_box(xy: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> tuple[np.ndarray, np.ndarray]:
    """Parameter interval ``[s0, s1]`` of each segment ``(S, 2, 2)`` inside a box (empty: s1 <= s0)."""
    p, d = xy[:, 0], xy[:, 1] - xy[:, 0]
    s0, s1 = np.zeros(len(xy)), np.ones(len(xy))
    for axis, lo, hi in ((0, x0, x1), (1, y0, y1)):  # two axes
        da, pa = d[:, axis], p[:, axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo - pa) / da, (hi - pa) / da
        tmin, tmax = np.minimum(ta, tb), np.maximum(ta, tb)
        par = da == 0
        out = par & ((pa < lo) | (pa > hi))
        s0 = np.where(par, s0, np.maximum(s0, tmin))
        s1 = np.where(par, s1, np.minimum(s1, tmax))
        s1 = np.where(out, -1.0, s1)
    return s0, s1


@numba.njit(cache=True)
def _visible(pxy, pz, tol, fa, fb, outline, depth, face_id):
    H, W = face_id.shape
    n = pz.shape[0]
    out = np.zeros(n, np.bool_)
    for i in numba.prange(n):
        xf, yf = np.floor(pxy[i, 0]), np.floor(pxy[i, 1])
        if not (0.0 <= xf < W and 0.0 <= yf < H):
            continue
        px, py = int(xf), int(yf)
        zlim = pz[i] - tol[i]
        vis = False
        for qy in range(max(py - 1, 0), min(py + 2, H)):
            for qx in range(max(px - 1, 0), min(px + 2, W)):
                q = face_id[qy, qx]
                if q < 0:
                    if outline[i]:
                        vis = True
                elif q == fa[i] or q == fb[i] or depth[qy, qx] >= zlim:
                    vis = True
        out[i] = vis
    return out


@numba.njit(cache=True)
def _draw(seg, hw, out):
    H, W = out.shape
    reach = hw + 0.5
    for s in range(seg.shape[0]):
        ax, ay, bx, by = seg[s, 0, 0], seg[s, 0, 1], seg[s, 1, 0], seg[s, 1, 1]
        x0 = max(int(np.floor(min(ax, bx) - reach)), 0)
        x1 = min(int(np.ceil(max(ax, bx) + reach)), W - 1)
        y0 = max(int(np.floor(min(ay, by) - reach)), 0)
        y1 = min(int(np.ceil(max(ay, by) + reach)), H - 1)
        dx, dy = bx - ax, by - ay
        ll = dx * dx + dy * dy
        inv = 1.0 / ll if ll > 0.0 else 0.0
        for y in range(y0, y1 + 1):
            cy = y + 0.5
            for x in range(x0, x1 + 1):
                cx = x + 0.5
                u = ((cx - ax) * dx + (cy - ay) * dy) * inv
                u = min(max(u, 0.0), 1.0)
                ex, ey = cx - ax - u * dx, cy - ay - u * dy
                c = reach - np.sqrt(ex * ex + ey * ey)
                if c > 0.0:
                    if c > 1.0:
                        c = 1.0
                    if c > out[y, x]:
                        out[y, x] = c
    return
