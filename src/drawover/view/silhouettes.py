"""Visible line chains on the mesh: smooth silhouettes, creases and open boundaries as polylines of mesh points.

This is the mesh side of the correspondence stage (DESIGN §4 (2)) and what the toon renderer draws.

**Smooth silhouettes** (Hertzmann & Zorin 2000). Each face corner carries a smooth normal ``n`` and the
signed visibility ``g = n · (c − p) / |c − p|`` (``c`` the camera centre; orthographic: ``g = n · (−forward)``).
Corner normals are area-weighted face normals averaged over the faces around the (welded) vertex that are
reached without crossing a crease edge, so smooth parts get the usual smooth normals while hard edges keep
one normal per side (a cube has no "smooth silhouette" cutting across its faces: its outline is its creases).
With ``normals_world`` the given per-vertex normals are used instead. The zero set of ``g`` is found with
one segment per triangle that has a sign change, its ends at ``τ = g0 / (g0 − g1)`` on the two crossed edges,
and segments are chained through the welded edges they share into open polylines and closed loops.

**Coarse meshes.** With ``refine = r > 1`` the silhouette is found and placed on a smooth surface over the
posed mesh instead of on its flat facets (whose kinks make the outline of a coarse mesh zigzag). Each face
carries a PN triangle (Vlachos et al. 2001) built from its corners and corner normals: a cubic patch through the
three vertices whose edges leave each corner in that corner's tangent plane (at most 30° out of it, so a corner
normal far off its face cannot blow the patch up). Both faces of a smooth edge build the same edge curve, so the
patches meet without gaps. The face's parameter triangle is split into ``r²`` sub-triangles; at each sub-vertex
``g`` is evaluated at the patch point with the Phong normal ``normalize(Σ b_i n_i)``, and the zero crossings are
taken on the sub-edges as above. A line point then is a barycentric point ``b`` of an *original* face (``face``,
``vertex``, ``bary``: skin weights interpolate exactly as before), drawn at the patch point over it (``xy``,
``depth``); its offset from the flat point ``Σ b_i V_i`` is kept in the face's frame (``lift``), so
:meth:`ChainSet.world` gives the drawn point on this pose and carries it along on any other. Creases and
boundaries stay on the mesh edges. ``refine=None`` picks ``r`` from the mean projected edge length (no
refinement below 12 px); fine meshes (``r = 1``) are unchanged.

**Creases** (dihedral angle above ``crease_deg``) and **open boundaries** (edges with one face) are chains
along mesh edges of the welded topology; chains break where three or more such edges meet.

**Visibility** is sampled every half pixel along each chain against the rasteriser's buffers with the 3×3
rule of :mod:`drawover.view.lines`: a sample at depth ``z`` is visible if some pixel of its 3×3
neighbourhood is background (silhouettes and boundaries only: they may lie on the outline), shows a face
at depth ``>= z − tol`` (``tol`` 1.5 pixel footprints), or shows the sample's own face. For a silhouette,
"own" means any face sharing a welded vertex with the point's face: a smooth silhouette lies a little inside
the polygonal outline, often on a back face just behind the front face next to it. Chains are split where
visibility changes and the pieces resampled by arc length about ``spacing_px`` apart; a resampled point lies
on the segment of its chain that contains it, so it is interpolated in that segment's face. A point of a
refined silhouette is tested at its flat point (the buffers are the flat mesh's): the patch point may lie a
little in front of the faces or outside the polygonal outline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from drawover.geometry.graph import incidence_csr
from drawover.view.camera import Camera
from drawover.view.lines import BOUNDARY, CREASE, SILHOUETTE, LineTopology, line_topology
from drawover.view.raster import RasterBuffers

__all__ = ["ChainSet", "auto_refine", "extract_chains"]

# Helpers called with literal corner / side / family numbers get one explicit signature: numba would otherwise
# compile a specialisation per literal value (3 each). Declared, they compile once, at import (cached on disk).
_I = numba.int64
_IDX2 = numba.int64[:, ::1]
_SIG_NODE = (_I, _I, _I, _I, _IDX2, _IDX2, numba.boolean[::1], _I)
_SIG_SUB_EDGE = (_I, _I, _I, _I, _I, _IDX2, _IDX2, numba.boolean[::1], _I, _I)
_SIG_PN_AT = (numba.float64[:, ::1], _IDX2, numba.float64[:, :, ::1], _I, _I, _I, _I, numba.float64, numba.float64,
              numba.float64, numba.float64[::1])  # fmt: skip

_STEP_PX = 0.5  # visibility sample spacing along a chain, pixels
_TOL_PX = 1.5  # depth tolerance, in pixel footprints at the sample's depth
_AUTO_EDGE_PX = 12.0  # refine automatically when the mean projected edge is longer than this
_AUTO_SUB_PX = 4.0  # ... into sub-edges about this long
_AUTO_MAX = 8
_PN_TILT = 0.5  # sine of the largest angle (30°) at which a smooth patch's edge leaves its corner's tangent plane


@dataclass(frozen=True, eq=False)
class ChainSet:
    """Visible line chains of one posed mesh at one camera, as polylines of mesh points.

    Attributes
    ----------
    xy : (P, 2) float64
        Pixel positions (x right, y down, pixel centres at +0.5).
    depth : (P,) float64
        Camera depth (distance along the viewing axis, world units).
    vertex : (P, 3) int64
        Original mesh vertex ids of each point's support (the corners of ``face``).
    bary : (P, 3) float64
        Non-negative weights summing to 1: the point's support on its face, ``Σ_k bary[:, k] * V[vertex[:, k]]``
        (skin weights and every per-vertex value interpolate with these).
    start : (C + 1,) int64
        CSR offsets: chain ``c`` is points ``start[c]:start[c + 1]``, in order along the line.
    closed : (C,) bool
        The last point of the chain connects back to the first.
    kind : (C,) int8
        :data:`~drawover.view.lines.SILHOUETTE`, :data:`~drawover.view.lines.CREASE` or
        :data:`~drawover.view.lines.BOUNDARY`.
    face : (P,) int64
        Index into ``faces`` of the triangle each point lies on (``vertex == faces[face]``).
    lift : (P, 3) float64 or None
        Where a point lies off its flat face (silhouettes of a refined, coarse mesh lie on the smooth patch over
        the face): the offset from its support in the face's frame, ``a (V1 − V0) + b (V2 − V0) + c m`` with
        ``m = (V1 − V0) × (V2 − V0) / sqrt|(V1 − V0) × (V2 − V0)|`` and ``V0, V1, V2 = V[vertex]``. None: every
        point is on its face. :meth:`world` adds it, so ``xy`` and ``depth`` are the projection of ``world``.
    """

    xy: np.ndarray
    depth: np.ndarray
    vertex: np.ndarray
    bary: np.ndarray
    start: np.ndarray
    closed: np.ndarray
    kind: np.ndarray
    face: np.ndarray | None = None
    lift: np.ndarray | None = None

    @property
    def n_chains(self) -> int:
        """Number of chains ``C``."""
        return len(self.start) - 1

    @property
    def n_points(self) -> int:
        """Number of points ``P``."""
        return len(self.xy)

    def __len__(self) -> int:
        return self.n_chains

    def chain(self, c: int) -> slice:
        """Points of chain ``c`` as a slice into the point arrays."""
        return slice(int(self.start[c]), int(self.start[c + 1]))

    @property
    def chain_of_point(self) -> np.ndarray:
        """Chain index of each point. ``(P,) int64``."""
        return np.repeat(np.arange(self.n_chains), np.diff(self.start))

    def world(self, vertices_world: np.ndarray) -> np.ndarray:
        """Positions of the points on a mesh pose. ``(V, 3) -> (P, 3)``; any pose of the same mesh.

        The support ``Σ bary V[vertex]`` plus the :attr:`lift`, carried by the face's frame at that pose (at the
        pose the chains were extracted on, exactly the points drawn at ``xy``).
        """
        v = np.asarray(vertices_world, dtype=np.float64)
        corners = v[self.vertex]
        p = np.einsum("pk,pkc->pc", self.bary, corners)
        if self.lift is not None and len(p):
            p = p + np.einsum("pcj,pj->pc", _face_frames(corners), self.lift)
        return p

    def weights(self, per_vertex: np.ndarray) -> np.ndarray:
        """Per-vertex values interpolated at the points. ``(V,) or (V, C) -> (P,) or (P, C)``.

        E.g. dense skin weights ``(V, J)``: rows stay normalised because ``bary`` rows sum to 1.
        """
        a = np.asarray(per_vertex, dtype=np.float64)
        if a.ndim == 1:
            return np.einsum("pk,pk->p", self.bary, a[self.vertex])
        return np.einsum("pk,pkc->pc", self.bary, a[self.vertex])

    def segments(self) -> np.ndarray:
        """Consecutive point pairs of every chain (closing pairs included). ``(S, 2, 2) float64`` pixels."""
        if self.n_points == 0:
            return np.zeros((0, 2, 2))
        nxt = np.arange(1, self.n_points + 1)
        last = self.start[1:] - 1
        nxt[last] = np.where(self.closed, self.start[:-1], -1)
        ok = nxt >= 0
        i = np.flatnonzero(ok)
        return np.stack([self.xy[i], self.xy[nxt[ok]]], axis=1)

    def lengths(self) -> np.ndarray:
        """Length of each chain in pixels (closing segment included). ``(C,) float64``."""
        seg = self.segments()
        if len(seg) == 0:
            return np.zeros(self.n_chains)
        cid = self.chain_of_point
        nxt_ok = np.ones(self.n_points, bool)
        nxt_ok[self.start[1:] - 1] = self.closed
        d = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
        return np.bincount(cid[nxt_ok], d, minlength=self.n_chains)


def auto_refine(camera: Camera, vertices_world: np.ndarray, topology: LineTopology) -> int:
    """Sub-division level for ``refine=None``: 1 unless the mean projected edge exceeds 12 px.

    Then about ``mean / 4`` (sub-edges of ~4 px), at most 8. Measured on up to 4096 edges in front of the
    camera.
    """
    e = topology.edges
    if len(e) == 0:
        return 1
    step = max(1, len(e) // 4096)
    e = e[::step]
    xy, z = camera.project(np.asarray(vertices_world, np.float64)[e.reshape(-1)])
    xy, z = xy.reshape(-1, 2, 2), z.reshape(-1, 2)
    ok = np.all(z > camera.znear, axis=1)
    if not ok.any():
        return 1
    mean = float(np.mean(np.linalg.norm(xy[ok, 1] - xy[ok, 0], axis=1)))
    if not mean > _AUTO_EDGE_PX:
        return 1
    return int(min(_AUTO_MAX, max(2, np.ceil(mean / _AUTO_SUB_PX))))


def extract_chains(
    camera: Camera,
    vertices_world: np.ndarray,
    faces: np.ndarray,
    buffers: RasterBuffers,
    *,
    topology: LineTopology | None = None,
    normals_world: np.ndarray | None = None,
    crease_deg: float = 60.0,
    refine: int | None = None,
    spacing_px: float = 1.0,
    min_length_px: float = 2.0,
    min_inner_silhouette_px: float = 0.0,
    kinds: tuple[int, ...] = (SILHOUETTE, CREASE, BOUNDARY),
) -> ChainSet:
    """Visible smooth silhouettes, creases and boundaries of a posed mesh as chains of mesh points.

    Parameters
    ----------
    camera : Camera
    vertices_world : (V, 3) float
        Posed vertices, the ones ``buffers`` were rasterised from.
    faces : (F, 3) int
        Counter-clockwise seen from the front.
    buffers : RasterBuffers
        From :func:`~drawover.view.raster.rasterize` (depth and face id are used).
    topology : LineTopology, optional
        :func:`~drawover.view.lines.line_topology` of the mesh (welded by position); computed when
        omitted. Pass it when extracting many frames of one mesh.
    normals_world : (V, 3) float, optional
        Smooth normals of the posed vertices (e.g. skinned bind normals). Default: area-weighted normals of
        the posed, welded mesh, averaged across non-crease edges only.
    crease_deg : float
        Dihedral angle (degrees between the two face normals) above which an edge is a crease.
    refine : int, optional
        Find the silhouettes on each face's smooth patch (see the module notes), sampled ``refine²`` times per
        triangle; ``None`` chooses with :func:`auto_refine`, 1 is off (the flat faces, as for fine meshes).
    spacing_px : float
        Distance between consecutive points along a chain, pixels (arc length; each visible piece is cut
        into equal steps as close to this as its length allows).
    min_length_px : float
        Visible pieces shorter than this are dropped.
    min_inner_silhouette_px : float
        Silhouette pieces shorter than this that nowhere come within a pixel of the background (little
        loops of small bumps inside the body) are dropped; 0 keeps them.
    kinds : tuple of int
        Which kinds of line to return.

    Returns
    -------
    ChainSet
        Visible chains only, split where visibility changes.
    """
    v = np.ascontiguousarray(vertices_world, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"extract_chains: vertices must have shape (V, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"extract_chains: faces must have shape (F, 3), got {f.shape}")
    if buffers.shape != (camera.height, camera.width):
        raise ValueError(
            f"extract_chains: buffers are {buffers.shape}, the camera is {camera.height}x{camera.width}; rasterise"
            " with the same camera"
        )
    if not spacing_px > 0:
        raise ValueError(f"extract_chains: spacing_px must be positive, got {spacing_px}")
    topo = topology
    if topo is None or topo.face_vertex is None or topo.face_edge is None or len(topo.face_vertex) != len(f):
        topo = line_topology(v, f)
    r = auto_refine(camera, v, topo) if refine is None else int(refine)
    if r < 1:
        raise ValueError(f"extract_chains: refine must be a positive whole number, got {refine}")
    if len(topo.edges) == 0 or len(f) == 0:
        return _empty()

    # the kernels' helpers declare C-contiguous int64 (no copy when the topology is already so)
    fv = np.ascontiguousarray(topo.face_vertex, dtype=np.int64)
    fe = np.ascontiguousarray(topo.face_edge, dtype=np.int64)
    edges, foe = topo.edges, topo.faces_of_edge
    eye = camera.eye.astype(np.float64)
    fwd = camera.forward.astype(np.float64)
    ortho = bool(camera.orthographic)
    cos_crease = float(np.cos(np.radians(crease_deg)))
    if normals_world is None:
        cn, crease, boundary, smooth, ka, kb = _corner_normals(v, fv, edges, foe, cos_crease)
    else:
        n = np.asarray(normals_world, dtype=np.float64)
        if n.shape != v.shape:
            raise ValueError(f"extract_chains: normals_world must have shape {v.shape}, got {n.shape}")
        cn = n[f]
        cn = cn / np.maximum(np.linalg.norm(cn, axis=-1, keepdims=True), 1e-300)
        cn, crease, boundary, smooth, ka, kb = _given_normals(v, fv, edges, foe, cos_crease, np.ascontiguousarray(cn))
    want = set(int(k) for k in kinds)

    seg_face, seg_b0, seg_b1, seg_n0, seg_n1, seg_kind = [], [], [], [], [], []
    n_sil_nodes = len(edges) * r + 3 * len(f) * r + len(f) * 3 * (r * (r + 1) // 2)
    if SILHOUETTE in want:
        counts = _sil_count(v, fv, fe, cn, eye, fwd, ortho, r)
        offs = np.concatenate([[0], np.cumsum(counts)])
        sf, sb, sn0, sn1 = _sil_fill(v, fv, fe, cn, smooth, eye, fwd, ortho, r, offs, len(edges), len(f))
        seg_face.append(sf)
        seg_b0.append(sb[:, 0])
        seg_b1.append(sb[:, 1])
        seg_n0.append(sn0)
        seg_n1.append(sn1)
        seg_kind.append(np.full(len(sf), SILHOUETTE, np.int8))
    for kind, mask, base in ((CREASE, crease, n_sil_nodes), (BOUNDARY, boundary, n_sil_nodes + len(v))):
        if kind not in want:
            continue
        ids = np.flatnonzero(mask)
        eye3 = np.eye(3)
        seg_face.append(foe[ids, 0])
        seg_b0.append(eye3[ka[ids]])
        seg_b1.append(eye3[kb[ids]])
        seg_n0.append(base + edges[ids, 0])
        seg_n1.append(base + edges[ids, 1])
        seg_kind.append(np.full(len(ids), kind, np.int8))
    if not seg_face:
        return _empty()
    s_face = np.concatenate(seg_face)
    if len(s_face) == 0:
        return _empty()
    s_b = np.ascontiguousarray(np.stack([np.concatenate(seg_b0), np.concatenate(seg_b1)], axis=1))  # (S, 2, 3)
    s_kind = np.concatenate(seg_kind)
    nodes = np.concatenate([np.concatenate(seg_n0), np.concatenate(seg_n1)])
    _, inv = np.unique(nodes, return_inverse=True)
    inv = inv.ravel()
    S = len(s_face)
    order, flip, cstart, cclosed = _walk(inv[:S].copy(), inv[S:].copy(), int(inv.max()) + 1)

    # project both ends of every segment: on the flat faces (visibility), and where the line is drawn
    corners = v[f[s_face]]  # (S, 3, 3)
    ends_w = np.einsum("sek,skc->sec", s_b, corners)  # (S, 2, 3)
    xy, z = camera.project(ends_w.reshape(-1, 3))
    xy, z = np.ascontiguousarray(xy.reshape(S, 2, 2)), np.ascontiguousarray(z.reshape(S, 2))
    smooth_sil = r > 1 and SILHOUETTE in want
    xy_o, z_o = xy, z
    if smooth_sil:
        sil = np.flatnonzero(s_kind == SILHOUETTE)
        ends_s = ends_w.copy()
        ends_s[sil] = _pn_points(v, fv, cn, np.repeat(s_face[sil], 2), s_b[sil].reshape(-1, 3)).reshape(-1, 2, 3)
        xy_o, z_o = camera.project(ends_s.reshape(-1, 3))
        xy_o, z_o = np.ascontiguousarray(xy_o.reshape(S, 2, 2)), np.ascontiguousarray(z_o.reshape(S, 2))
    ckind = s_kind[order[cstart[:-1]]] if len(cstart) > 1 else np.zeros(0, np.int8)
    foot = 1.0 / camera.fx
    out = _visible_resample(
        order, flip, cstart, cclosed, ckind, s_face, s_b, xy, z, xy_o, z_o, fv, buffers.depth, buffers.face_id,
        ortho, foot, float(camera.znear), float(spacing_px), float(min_length_px), float(min_inner_silhouette_px),
    )  # fmt: skip
    p_xy, p_z, p_face, p_bary, p_start, p_closed, p_kind = out
    lift = None
    if smooth_sil:
        # silhouette points at their own barycentrics on the smooth patch, and that offset in the face's frame
        on = np.flatnonzero(np.repeat(p_kind == SILHOUETTE, np.diff(p_start)))
        lift = np.zeros((len(p_face), 3))
        if len(on):
            flat = np.einsum("pk,pkc->pc", p_bary[on], v[f[p_face[on]]])
            ps = _pn_points(v, fv, cn, p_face[on], np.ascontiguousarray(p_bary[on]))
            lift[on] = _to_face_frame(v[f[p_face[on]]], ps - flat)
            xy_s, z_s = camera.project(ps)
            p_xy[on], p_z[on] = xy_s, z_s
    return ChainSet(
        xy=p_xy,
        depth=p_z,
        vertex=f[p_face],
        bary=p_bary,
        start=p_start,
        closed=p_closed,
        kind=p_kind,
        face=p_face,
        lift=lift,
    )


def _face_frames(corners: np.ndarray) -> np.ndarray:
    """Columns ``V1 − V0``, ``V2 − V0`` and ``m = (V1 − V0) × (V2 − V0) / sqrt|…|`` per face. ``(N, 3, 3)``."""
    e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    n = np.cross(e1, e2)
    m = n / np.maximum(np.sqrt(np.linalg.norm(n, axis=1, keepdims=True)), 1e-300)
    return np.stack([e1, e2, m], axis=2)


def _to_face_frame(corners: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Coefficients of world offsets ``(N, 3)`` in the frames of :func:`_face_frames` (0 on degenerate faces)."""
    B = _face_frames(corners)
    det = np.linalg.det(B)  # |(V1 − V0) × (V2 − V0)|^(3/2)
    size = np.linalg.norm(B[:, :, 0], axis=1) * np.linalg.norm(B[:, :, 1], axis=1)
    ok = np.isfinite(det) & (np.abs(det) > 1e-9 * size**1.5)
    out = np.zeros_like(offset)
    if ok.any():
        out[ok] = np.linalg.solve(B[ok], offset[ok][:, :, None])[:, :, 0]
    return out


def _empty() -> ChainSet:
    return ChainSet(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 3), np.int64), np.zeros((0, 3)),
                    np.zeros(1, np.int64), np.zeros(0, bool), np.zeros(0, np.int8), np.zeros(0, np.int64))  # fmt: skip


# ------------------------------------------------------------------------------------------------ normals
@numba.njit(cache=True)
def _corner_of(fv, t, a):
    for k in range(3):
        if fv[t, k] == a:
            return k
    return 0


@numba.njit(cache=True)
def _edge_flags(v, fv, edges, foe, cos_crease):
    """Unit face normals, per edge: crease, boundary, and the corner index of both ends in both faces."""
    F = fv.shape[0]
    E = edges.shape[0]
    fn = np.zeros((F, 3))
    area = np.zeros(F)
    for t in numba.prange(F):
        a, b, c = fv[t, 0], fv[t, 1], fv[t, 2]
        ux, uy, uz = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
        wx, wy, wz = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
        nx, ny, nz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
        ln = np.sqrt(nx * nx + ny * ny + nz * nz)
        area[t] = ln
        if ln > 0.0:
            fn[t, 0], fn[t, 1], fn[t, 2] = nx / ln, ny / ln, nz / ln
    amax = 0.0
    for t in range(F):
        amax = max(amax, area[t])
    good_min = 1e-12 * amax
    crease = np.zeros(E, np.bool_)
    boundary = np.zeros(E, np.bool_)
    both = np.zeros(E, np.bool_)
    ka = np.zeros(E, np.int64)
    kb = np.zeros(E, np.int64)
    ka2 = np.zeros(E, np.int64)
    kb2 = np.zeros(E, np.int64)
    for e in numba.prange(E):
        t0, t1 = foe[e, 0], foe[e, 1]
        a, b = edges[e, 0], edges[e, 1]
        ka[e] = _corner_of(fv, t0, a)
        kb[e] = _corner_of(fv, t0, b)
        if t1 < 0:
            boundary[e] = True
            continue
        ka2[e] = _corner_of(fv, t1, a)
        kb2[e] = _corner_of(fv, t1, b)
        if area[t0] > good_min and area[t1] > good_min:
            both[e] = True
            d = fn[t0, 0] * fn[t1, 0] + fn[t0, 1] * fn[t1, 1] + fn[t0, 2] * fn[t1, 2]
            crease[e] = d < cos_crease
    return fn, area, crease, boundary, both, ka, kb, ka2, kb2


@numba.njit(cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@numba.njit(cache=True)
def _corner_normals(v, fv, edges, foe, cos_crease):
    """Corner normals averaged over the faces reached around each vertex without crossing a crease.

    Returns ``cn (F, 3, 3)`` unit corner normals and per edge ``crease, boundary, smooth`` flags and the
    corner index of each end in the edge's first face. Vertices without a crease edge get the plain welded
    vertex normal; only the corners around crease vertices are grouped (union-find across smooth edges).
    """
    fn, area, crease, boundary, both, ka, kb, ka2, kb2 = _edge_flags(v, fv, edges, foe, cos_crease)
    F = fv.shape[0]
    E = edges.shape[0]
    V = v.shape[0]
    smooth = np.zeros(E, np.bool_)
    marked = np.zeros(V, np.bool_)
    for e in range(E):
        smooth[e] = both[e] and not crease[e]
        if crease[e]:
            marked[edges[e, 0]] = True
            marked[edges[e, 1]] = True
    accv = np.zeros((V, 3))
    for t in range(F):
        w = area[t]
        for k in range(3):
            p = fv[t, k]
            if not marked[p]:
                accv[p, 0] += w * fn[t, 0]
                accv[p, 1] += w * fn[t, 1]
                accv[p, 2] += w * fn[t, 2]
    parent = np.arange(3 * F)
    for e in range(E):
        if smooth[e]:
            t0, t1 = foe[e, 0], foe[e, 1]
            if marked[edges[e, 0]]:
                r0, r1 = _find(parent, 3 * t0 + ka[e]), _find(parent, 3 * t1 + ka2[e])
                if r0 != r1:
                    parent[max(r0, r1)] = min(r0, r1)
            if marked[edges[e, 1]]:
                r0, r1 = _find(parent, 3 * t0 + kb[e]), _find(parent, 3 * t1 + kb2[e])
                if r0 != r1:
                    parent[max(r0, r1)] = min(r0, r1)
    accc = np.zeros((3 * F, 3))
    for t in range(F):
        for k in range(3):
            if marked[fv[t, k]]:
                rc = _find(parent, 3 * t + k)
                w = area[t]
                accc[rc, 0] += w * fn[t, 0]
                accc[rc, 1] += w * fn[t, 1]
                accc[rc, 2] += w * fn[t, 2]
    for p in range(V):
        ln = np.sqrt(accv[p, 0] ** 2 + accv[p, 1] ** 2 + accv[p, 2] ** 2)
        if ln > 0.0:
            accv[p, 0] /= ln
            accv[p, 1] /= ln
            accv[p, 2] /= ln
    cn = np.zeros((F, 3, 3))
    for t in range(F):
        for k in range(3):
            p = fv[t, k]
            if not marked[p]:
                cn[t, k, 0], cn[t, k, 1], cn[t, k, 2] = accv[p, 0], accv[p, 1], accv[p, 2]
            else:
                rc = _find(parent, 3 * t + k)
                ln = np.sqrt(accc[rc, 0] ** 2 + accc[rc, 1] ** 2 + accc[rc, 2] ** 2)
                if ln > 0.0:
                    cn[t, k, 0], cn[t, k, 1], cn[t, k, 2] = accc[rc, 0] / ln, accc[rc, 1] / ln, accc[rc, 2] / ln
    return cn, crease, boundary, smooth, ka, kb


@numba.njit(cache=True)
def _given_normals(v, fv, edges, foe, cos_crease, cn):
    """Edge flags for given corner normals; an edge is smooth where both faces agree on both ends' normals."""
    fn, area, crease, boundary, both, ka, kb, ka2, kb2 = _edge_flags(v, fv, edges, foe, cos_crease)
    E = edges.shape[0]
    smooth = np.zeros(E, np.bool_)
    for e in range(E):
        if both[e] and not crease[e]:
            t0, t1 = foe[e, 0], foe[e, 1]
            d = 0.0
            for c in range(3):
                d = max(d, abs(cn[t0, ka[e], c] - cn[t1, ka2[e], c]))
                d = max(d, abs(cn[t0, kb[e], c] - cn[t1, kb2[e], c]))
            smooth[e] = d < 1e-6
    return cn, crease, boundary, smooth, ka, kb


# ------------------------------------------------------------------------------------- silhouette segments
@numba.njit(cache=True)
def _g_at(px, py, pz, nx, ny, nz, eye, fwd, ortho):
    ln = np.sqrt(nx * nx + ny * ny + nz * nz)
    if ln == 0.0:
        return 0.0
    if ortho:
        return -(nx * fwd[0] + ny * fwd[1] + nz * fwd[2]) / ln
    dx, dy, dz = eye[0] - px, eye[1] - py, eye[2] - pz
    ld = np.sqrt(dx * dx + dy * dy + dz * dz)
    if ld == 0.0:
        return 0.0
    return (nx * dx + ny * dy + nz * dz) / (ln * ld)


@numba.njit(cache=True)
def _grid_index(i, j, r):
    """Index of sub-vertex (i, j) (barycentrics ((r − i − j)/r, i/r, j/r)) in a face's grid."""
    return j * (r + 1) - (j * (j - 1)) // 2 + i


# ------------------------------------------------------------------------------------------- smooth patch
@numba.njit([_SIG_PN_AT], cache=True)
def _pn_at(v, fv, cn, t, k0, k1, k2, b0, b1, b2, out):
    """Point and normal of face ``t``'s smooth patch at barycentrics ``(b0, b1, b2)`` of its corners
    ``(k0, k1, k2)``: ``out[0:3]`` the point, ``out[3:6]`` the (unnormalised) normal.

    The point is the cubic Bézier triangle of PN triangles (Vlachos et al. 2001): each edge third is
    projected onto the tangent plane of its nearer corner. The normal is the linear (Phong) blend of the
    corner normals. Along a side (one barycentric exactly 0) both depend on that side's two corners only, so
    with the corners given in the same order the two faces of an edge compute the very same numbers.
    """
    i0, i1, i2 = fv[t, k0], fv[t, k1], fv[t, k2]
    # w_ab = (P_b − P_a) · N_a: how far the edge leaves the tangent plane at a
    w01 = w10 = w12 = w21 = w20 = w02 = 0.0
    l01 = l12 = l20 = 0.0
    for c in range(3):
        e01 = v[i1, c] - v[i0, c]
        e12 = v[i2, c] - v[i1, c]
        e20 = v[i0, c] - v[i2, c]
        n0, n1, n2 = cn[t, k0, c], cn[t, k1, c], cn[t, k2, c]
        w01 += e01 * n0
        w10 -= e01 * n1
        w12 += e12 * n1
        w21 -= e12 * n2
        w20 += e20 * n2
        w02 -= e20 * n0
        l01 += e01 * e01
        l12 += e12 * e12
        l20 += e20 * e20
    # at most _PN_TILT out of the tangent plane: bounds the bulge where a corner normal is far off the face
    l01, l12, l20 = _PN_TILT * np.sqrt(l01), _PN_TILT * np.sqrt(l12), _PN_TILT * np.sqrt(l20)
    w01, w10 = min(max(w01, -l01), l01), min(max(w10, -l01), l01)
    w12, w21 = min(max(w12, -l12), l12), min(max(w21, -l12), l12)
    w20, w02 = min(max(w20, -l20), l20), min(max(w02, -l20), l20)
    for c in range(3):
        p0, p1, p2 = v[i0, c], v[i1, c], v[i2, c]
        n0, n1, n2 = cn[t, k0, c], cn[t, k1, c], cn[t, k2, c]
        c210 = (2.0 * p0 + p1 - w01 * n0) / 3.0
        c120 = (2.0 * p1 + p0 - w10 * n1) / 3.0
        c021 = (2.0 * p1 + p2 - w12 * n1) / 3.0
        c012 = (2.0 * p2 + p1 - w21 * n2) / 3.0
        c102 = (2.0 * p2 + p0 - w20 * n2) / 3.0
        c201 = (2.0 * p0 + p2 - w02 * n0) / 3.0
        e = (c210 + c120 + c021 + c012 + c102 + c201) / 6.0
        c111 = e + 0.5 * (e - (p0 + p1 + p2) / 3.0)
        # the side (k0, k1) first: terms with b2 = 0 then add exact zeros
        out[c] = (
            p0 * b0 * b0 * b0 + p1 * b1 * b1 * b1 + 3.0 * (c210 * b0 * b0 * b1 + c120 * b0 * b1 * b1)
            + p2 * b2 * b2 * b2 + 3.0 * (c021 * b1 * b1 * b2 + c012 * b1 * b2 * b2 + c102 * b2 * b2 * b0
                                         + c201 * b2 * b0 * b0) + 6.0 * c111 * b0 * b1 * b2
        )  # fmt: skip
        out[3 + c] = n0 * b0 + n1 * b1 + n2 * b2


@numba.njit(cache=True)
def _face_grid(t, v, fv, cn, eye, fwd, ortho, r, g):
    """``g`` at every sub-vertex of face ``t``, at the point and normal of its smooth patch (:func:`_pn_at`).

    Sub-vertices on a side are evaluated with that side's two corners in the order of their welded ids, so both
    faces of a smooth edge get the very same numbers."""
    buf = np.empty(6)
    for j in range(r + 1):
        for i in range(r + 1 - j):
            k = _grid_index(i, j, r)
            if i == 0 and j == 0:
                corner = 0
            elif i == r:
                corner = 1
            elif j == r:
                corner = 2
            else:
                corner = -1
            if corner >= 0:
                p = fv[t, corner]
                g[k] = _g_at(v[p, 0], v[p, 1], v[p, 2], cn[t, corner, 0], cn[t, corner, 1], cn[t, corner, 2],
                             eye, fwd, ortho)  # fmt: skip
                continue
            side, u = -1, 0
            if j == 0:
                side, u = 0, i
            elif i + j == r:
                side, u = 1, j
            elif i == 0:
                side, u = 2, r - j
            if side >= 0:
                c0, c1 = side, (side + 1) % 3
                if fv[t, c0] > fv[t, c1]:
                    c0, c1 = c1, c0
                    u = r - u
                _pn_at(v, fv, cn, t, c0, c1, 3 - c0 - c1, (r - u) / r, u / r, 0.0, buf)
            else:
                b1, b2 = i / r, j / r
                _pn_at(v, fv, cn, t, 0, 1, 2, 1.0 - b1 - b2, b1, b2, buf)
            g[k] = _g_at(buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], eye, fwd, ortho)
    return


@numba.njit(cache=True)
def _pn_points(v, fv, cn, face, bary):
    """Points of the faces' smooth patches at barycentrics. ``(N,), (N, 3) -> (N, 3)``."""
    N = face.shape[0]
    out = np.empty((N, 3))
    for q in numba.prange(N):
        buf = np.empty(6)
        _pn_at(v, fv, cn, face[q], 0, 1, 2, bary[q, 0], bary[q, 1], bary[q, 2], buf)
        out[q, 0], out[q, 1], out[q, 2] = buf[0], buf[1], buf[2]
    return out


@numba.njit(cache=True)
def _corner_signs_differ(t, v, fv, cn, eye, fwd, ortho):
    s = 0
    for k in range(3):
        p = fv[t, k]
        if _g_at(v[p, 0], v[p, 1], v[p, 2], cn[t, k, 0], cn[t, k, 1], cn[t, k, 2], eye, fwd, ortho) > 0.0:
            s += 1
    return 0 < s < 3


@numba.njit(cache=True)
def _sil_count(v, fv, fe, cn, eye, fwd, ortho, r):
    """Number of silhouette segments in each face."""
    F = fv.shape[0]
    out = np.zeros(F, np.int64)
    nv = (r + 1) * (r + 2) // 2
    for t in numba.prange(F):
        if fe[t, 0] < 0:
            continue
        if r == 1:
            out[t] = 1 if _corner_signs_differ(t, v, fv, cn, eye, fwd, ortho) else 0
            continue
        g = np.empty(nv)
        _face_grid(t, v, fv, cn, eye, fwd, ortho, r, g)
        n = 0
        for j in range(r):
            for i in range(r - j):
                a, b, c = g[_grid_index(i, j, r)] > 0, g[_grid_index(i + 1, j, r)] > 0, g[_grid_index(i, j + 1, r)] > 0
                if not (a == b and b == c):
                    n += 1
                if i + j < r - 1:
                    d = g[_grid_index(i + 1, j + 1, r)] > 0
                    if not (b == d and d == c):
                        n += 1
        out[t] = n
    return out


@numba.njit([_SIG_NODE], cache=True)
def _side_node(t, side, k, r, fv, fe, smooth, E):
    """Node id of sub-edge ``k`` (counted from the side's first corner) of a face side."""
    c0, c1 = side, (side + 1) % 3
    kk = k if fv[t, c0] < fv[t, c1] else r - 1 - k
    e = fe[t, side]
    if smooth[e]:
        return e * r + kk
    return E * r + (3 * t + side) * r + kk


@numba.njit([_SIG_SUB_EDGE], cache=True)
def _sub_edge_node(fam, i, j, t, r, fv, fe, smooth, E, F):
    """Node id of a sub-edge: family 0 (i,j)-(i+1,j), 1 (i,j)-(i,j+1), 2 (i+1,j)-(i,j+1)."""
    if fam == 0 and j == 0:
        return _side_node(t, 0, i, r, fv, fe, smooth, E)
    if fam == 1 and i == 0:
        return _side_node(t, 2, r - 1 - j, r, fv, fe, smooth, E)
    if fam == 2 and i + j == r - 1:
        return _side_node(t, 1, j, r, fv, fe, smooth, E)
    T = r * (r + 1) // 2
    return E * r + 3 * F * r + t * 3 * T + fam * T + j * r - (j * (j - 1)) // 2 + i


@numba.njit(cache=True)
def _emit_sub(out_i, t, r, g, ia, ja, ib, jb, ic, jc, nab, nbc, nca, sf, sb, sn0, sn1):
    """One segment across sub-triangle (A, B, C) with sub-edge nodes AB, BC, CA; False if no sign change."""
    ga, gb, gc = g[_grid_index(ia, ja, r)], g[_grid_index(ib, jb, r)], g[_grid_index(ic, jc, r)]
    sa, sbb, sc = ga > 0, gb > 0, gc > 0
    if sa == sbb and sbb == sc:
        return False
    # the two crossed sub-edges, as (end X, end Y, node)
    m = 0
    for e in range(3):
        if e == 0:
            s0, s1, g0, g1, i0, j0, i1, j1, node = sa, sbb, ga, gb, ia, ja, ib, jb, nab
        elif e == 1:
            s0, s1, g0, g1, i0, j0, i1, j1, node = sbb, sc, gb, gc, ib, jb, ic, jc, nbc
        else:
            s0, s1, g0, g1, i0, j0, i1, j1, node = sc, sa, gc, ga, ic, jc, ia, ja, nca
        if s0 == s1:
            continue
        tau = g0 / (g0 - g1)
        tau = min(max(tau, 0.0), 1.0)
        x1 = ((1.0 - tau) * i0 + tau * i1) / r
        x2 = ((1.0 - tau) * j0 + tau * j1) / r
        sb[out_i, m, 0] = max(1.0 - x1 - x2, 0.0)
        sb[out_i, m, 1] = x1
        sb[out_i, m, 2] = x2
        if m == 0:
            sn0[out_i] = node
        else:
            sn1[out_i] = node
        m += 1
    sf[out_i] = t
    return True


@numba.njit(cache=True)
def _sil_fill(v, fv, fe, cn, smooth, eye, fwd, ortho, r, offs, E, F):
    """Silhouette segments: face, barycentrics of both ends ``(S, 2, 3)``, end node ids."""
    S = offs[-1]
    sf = np.empty(S, np.int64)
    sb = np.zeros((S, 2, 3))
    sn0 = np.empty(S, np.int64)
    sn1 = np.empty(S, np.int64)
    nv = (r + 1) * (r + 2) // 2
    for t in numba.prange(F):
        if offs[t + 1] == offs[t]:
            continue
        g = np.empty(nv)
        _face_grid(t, v, fv, cn, eye, fwd, ortho, r, g)
        o = offs[t]
        for j in range(r):
            for i in range(r - j):
                nh = _sub_edge_node(0, i, j, t, r, fv, fe, smooth, E, F)
                nd = _sub_edge_node(2, i, j, t, r, fv, fe, smooth, E, F)
                nvv = _sub_edge_node(1, i, j, t, r, fv, fe, smooth, E, F)
                if _emit_sub(o, t, r, g, i, j, i + 1, j, i, j + 1, nh, nd, nvv, sf, sb, sn0, sn1):
                    o += 1
                if i + j < r - 1:
                    n1 = _sub_edge_node(1, i + 1, j, t, r, fv, fe, smooth, E, F)
                    n2 = _sub_edge_node(0, i, j + 1, t, r, fv, fe, smooth, E, F)
                    if _emit_sub(o, t, r, g, i + 1, j, i + 1, j + 1, i, j + 1, n1, n2, nd, sf, sb, sn0, sn1):
                        o += 1
    return sf, sb, sn0, sn1


# ------------------------------------------------------------------------------------------------ chaining
@numba.njit(cache=True)
def _walk(n0, n1, N):
    """Chain segments through shared nodes. Returns segment order, flip (walked end 1 -> end 0), chain
    offsets ``(C + 1,)`` into the order and closed flags; chains end at nodes of degree other than 2."""
    S = n0.shape[0]
    ptr, inc = incidence_csr(N, n0, n1)
    used = np.zeros(S, np.bool_)
    order = np.empty(S, np.int64)
    flip = np.zeros(S, np.bool_)
    cstart = np.empty(S + 1, np.int64)
    closed = np.zeros(S, np.bool_)
    n_out = 0
    n_ch = 0
    for phase in range(2):
        for node0 in range(N):
            d = ptr[node0 + 1] - ptr[node0]
            if phase == 0 and d == 2:
                continue
            for q in range(ptr[node0], ptr[node0 + 1]):
                s0 = inc[q]
                if used[s0]:
                    continue
                cstart[n_ch] = n_out
                node = node0
                s = s0
                while True:
                    used[s] = True
                    order[n_out] = s
                    fl = n0[s] != node
                    flip[n_out] = fl
                    n_out += 1
                    node = n0[s] if fl else n1[s]
                    if ptr[node + 1] - ptr[node] != 2:
                        break
                    a, b = inc[ptr[node]], inc[ptr[node] + 1]
                    nxt = b if a == s else a
                    if used[nxt]:
                        if phase == 1 and node == node0:
                            closed[n_ch] = True
                        break
                    s = nxt
                n_ch += 1
    cstart[n_ch] = n_out
    return order, flip, cstart[: n_ch + 1], closed[:n_ch]


# ------------------------------------------------------------------------------------ visibility, resampling
@numba.njit(cache=True)
def _shares_vertex(fv, a, b):
    for i in range(3):
        for j in range(3):
            if fv[a, i] == fv[b, j]:
                return True
    return False


@numba.njit(cache=True)
def _sample_visible(x, y, z, t, kind, fv, depth, face_id, tol, t2):
    H, W = face_id.shape
    xf, yf = np.floor(x), np.floor(y)
    if not (0.0 <= xf < W and 0.0 <= yf < H):
        return False
    px, py = int(xf), int(yf)
    zlim = z - tol
    for qy in range(max(py - 1, 0), min(py + 2, H)):
        for qx in range(max(px - 1, 0), min(px + 2, W)):
            q = face_id[qy, qx]
            if q < 0:
                if kind != 1:  # CREASE: never on the outline
                    return True
            elif q == t or q == t2 or depth[qy, qx] >= zlim:
                return True
            elif kind == 0 and _shares_vertex(fv, q, t):
                return True
    return False


@numba.njit(cache=True)
def _visible_resample(order, flip, cstart, cclosed, ckind, s_face, s_b, xy, z, xy_o, z_o, fv, depth, face_id,
                      ortho, foot, znear, spacing, min_len, min_inner):  # fmt: skip
    """Visible runs of every chain, resampled by arc length.

    ``xy, z`` are the segment ends on the flat faces (what the buffers were rasterised from: visibility is
    sampled there), ``xy_o, z_o`` where the line is drawn (the smooth patch; the same arrays when unrefined):
    arc lengths, spacing and the returned positions follow those. A point at parameter ``u`` of a segment is
    looked up at the flat point of the same parameter (and so is the background test of short inner pieces).
    Returns per point its position, depth, face and barycentrics, and the chain offsets, closed flags and kinds.
    """
    C = cstart.shape[0] - 1
    H, W = face_id.shape
    # upper bound on output points
    total_len = 0.0
    n_samp = 0
    for q in range(order.shape[0]):
        s = order[q]
        ln = np.sqrt((xy_o[s, 1, 0] - xy_o[s, 0, 0]) ** 2 + (xy_o[s, 1, 1] - xy_o[s, 0, 1]) ** 2)
        lf = np.sqrt((xy[s, 1, 0] - xy[s, 0, 0]) ** 2 + (xy[s, 1, 1] - xy[s, 0, 1]) ** 2)
        if not (np.isfinite(ln) and np.isfinite(lf)) or min(z[s, 0], z[s, 1], z_o[s, 0], z_o[s, 1]) <= znear:
            ln = lf = 0.0
        total_len += ln
        n_samp += int(np.ceil(max(ln, lf) / 0.5)) + 1
    P_max = int(total_len / spacing) + 4 * n_samp + 8
    o_xy = np.empty((P_max, 2))
    o_fxy = np.empty((P_max, 2))
    o_z = np.empty(P_max)
    o_face = np.empty(P_max, np.int64)
    o_bary = np.empty((P_max, 3))
    o_start = np.empty(n_samp + C + 2, np.int64)
    o_closed = np.zeros(n_samp + C + 1, np.bool_)
    o_kind = np.zeros(n_samp + C + 1, np.int8)
    n_p = 0
    n_c = 0
    o_start[0] = 0
    for c in range(C):
        q0, q1 = cstart[c], cstart[c + 1]
        m = q1 - q0
        kind = ckind[c]
        # per oriented segment: screen ends, depths, cumulative arc length
        A = np.empty((m, 2))  # drawn ends (arc length, output)
        B = np.empty((m, 2))
        za = np.empty(m)
        zb = np.empty(m)
        Af = np.empty((m, 2))  # flat ends (visibility)
        Bf = np.empty((m, 2))
        zfa = np.empty(m)
        zfb = np.empty(m)
        nks = np.empty(m, np.int64)
        ok = np.empty(m, np.bool_)
        cum = np.empty(m + 1)
        cum[0] = 0.0
        ns = 0
        for k in range(m):
            s = order[q0 + k]
            e0, e1 = (1, 0) if flip[q0 + k] else (0, 1)
            A[k, 0], A[k, 1], B[k, 0], B[k, 1] = xy_o[s, e0, 0], xy_o[s, e0, 1], xy_o[s, e1, 0], xy_o[s, e1, 1]
            za[k], zb[k] = z_o[s, e0], z_o[s, e1]
            Af[k, 0], Af[k, 1], Bf[k, 0], Bf[k, 1] = xy[s, e0, 0], xy[s, e0, 1], xy[s, e1, 0], xy[s, e1, 1]
            zfa[k], zfb[k] = z[s, e0], z[s, e1]
            ok[k] = (min(za[k], zb[k], zfa[k], zfb[k]) > znear and np.isfinite(A[k, 0]) and np.isfinite(B[k, 0])
                     and np.isfinite(Af[k, 0]) and np.isfinite(Bf[k, 0]))  # fmt: skip
            ln = np.sqrt((B[k, 0] - A[k, 0]) ** 2 + (B[k, 1] - A[k, 1]) ** 2) if ok[k] else 0.0
            lf = np.sqrt((Bf[k, 0] - Af[k, 0]) ** 2 + (Bf[k, 1] - Af[k, 1]) ** 2) if ok[k] else 0.0
            cum[k + 1] = cum[k] + ln
            nks[k] = max(1, int(np.ceil(max(ln, lf) / _STEP_PX)))
            ns += nks[k] + 1
        L = cum[m]
        closed = cclosed[c]
        # visibility samples: arc position and flag
        sp = np.empty(ns + 1)
        sv = np.empty(ns + 1, np.bool_)
        n = 0
        for k in range(m):
            ln = cum[k + 1] - cum[k]
            nk = nks[k]
            s = order[q0 + k]
            t = s_face[s]
            last_seg = k == m - 1
            n_here = nk + 1 if (last_seg and not closed) else nk
            for i in range(n_here):
                u = i / nk
                if not ok[k]:
                    vis = False
                else:
                    x = Af[k, 0] + u * (Bf[k, 0] - Af[k, 0])
                    y = Af[k, 1] + u * (Bf[k, 1] - Af[k, 1])
                    if ortho:
                        zz = zfa[k] + u * (zfb[k] - zfa[k])
                        tol = _TOL_PX * foot + 1e-6 * zz
                    else:
                        zz = 1.0 / ((1.0 - u) / zfa[k] + u / zfb[k])
                        tol = _TOL_PX * foot * zz + 1e-6 * zz
                    vis = _sample_visible(x, y, zz, t, kind, fv, depth, face_id, tol, -1)
                sp[n] = cum[k] + u * ln
                sv[n] = vis
                n += 1
        if n == 0 or L <= 0.0:
            continue
        # visible runs [ra, rb] in arc length; a run ends halfway to the neighbouring hidden sample
        all_vis = True
        any_vis = False
        for i in range(n):
            all_vis = all_vis and sv[i]
            any_vis = any_vis or sv[i]
        if not any_vis:
            continue
        runs_a = np.empty(n + 1)
        runs_b = np.empty(n + 1)
        nr = 0
        if closed and all_vis:
            runs_a[0], runs_b[0] = 0.0, L
            nr = 1
        else:
            i = 0
            while i < n:
                if not sv[i]:
                    i += 1
                    continue
                j = i
                while j + 1 < n and sv[j + 1]:
                    j += 1
                a = 0.5 * (sp[i] + sp[i - 1]) if i > 0 else sp[0]
                if i == 0 and closed:
                    a = 0.5 * (sp[n - 1] - L)  # halfway back to the last sample, before the start
                if j + 1 < n:
                    b = 0.5 * (sp[j] + sp[j + 1])
                elif closed:
                    b = 0.5 * (sp[j] + L)
                else:
                    b = sp[j]
                runs_a[nr], runs_b[nr] = a, b
                nr += 1
                i = j + 1
            # a closed chain's run through its start: merge the last run with the first
            if closed and nr >= 2 and sv[0] and sv[n - 1]:
                runs_a[0] = runs_a[nr - 1] - L
                nr -= 1
        for ri in range(nr):
            a, b = runs_a[ri], runs_b[ri]
            is_loop = closed and all_vis
            length = b - a
            if length < min_len:
                continue
            if is_loop:
                nseg = max(3, int(np.round(length / spacing)))
                npts = nseg
            else:
                nseg = max(1, int(np.round(length / spacing)))
                npts = nseg + 1
            p0 = n_p
            for i in range(npts):
                sa = a + length * i / nseg
                if closed:
                    sa = sa % L
                    if sa < 0.0:
                        sa += L
                sa = min(max(sa, 0.0), L)
                # segment holding arc position sa (binary search on cum)
                lo, hi = 0, m - 1
                while lo < hi:
                    mid = (lo + hi + 1) // 2
                    if cum[mid] <= sa:
                        lo = mid
                    else:
                        hi = mid - 1
                k = lo
                while k < m - 1 and cum[k + 1] - cum[k] <= 0.0 and cum[k + 1] <= sa:
                    k += 1
                ln = cum[k + 1] - cum[k]
                u = (sa - cum[k]) / ln if ln > 0.0 else 0.0
                u = min(max(u, 0.0), 1.0)
                s = order[q0 + k]
                if ortho:
                    u3 = u
                    zz = za[k] + u * (zb[k] - za[k])
                else:
                    den = (1.0 - u) * zb[k] + u * za[k]
                    u3 = u * za[k] / den if den != 0.0 else u
                    zz = 1.0 / ((1.0 - u) / za[k] + u / zb[k])
                e0, e1 = (1, 0) if flip[q0 + k] else (0, 1)
                o_xy[n_p, 0] = A[k, 0] + u * (B[k, 0] - A[k, 0])
                o_xy[n_p, 1] = A[k, 1] + u * (B[k, 1] - A[k, 1])
                o_fxy[n_p, 0] = Af[k, 0] + u * (Bf[k, 0] - Af[k, 0])
                o_fxy[n_p, 1] = Af[k, 1] + u * (Bf[k, 1] - Af[k, 1])
                o_z[n_p] = zz
                o_face[n_p] = s_face[s]
                tot = 0.0
                for cc in range(3):
                    bv = (1.0 - u3) * s_b[s, e0, cc] + u3 * s_b[s, e1, cc]
                    bv = max(bv, 0.0)
                    o_bary[n_p, cc] = bv
                    tot += bv
                for cc in range(3):
                    o_bary[n_p, cc] /= tot
                n_p += 1
            # drop short inner silhouettes that nowhere touch the background
            if kind == 0 and min_inner > 0.0 and length < min_inner:
                touch = False
                for i in range(p0, n_p):
                    px, py = int(np.floor(o_fxy[i, 0])), int(np.floor(o_fxy[i, 1]))
                    if not (0 <= px < W and 0 <= py < H):
                        touch = True
                        break
                    for qy in range(max(py - 1, 0), min(py + 2, H)):
                        for qx in range(max(px - 1, 0), min(px + 2, W)):
                            if face_id[qy, qx] < 0:
                                touch = True
                    if touch:
                        break
                if not touch:
                    n_p = p0
                    continue
            o_closed[n_c] = is_loop
            o_kind[n_c] = kind
            n_c += 1
            o_start[n_c] = n_p
    return (o_xy[:n_p].copy(), o_z[:n_p].copy(), o_face[:n_p].copy(), o_bary[:n_p].copy(),
            o_start[: n_c + 1].copy(), o_closed[:n_c].copy(), o_kind[:n_c].copy())  # fmt: skip
