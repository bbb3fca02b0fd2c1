"""Semi-automatic correspondence (paper §3.2, DESIGN §4 (2)): a few anchors become dense matched curves.

The user places a few **anchors**, each a mesh point paired with a drawing position. Here:

1. **Snap.** Each anchor's mesh point, projected at the example frame, must be visible (a depth test
   against the renderer's buffers). It snaps to the nearest point of a visible line chain within
   ``snap_mesh_px`` (preferring chain points on the anchor's own triangles); one that finds no line is
   kept as it is and reported (:class:`SnapWarning`), not moved. On the drawing side it snaps to the
   nearest skeleton pixel of the ink within ``snap_ink_px`` (refined to the ink's centre line); no ink
   there is an error, as are two anchors at the same place.
2. **Order.** The chain points form a graph: consecutive points of each chain are joined, and where a
   chain *breaks* (an open end within ``bridge_px`` of another chain: a junction, a visibility split) a
   bridge joins it to the other chain. Two anchors are **consecutive** when the shortest path between
   them over this graph passes no other anchor; anchors on the same chain are thus ordered by their
   position along it, and anchors whose lines do not meet start new curves.
3. **Mesh-side curve**: the path's chain points. Across a bridge the path follows the shortest path over
   the mesh's own edges (lengths measured in the image, ``scipy.sparse.csgraph``) between the two mesh
   points.
4. **Drawing-side curve**: a minimal-cost path (``skimage.graph.MCP_Geometric``) between the two snapped
   drawing positions, on a cost image that is small on the ink's skeleton and grows with the distance
   from it, plus a term pulling toward the mesh curve mapped onto the two anchors by a similarity
   transform; pixels farther than a band around that mapped curve are impassable.
5. **Pairs**: both curves are parametrised by arc length and paired every ``spacing_px`` of the mesh
   curve. A mesh-side sample between two chain points is a barycentric point of the triangle they share
   (exact), else the nearer chain point. Each curve gets fit statistics (mean distance of the traced
   path from the ink, the fraction and the longest stretch of it off the ink, length ratio and shape
   deviation against the mapped mesh curve); a curve that does not follow the ink — or that bridges
   across a part off the ink, farther than the drawing's own gaps justify or away from the line's course
   (:mod:`drawover.stylize.ink_gaps`) — is reported and its pairs left out. The anchors are always kept.

All positions are image pixels (x right, y down, origin at the top-left corner); scikit-image's
(row, col) indices are converted at the calls (``row = y - 0.5``, ``col = x - 0.5`` for pixel centres).

The line chains come from :func:`drawover.view.silhouettes.extract_chains` (a ``ChainSet``), or, where
that is not available, from the renderer's face-pair lines through :func:`chains_from_lines`; anything
with the same attributes works (:class:`ChainLike`).
"""

from __future__ import annotations

import dataclasses
import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numba
import numpy as np

from drawover.errors import BadShotError
from drawover.geometry.graph import incidence_csr
from drawover.io.drawing import Drawing
from drawover.shot.model import Anchor
from drawover.stylize.ink_gaps import bridge_stretches, gap_bound_px, off_ink_stretches, stroke_gaps
from drawover.view.camera import Camera
from drawover.view.lines import LineSet, LineTopology, _visible
from drawover.view.raster import RasterBuffers
from drawover.view.silhouettes import ChainSet

__all__ = [
    "AnchorSnap",
    "ChainLike",
    "CorrespondOptions",
    "Correspondences",
    "CurveFit",
    "LineChains",
    "SnapWarning",
    "anchor_mesh_points",
    "chains_from_lines",
    "correspond",
    "correspond_auto",
    "InkCentres",
    "correspondence_image",
    "ink_centres",
    "interpolate_mesh_points",
    "snap_lines_to_ink",
]


# --------------------------------------------------------------------------------------------------
# Chains
# --------------------------------------------------------------------------------------------------


class ChainLike(Protocol):
    """What :func:`correspond` reads from a chain set (``drawover.view.silhouettes.ChainSet``)."""

    xy: np.ndarray  # (P, 2) pixels
    depth: np.ndarray  # (P,)
    vertex: np.ndarray  # (P, 3) int64
    bary: np.ndarray  # (P, 3) float64
    start: np.ndarray  # (C + 1,) CSR offsets
    closed: np.ndarray  # (C,) bool


LineChains = ChainSet
"""Chains built from the renderer's face-pair lines (:func:`chains_from_lines`) are ordinary ``ChainSet``s."""


def chains_from_lines(lines: LineSet, camera: Camera, vertices_world: np.ndarray) -> LineChains:
    """Chain the segments of a :class:`~drawover.view.lines.LineSet` into ordered point chains.

    Segment ends at the same image position (to 1/1000 px) are one point; points where other than two
    segments meet end their chains.

    Parameters
    ----------
    lines : LineSet
        Visible segments of a posed mesh (``render_buffers(...).lines``).
    camera : Camera
    vertices_world : (V, 3) float
        The posed vertices the lines were found on.

    Returns
    -------
    LineChains
    """
    S = len(lines)
    if S == 0:
        z = np.zeros
        return LineChains(z((0, 2)), z(0), z((0, 3), np.int64), z((0, 3)), np.zeros(1, np.int64),
                          z(0, bool), z(0, np.int8))  # fmt: skip
    ends = lines.segments.reshape(-1, 2)
    key = np.round(ends * 1000.0).astype(np.int64)
    _, first, node = np.unique(key[:, 0] * 4_000_000_007 + key[:, 1], return_index=True, return_inverse=True)
    node = node.reshape(-1)
    ea, eb = node[0::2], node[1::2]
    keep = ea != eb
    order, starts, closed, seg_of = _walk_chains(len(first), ea[keep].astype(np.int64), eb[keep].astype(np.int64))
    edge = np.repeat(lines.edge, 2, axis=0)[first]  # (n_nodes, 2)
    t = lines.t.reshape(-1)[first]
    vertex = np.stack([edge[:, 0], edge[:, 1], edge[:, 0]], axis=1)[order]
    bary = np.stack([1.0 - t, t, np.zeros_like(t)], axis=1)[order]
    xy = ends[first][order]
    world = interpolate_mesh_points(vertex, bary, np.asarray(vertices_world, dtype=np.float64))
    depth = camera.project(world)[1] if len(world) else np.zeros(0)
    kinds = lines.kind[np.flatnonzero(keep)[seg_of]] if len(seg_of) else np.zeros(0, np.int8)
    return LineChains(xy.astype(np.float64), np.asarray(depth, np.float64), vertex.astype(np.int64), bary,
                      starts, closed, kinds.astype(np.int8))  # fmt: skip


@numba.njit(cache=True, inline="always")
def _next_unused(off, adj, used, node):
    """The first edge at ``node`` (CSR ``off``/``adj``) not yet walked, or -1."""
    for kk in range(off[node], off[node + 1]):
        if not used[adj[kk]]:
            return adj[kk]
    return -1


@numba.njit(cache=True)
def _walk_chains(n_nodes, ea, eb):
    """Maximal paths (between nodes of degree != 2) and cycles of an undirected graph.

    Returns the node order, CSR chain starts, closed flags and one edge index per chain.
    """
    E = ea.shape[0]
    off, adj = incidence_csr(n_nodes, ea, eb)
    deg = off[1:] - off[:-1]
    used = np.zeros(E, np.bool_)
    order = np.empty(2 * E + n_nodes, np.int64)
    starts = np.empty(E + 1, np.int64)
    closed = np.empty(E, np.bool_)
    seg = np.empty(E, np.int64)
    n, c = 0, 0
    starts[0] = 0
    for v in range(n_nodes):
        if deg[v] == 2 or deg[v] == 0:
            continue
        for k in range(off[v], off[v + 1]):
            e = adj[k]
            if used[e]:
                continue
            seg[c] = e
            order[n] = v
            n += 1
            cur = v
            while True:
                used[e] = True
                nxt = eb[e] if ea[e] == cur else ea[e]
                order[n] = nxt
                n += 1
                cur = nxt
                if deg[cur] != 2:
                    break
                e = _next_unused(off, adj, used, cur)
                if e < 0:
                    break
            closed[c] = False
            c += 1
            starts[c] = n
    for e0 in range(E):
        if used[e0]:
            continue
        seg[c] = e0
        v = ea[e0]
        order[n] = v
        n += 1
        cur = v
        e = e0
        while True:
            used[e] = True
            nxt = eb[e] if ea[e] == cur else ea[e]
            if nxt == v:
                break
            order[n] = nxt
            n += 1
            cur = nxt
            e = _next_unused(off, adj, used, cur)
            if e < 0:
                break
        closed[c] = True
        c += 1
        starts[c] = n
    return order[:n].copy(), starts[: c + 1].copy(), closed[:c].copy(), seg[:c].copy()


# --------------------------------------------------------------------------------------------------
# Mesh points
# --------------------------------------------------------------------------------------------------


def anchor_mesh_points(points: Sequence[Anchor]) -> tuple[np.ndarray, np.ndarray]:
    """Anchors (a vertex, or ``t`` along an edge) as barycentric mesh points.

    Returns
    -------
    vertex : (N, 3) int64
    bary : (N, 3) float64
        The point is ``sum(bary[i] * V[vertex[i]])``; a vertex anchor is ``(v, v, v), (1, 0, 0)``.
    """
    n = len(points)
    vertex = np.zeros((n, 3), np.int64)
    bary = np.zeros((n, 3))
    if n == 0:
        return vertex, bary
    a = np.array([p.vertex if p.vertex is not None else p.edge[0] for p in points], dtype=np.int64)
    b = np.array([p.vertex if p.vertex is not None else p.edge[1] for p in points], dtype=np.int64)
    t = np.array([0.0 if p.vertex is not None else p.t for p in points], dtype=np.float64)
    vertex[:] = np.stack([a, b, a], axis=1)
    bary[:, 0], bary[:, 1] = 1.0 - t, t
    return vertex, bary


def interpolate_mesh_points(vertex: np.ndarray, bary: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per-vertex ``values (V, ...)`` at barycentric mesh points ``(N, 3), (N, 3)``. ``-> (N, ...)``."""
    v = np.asarray(values)
    if len(vertex) == 0:
        return np.zeros((0,) + v.shape[1:])
    b = np.asarray(bary, dtype=np.float64)
    out = b[:, 0].reshape((-1,) + (1,) * (v.ndim - 1)) * v[vertex[:, 0]]
    for k in (1, 2):
        out = out + b[:, k].reshape((-1,) + (1,) * (v.ndim - 1)) * v[vertex[:, k]]
    return out


# --------------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CorrespondOptions:
    """Knobs of :func:`correspond`.

    Attributes
    ----------
    snap_mesh_px : float
        An anchor snaps to the nearest visible line point within this distance of its projection.
    snap_ink_px : float
        ... and to the nearest ink (skeleton pixel) within this distance of its drawing position.
    same_place_px : float
        Two anchors closer than this (mesh side or drawing side, after snapping) are an error.
    bridge_px : float
        A chain's open end this close to another chain continues into it (a chain break).
    spacing_px : float
        Pair spacing along the mesh-side curve (2–4 px).
    band_px : (2,) tuple of float
        The drawing-side path stays within ``clip(band_fraction * chord, *band_px)`` of the mapped mesh curve.
    band_fraction : float
    ink_sigma_px : float
        Cost of a pixel at distance ``d`` from the skeleton: ``eps + (d / ink_sigma_px)^2`` (capped).
    pull : float
        Weight of the pull toward the mapped mesh curve, ``pull * (distance / band)^2``.
    max_ink_distance_px : float
        A traced curve whose mean distance from the ink exceeds this is not used.
    max_off_ink : float
        ... nor one with more than this fraction of its length off the ink (gaps are allowed for).
    max_off_ink_run_px : (2,) tuple of float
        ... nor one with a stretch off the ink longer than the drawing's gaps justify: 1.25 times the 90th
        percentile of the gaps measured in its strokes (:func:`~drawover.stylize.ink_gaps.stroke_gaps`), within
        these limits (:mod:`~drawover.stylize.ink_gaps`: a *bridge* across the body).
    cut_across_px : float
        ... nor one with a stretch off the ink longer than 6 px that leaves the course of the mesh curve mapped
        onto the anchors by more than ``max(cut_across_px, 0.3 * its length)``: a short cut across a part (a
        gap keeps to the line).
    length_ratio : (2,) tuple of float
        ... nor one whose length differs from the mapped mesh curve's by more than this ratio.
    max_winding : float
        ... nor one whose mesh-side curve is longer than this many times the distance between its ends:
        two anchors cannot say how such a winding line was redrawn (add one between them).
    max_scale : float
        ... nor one whose anchors are this many times farther apart (or closer) in the drawing than on the
        rendering: the line was redrawn as something else.
    max_deviation_px : (2,) tuple of float
        ... nor one whose traced ink differs in shape from the mesh curve mapped onto the anchors (mean
        distance between them) by more than ``max(a, b * length)``.
    smooth_px : float
        Both curves are parametrised by the arc length of their versions smoothed over this scale, so the
        zigzag of a coarse silhouette and the staircase of a pixel path do not skew the pairing.
    closest_px : float
        Where the mesh curve mapped onto the anchors passes within about this distance of the traced ink,
        a pair takes the ink point nearest to it rather than the arc-length one (see :func:`_pair_positions`);
        0 pairs by arc length only.
    refine_radius_px : tuple of float
        Refinement of the traced pairs (:func:`refine_correspondences`): one snapping pass per entry, each
        searching the ink this far around the warped lines (coarse to fine). Empty: no refinement, the traced
        pairs are used as they are.
    snap_angle_deg : float
        A warped line point only snaps to ink whose stroke direction is within this angle of the line's.
    snap_min_coherence : float
        Ink points whose skeleton is less line-like than this (junctions, blobs) skip the direction test.
    snap_beyond_px : float
        A warped point more than this far past the end of the nearest centre-line point (along the stroke:
        a gap, a stroke's end) does not snap.
    snap_ambiguity : float
        ... nor one whose ink has another warped line closer than this fraction of its own distance.
    snap_blob_fraction : float
        Ink blobs with less than this fraction of their centre line within the radius of some warped line
        (interior strokes) are not snapped to.
    refine_spacing_px : float
        Lattice spacing of the smooth field the refinement fits (:func:`refine_correspondences`).
    refine_bending : tuple of float (or one float)
        Weight of its bending energy, relative to the data: the first entry in the first fit (to the anchors
        and traced pairs) and in the fit after the first snapping pass, then one entry per pass (stiff first;
        the last entry serves any passes beyond).
    refine_anchor_weight : float
        Weight of each anchor in that fit, relative to one snapped line point (the anchors win).
    auto_radius_px : tuple of float
        ``anchors: "auto"`` (:func:`correspond_auto`): one snapping pass per entry, coarse to fine, starting
        from the identity field (after an optional global similarity).
    auto_bending : tuple of float
        The field's bending weight in the fit after each of those passes but the last (stiff first, so wrong
        snaps at the coarse radii do not bend it).
    auto_global_steps : int
        Robust ICP steps of the global similarity alignment of the lines to the ink centre line (0: none).
    auto_robust_px : float
        Scale of the Cauchy weights of every auto fit (global and field) and of the refinement's field fits:
        residuals beyond it count less.
    unsure_run_px : float
        A run of a line this long (arc length, pixels) with no ink support, or with two strokes competing
        for it, is reported as an ``"unsure"`` region (:class:`SnapWarning`).
    unsure_compete_px : float
        Two strokes compete for a snapped line point where a second stroke that no other line took, at least
        2 px across from the chosen one, was within this much of the chosen one's distance from where the line
        started (after the global alignment).
    """

    snap_mesh_px: float = 8.0
    snap_ink_px: float = 10.0
    same_place_px: float = 1.0
    bridge_px: float = 3.0
    spacing_px: float = 3.0
    band_px: tuple[float, float] = (10.0, 40.0)
    band_fraction: float = 0.3
    ink_sigma_px: float = 1.5
    pull: float = 9.0
    max_ink_distance_px: float = 1.5
    max_off_ink: float = 0.35
    max_off_ink_run_px: tuple[float, float] = (8.0, 30.0)
    cut_across_px: float = 3.0
    length_ratio: tuple[float, float] = (0.85, 1.18)
    max_winding: float = 2.2
    max_scale: float = 1.6
    max_deviation_px: tuple[float, float] = (4.0, 0.03)
    smooth_px: float = 3.0
    closest_px: float = 6.0
    refine_radius_px: tuple[float, ...] = (12.0, 8.0, 5.0, 3.0)
    snap_angle_deg: float = 35.0
    snap_min_coherence: float = 0.5
    snap_beyond_px: float = 1.0
    snap_ambiguity: float = 0.5
    snap_blob_fraction: float = 0.3
    refine_spacing_px: float = 16.0
    refine_bending: tuple[float, ...] = (30.0, 10.0, 3.0)
    refine_anchor_weight: float = 20.0
    auto_radius_px: tuple[float, ...] = (12.0, 8.0, 5.0, 3.0)
    auto_bending: tuple[float, ...] = (30.0, 10.0, 3.0)
    auto_global_steps: int = 10
    auto_robust_px: float = 3.0
    unsure_run_px: float = 24.0
    unsure_compete_px: float = 2.0


@dataclass(frozen=True)
class SnapWarning:
    """Something about an anchor or a curve that the user should look at; the run goes on.

    Attributes
    ----------
    kind : str
        ``"no_line_near"`` (the anchor's mesh point is not near a visible line: used as placed, no
        curves), ``"curve_rejected"`` (a traced curve does not follow the ink: its pairs are left out),
        ``"curve_failed"`` (no path along the ink between two anchors), ``"unsure"`` (``anchors: "auto"``:
        a region of the lines with little ink support or two strokes competing for it; add an anchor there),
        ``"anchor_hidden"`` (``pose: "auto"``: anchors hidden at the fitted pose, left out of the correspondence),
        ``"pairs_dropped"`` (the per-part guard, :mod:`drawover.stylize.guard`: the traced pairs of parts whose
        lines they moved away from the drawing were left out).
    anchors : tuple of int
        The anchor indices concerned.
    message : str
    distance_px : float
        The distance that was too large (nan where none applies; for ``"unsure"`` the length of line concerned).
    bbox : (4,) tuple of float or None
        ``(x0, y0, x1, y1)`` image box of the region concerned (``"unsure"``), pixels.
    chains : tuple of int
        The line chains concerned (``"unsure"``).
    """

    kind: str
    anchors: tuple[int, ...]
    message: str
    distance_px: float = float("nan")
    bbox: tuple[float, float, float, float] | None = None
    chains: tuple[int, ...] = ()

    def as_dict(self) -> dict:
        d = {"kind": self.kind, "anchors": list(self.anchors), "message": self.message}
        if np.isfinite(self.distance_px):
            d["distance_px"] = round(float(self.distance_px), 3)
        if self.bbox is not None:
            d["bbox"] = [round(float(v), 1) for v in self.bbox]
        if self.chains:
            d["chains"] = [int(c) for c in self.chains]
        return d


@dataclass(frozen=True, eq=False)
class AnchorSnap:
    """Where one anchor went.

    Attributes
    ----------
    index : int
        Position in the example's anchor list.
    mesh_xy_given, mesh_xy : (2,) float
        Projection of the anchor's mesh point, and of the line point it snapped to.
    xy_given, xy : (2,) float
        The drawing position given and the snapped one (on the ink's centre line).
    on_line : bool
        Whether it snapped to a line (False: used as placed; see the warnings).
    mesh_snap_px, ink_snap_px : float
        How far each side moved.
    """

    index: int
    mesh_xy_given: np.ndarray
    mesh_xy: np.ndarray
    xy_given: np.ndarray
    xy: np.ndarray
    on_line: bool
    mesh_snap_px: float
    ink_snap_px: float

    def as_dict(self) -> dict:
        return {"index": self.index, "on_line": self.on_line, "mesh_snap_px": round(self.mesh_snap_px, 3),
                "ink_snap_px": round(self.ink_snap_px, 3), "xy": [round(float(v), 2) for v in self.xy]}  # fmt: skip


@dataclass(frozen=True, eq=False)
class CurveFit:
    """One pair of matched curves between two consecutive anchors.

    Attributes
    ----------
    id : int
    anchors : (2,) tuple of int
        The anchors it runs between.
    pairs : int
        Dense pairs it contributes (0 if not used).
    used : bool
        Whether it passed the fit checks.
    mesh_length_px, drawing_length_px : float
        Arc lengths of the mesh-side curve (projected) and the traced drawing-side curve.
    length_ratio : float
        Drawing length over the length of the mesh curve mapped onto the anchors (1 = same length).
    ink_distance_px_mean, ink_distance_px_max : float
        Distance of the traced path from the ink (0 on a stroke; large across a gap).
    off_ink : float
        Fraction of the traced path farther than a pixel from any ink.
    off_ink_run_px : float
        Its longest stretch off the ink (arc length), pixels.
    bridges : int
        Chain breaks the mesh-side curve crosses (on mesh edges).
    mesh_curve, drawing_curve : (M, 2), (D, 2) float64
        The two polylines, pixels.
    shape_deviation_px : float
        Mean symmetric distance between the traced path and the mesh curve mapped onto the two anchors by
        a similarity: how much the drawn line's shape differs from the character's.
    snap_distance_px : float
        After refinement (:func:`snap_lines_to_ink`): mean distance between the curve's line points pushed
        through the last warp and the ink they snapped to (nan: not refined, or nothing snapped).
    snap_coverage : float
        ... and the fraction of its line points that found ink (the rest: gaps, rejected matches).

    Notes
    -----
    ``anchors == (-1, -1)``: a line that no pair of anchors spans, whose pairs all come from refinement
    (``mesh_curve`` is the whole chain, ``drawing_curve`` its snapped points).
    """

    id: int
    anchors: tuple[int, int]
    pairs: int
    used: bool
    mesh_length_px: float
    drawing_length_px: float
    length_ratio: float
    ink_distance_px_mean: float
    ink_distance_px_max: float
    off_ink: float
    bridges: int
    mesh_curve: np.ndarray = field(repr=False)
    drawing_curve: np.ndarray = field(repr=False)
    shape_deviation_px: float = float("nan")
    snap_distance_px: float = float("nan")
    snap_coverage: float = float("nan")
    off_ink_run_px: float = float("nan")

    def as_dict(self) -> dict:
        r = lambda x: round(float(x), 3)  # noqa: E731
        return {"id": self.id, "anchors": list(self.anchors), "pairs": self.pairs, "used": self.used,
                "mesh_length_px": r(self.mesh_length_px), "drawing_length_px": r(self.drawing_length_px),
                "length_ratio": r(self.length_ratio), "ink_distance_px_mean": r(self.ink_distance_px_mean),
                "ink_distance_px_max": r(self.ink_distance_px_max), "off_ink": r(self.off_ink),
                "bridges": self.bridges, "shape_deviation_px": r(self.shape_deviation_px),
                "snap_distance_px": r(self.snap_distance_px), "snap_coverage": r(self.snap_coverage),
                "off_ink_run_px": r(self.off_ink_run_px)}  # fmt: skip


@dataclass(frozen=True, eq=False)
class Correspondences:
    """Mesh points paired with drawing positions: the snapped anchors first, then every curve's pairs.

    Attributes
    ----------
    vertex : (N, 3) int64
    bary : (N, 3) float64
        Mesh points ``sum(bary * V[vertex])``.
    xy : (N, 2) float64
        Drawing positions, pixels.
    mesh_xy : (N, 2) float64
        The mesh points' projections at the example frame.
    curve : (N,) int64
        Curve id of each pair (:attr:`curves`), ``-1`` for the anchors themselves.
    anchor : (N,) int64
        Anchor index of the anchor rows, ``-1`` for curve pairs.
    curves : tuple of CurveFit
    anchors : tuple of AnchorSnap
    warnings : tuple of SnapWarning
    chain_curve : (P,) int64 or None
        Curve id of every point of the line chains they were found on (-1: on no curve).
    """

    vertex: np.ndarray
    bary: np.ndarray
    xy: np.ndarray
    mesh_xy: np.ndarray
    curve: np.ndarray
    anchor: np.ndarray
    curves: tuple[CurveFit, ...] = ()
    anchors: tuple[AnchorSnap, ...] = ()
    warnings: tuple[SnapWarning, ...] = ()
    chain_curve: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def n_pairs(self) -> int:
        """Dense pairs from the curves (rows that are not anchors)."""
        return int(np.count_nonzero(self.curve >= 0))

    def report(self) -> dict:
        """JSON-ready summary: pairs per curve and their fit, anchor snapping, warnings."""
        return {
            "traced_pairs": self.n_pairs,
            "curves": [c.as_dict() for c in self.curves],
            "anchor_snaps": [a.as_dict() for a in self.anchors],
            "warnings": [w.as_dict() for w in self.warnings],
        }


def _empty_correspondences(warnings=()) -> Correspondences:
    z = np.zeros
    return Correspondences(z((0, 3), np.int64), z((0, 3)), z((0, 2)), z((0, 2)), z(0, np.int64), z(0, np.int64),
                           warnings=tuple(warnings))  # fmt: skip


# --------------------------------------------------------------------------------------------------
# Per-drawing memo
# --------------------------------------------------------------------------------------------------

_MEMO: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_MEMO_LOCK = threading.Lock()
_MEMO_CURVES = 512
"""Traced curves kept per drawing (an editor drag makes a few new ones per update)."""


def _memo(drawing: Drawing, key: tuple, make: Callable[[], object]) -> object:
    """``make()`` once per ``(drawing, key)``: what depends only on a drawing (its ink's centres and gaps, a
    curve traced on it between given ends) is the same every time, and an editor asks again after every
    anchor change. A :class:`~drawover.io.drawing.Drawing` is immutable; the memo goes with it."""
    with _MEMO_LOCK:
        try:
            memo = _MEMO.setdefault(drawing, OrderedDict())
        except TypeError:  # not weak-referenceable (a stand-in object): no memo
            return make()
        if key in memo:
            memo.move_to_end(key)
            return memo[key]
    value = make()  # outside the lock: other drawings (and threads) go on meanwhile
    with _MEMO_LOCK:
        memo[key] = value
        if len(memo) > _MEMO_CURVES:
            memo.popitem(last=False)
    return value


def _drawing_curve_memo(cid, ij, mv, mb, mxy, x0, x1, drawing: Drawing, opt: CorrespondOptions, gap_px: float):
    """:func:`_drawing_curve`, remembered per drawing: a curve between anchors that did not change (the same
    mesh curve, the same two ink ends) is the same, so after one anchor moves only its own curves are traced."""
    key = ("curve", mv.tobytes(), mb.tobytes(), mxy.tobytes(), np.asarray(x0).tobytes(), np.asarray(x1).tobytes(),
           opt, float(gap_px))  # fmt: skip
    fit, *rows = _memo(drawing, key, lambda: _drawing_curve(cid, ij, mv, mb, mxy, x0, x1, drawing, opt, gap_px))
    return (dataclasses.replace(fit, id=cid, anchors=ij), *rows)


# --------------------------------------------------------------------------------------------------
# The stage
# --------------------------------------------------------------------------------------------------


def correspond(
    anchors: Sequence[Anchor],
    chains: ChainLike,
    drawing: Drawing,
    camera: Camera,
    vertices_world: np.ndarray,
    buffers: RasterBuffers,
    *,
    topology: LineTopology | None = None,
    weld: np.ndarray | None = None,
    options: CorrespondOptions = CorrespondOptions(),  # noqa: B008 - frozen
    where: str = "anchors",
) -> Correspondences:
    """Snap anchors to lines and ink and trace matched curves between consecutive ones.

    Parameters
    ----------
    anchors : sequence of Anchor
        The example's anchors (mesh point + drawing position).
    chains : ChainLike
        Visible line chains of the shown mesh at the example frame (``ChainSet`` or :class:`LineChains`).
    drawing : Drawing
        From :func:`~drawover.io.drawing.load_drawing`, the camera's size.
    camera : Camera
    vertices_world : (V, 3) float
        The shown mesh at the example frame.
    buffers : RasterBuffers
        Its raster buffers (depth, face id), for the anchors' visibility.
    topology : LineTopology, optional
        Welded mesh edges, for the mesh-edge fallback across chain breaks (none: no mesh-edge detour,
        the bridge is a straight step).
    weld : (V,) int, optional
        :func:`~drawover.geometry.mesh.weld_by_position` of the mesh (with ``topology``).
    options : CorrespondOptions
    where : str
        How messages name the anchor list, e.g. ``"shot.json: examples[0].anchors"``.

    Returns
    -------
    Correspondences

    Raises
    ------
    BadShotError
        An anchor on a hidden mesh point or outside the image, no ink near an anchor, two anchors at the
        same place; the message names the anchor (``where[i]``) and says what to do.
    """
    n = len(anchors)
    if n == 0:
        return _empty_correspondences()
    V = np.asarray(vertices_world, dtype=np.float64)
    H, W = buffers.shape
    if drawing.shape != (H, W):
        raise BadShotError(f"{drawing.path}: the drawing is {drawing.size[0]}x{drawing.size[1]} pixels but the "
                           f"camera image is {W}x{H}; draw over a frame rendered at the camera's size")  # fmt: skip
    vert, bary = anchor_mesh_points(anchors)
    given_xy = np.array([a.xy for a in anchors], dtype=np.float64).reshape(-1, 2)
    r, z = camera.project(interpolate_mesh_points(vert, bary, V))
    _check_visible(camera, r, z, buffers, vert, where)

    # ---- mesh side: snap to the nearest chain point
    warnings: list[SnapWarning] = []
    cxy = np.asarray(chains.xy, dtype=np.float64).reshape(-1, 2)
    P = len(cxy)
    node = np.full(n, -1, np.int64)
    if P:
        node = _snap_to_chains(chains, r, z, vert, camera, options.snap_mesh_px)
    on_line = node >= 0
    m_vert, m_bary, m_xy = vert.copy(), bary.copy(), r.copy()
    m_vert[on_line] = chains.vertex[node[on_line]]
    m_bary[on_line] = chains.bary[node[on_line]]
    m_xy[on_line] = cxy[node[on_line]]
    mesh_snap = np.linalg.norm(m_xy - r, axis=1)
    for i in np.flatnonzero(~on_line):
        d = float(np.min(np.linalg.norm(cxy - r[i], axis=1))) if P else float("inf")
        warnings.append(SnapWarning(
            "no_line_near", (int(i),),
            f"{where}[{i}]: its mesh point is {d:.1f} px from the nearest visible line (more than "
            f"{options.snap_mesh_px:g} px); used as placed, without curves. Move it onto a silhouette or crease "
            "to have the lines beside it traced", d))  # fmt: skip

    # ---- drawing side: snap to the nearest ink
    x, ink_snap = _snap_to_ink(drawing, given_xy, options.snap_ink_px, where)
    _check_same_place(m_xy, x, on_line, options.same_place_px, where)

    # ---- curves between consecutive anchors
    curves: list[CurveFit] = []
    rows_v, rows_b, rows_x, rows_m, rows_c = [m_vert], [m_bary], [x], [m_xy], [np.full(n, -1, np.int64)]
    idx = np.flatnonzero(on_line)
    chain_curve = np.full(P, -1, np.int64)
    if len(idx) >= 2:
        graph, is_bridge = _chain_graph(chains, options.bridge_px)
        from scipy.sparse.csgraph import dijkstra

        dist, pred = dijkstra(graph, directed=False, indices=node[idx], return_predecessors=True)
        mesh_graph = _MeshEdges(camera, V, topology, weld) if topology is not None else None
        gaps = _memo(drawing, ("gaps",), lambda: stroke_gaps(drawing)[1])
        gap_px = gap_bound_px(gaps, limits_px=options.max_off_ink_run_px)
        for a, b in _consecutive(dist[:, node[idx]]):
            i, j = int(idx[a]), int(idx[b])
            path = _trace_path(pred[a], node[i], node[j])
            chain_curve[path[(chain_curve[path] < 0)]] = len(curves)
            mv, mb, mxy, n_br = _mesh_curve(path, chains, is_bridge, camera, V, mesh_graph)
            fit, pv, pb, px, pm = _drawing_curve_memo(len(curves), (i, j), mv, mb, mxy, x[i], x[j], drawing,
                                                      options, gap_px)
            fit = dataclasses.replace(fit, bridges=n_br)
            if fit.used:
                rows_v.append(pv)
                rows_b.append(pb)
                rows_x.append(px)
                rows_m.append(pm)
                rows_c.append(np.full(len(px), fit.id, np.int64))
            elif fit.drawing_length_px == 0.0:
                warnings.append(SnapWarning("curve_failed", (i, j), f"{where}[{i}] -> [{j}]: no path along the ink "
                                            "between these anchors; their line is not traced"))  # fmt: skip
            else:
                warnings.append(SnapWarning(
                    "curve_rejected", (i, j),
                    f"{where}[{i}] -> [{j}]: the traced ink does not match the line between these anchors (mean "
                    f"{fit.ink_distance_px_mean:.1f} px from the ink, {100 * fit.off_ink:.0f}% off it, "
                    f"{fit.off_ink_run_px:.0f} px at a stretch (gaps here justify {gap_px:.0f}), length ratio "
                    f"{fit.length_ratio:.2f}, shapes {fit.shape_deviation_px:.1f} px apart, line "
                    f"{fit.mesh_length_px:.0f} px long); not used. Add an anchor between them or check the drawing",
                    fit.ink_distance_px_mean))  # fmt: skip
            curves.append(fit)
    snaps = tuple(
        AnchorSnap(int(i), r[i], m_xy[i], given_xy[i], x[i], bool(on_line[i]), float(mesh_snap[i]), float(ink_snap[i]))
        for i in range(n)
    )
    traced = Correspondences(
        vertex=np.concatenate(rows_v).astype(np.int64),
        bary=np.concatenate(rows_b),
        xy=np.concatenate(rows_x),
        mesh_xy=np.concatenate(rows_m),
        curve=np.concatenate(rows_c),
        anchor=np.concatenate([np.arange(n, dtype=np.int64)] + [np.full(len(c), -1, np.int64) for c in rows_c[1:]]),
        curves=tuple(curves),
        anchors=snaps,
        warnings=tuple(warnings),
        chain_curve=chain_curve,
    )
    if not options.refine_radius_px or not on_line.any():
        return traced
    return refine_correspondences(traced, chains, ink_centres(drawing), options)


def _anchor_visibility(camera: Camera, r, z, buffers: RasterBuffers) -> tuple[np.ndarray, np.ndarray]:
    """Per projected anchor point: inside the image (and in front of the camera), and not hidden. ``-> (n,), (n,)``."""
    H, W = buffers.shape
    inside = (z > 0) & (r[:, 0] >= 0) & (r[:, 0] <= W) & (r[:, 1] >= 0) & (r[:, 1] <= H)
    pz = np.where(z > 0, z, 1.0)
    foot = np.full(len(z), 1.0 / camera.fx) if camera.orthographic else pz / camera.fx
    tol = 3.0 * foot + 1e-6 * pz  # a little more than the lines' test: a vertex sits on its faces' corners
    none = np.full(len(z), -2, np.int64)
    rr = np.clip(r, 0.0, [W - 1e-6, H - 1e-6])
    vis = _visible(np.ascontiguousarray(rr), pz, tol, none, none, np.ones(len(z), np.bool_),
                   buffers.depth, buffers.face_id)  # fmt: skip
    return inside, vis


def anchors_visible(anchors: Sequence[Anchor], camera: Camera, vertices_world: np.ndarray,
                    buffers: RasterBuffers) -> np.ndarray:  # fmt: skip
    """Which anchors :func:`correspond` accepts: mesh point inside the image and not hidden. ``-> (n,) bool``."""
    vert, bary = anchor_mesh_points(list(anchors))
    r, z = camera.project(interpolate_mesh_points(vert, bary, np.asarray(vertices_world, dtype=np.float64)))
    inside, vis = _anchor_visibility(camera, r, z, buffers)
    return inside & vis


def _check_visible(camera: Camera, r, z, buffers: RasterBuffers, vert, where: str) -> None:
    """Raise for anchors whose mesh point is outside the image, behind the camera or hidden."""
    inside, vis = _anchor_visibility(camera, r, z, buffers)
    bad = np.flatnonzero(~(inside & vis))
    if len(bad) == 0:
        return
    i = int(bad[0])
    v = vert[i]
    what = f"vertex {v[0]}" if v[0] == v[1] else f"the point on edge [{v[0]}, {v[1]}]"
    more = f" ({len(bad) - 1} more anchors have the same problem)" if len(bad) > 1 else ""
    if not inside[i]:
        problem = (
            f"its mesh point ({what}) is outside the image at this frame (projects to {np.round(r[i], 1).tolist()})"
        )
    else:
        problem = (f"its mesh point ({what}) is hidden at this frame (behind another part of the character, "
                   f"at {np.round(r[i], 1).tolist()} px)")  # fmt: skip
    raise BadShotError(f"{where}[{i}]: {problem}{more}; anchor a point you can see in the rendered frame")


def _snap_to_chains(chains: ChainLike, r, z, vert, camera: Camera, radius: float) -> np.ndarray:
    """Chain point index per anchor (-1: none within ``radius``). Points on the anchor's own triangles win."""
    from scipy.spatial import cKDTree

    cxy = np.asarray(chains.xy, dtype=np.float64)
    k = min(32, len(cxy))
    dist, cand = cKDTree(cxy).query(r, k=k, distance_upper_bound=radius)
    dist, cand = dist.reshape(len(r), k), cand.reshape(len(r), k)
    ok = np.isfinite(dist)
    c = np.where(ok, cand, 0)
    # same surface: depth within a generous slab (a point on another limb in front or behind is not it)
    foot = (1.0 / camera.fx) if camera.orthographic else z / camera.fx
    slab = np.maximum(0.05 * np.abs(z), 4.0 * radius * np.broadcast_to(foot, z.shape))
    ok &= np.abs(np.asarray(chains.depth)[c] - z[:, None]) <= slab[:, None]
    cv = np.asarray(chains.vertex)[c]  # (n, k, 3)
    own = np.any(cv[:, :, :, None] == vert[:, None, None, :], axis=(2, 3)) & ok
    first_own = np.argmax(own, axis=1)
    first_ok = np.argmax(ok, axis=1)
    has_own, has_ok = own.any(axis=1), ok.any(axis=1)
    pick = np.where(has_own, first_own, first_ok)
    rows = np.arange(len(r))
    # prefer the own-triangle point only if it is not much farther than the nearest one
    far = dist[rows, first_own] > dist[rows, first_ok] + 1.5
    pick = np.where(has_own & far, first_ok, pick)
    out = np.where(has_ok, c[rows, pick], -1)
    return out.astype(np.int64)


def _snap_to_ink(drawing: Drawing, xy: np.ndarray, radius: float, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Nearest skeleton pixel within ``radius``, refined to the ink's centre; raise where there is none."""
    from scipy.spatial import cKDTree

    sk = drawing.skeleton_xy
    if len(sk) == 0:
        raise BadShotError(f"{drawing.path}: no ink found in the drawing, so {where} cannot be snapped to it; "
                           "check that the right drawing is given")  # fmt: skip
    dist, k = cKDTree(sk).query(xy, k=1)
    bad = np.flatnonzero(dist > radius)
    if len(bad):
        i = int(bad[0])
        more = f" ({len(bad) - 1} more anchors have the same problem)" if len(bad) > 1 else ""
        raise BadShotError(
            f"{where}[{i}]: no ink within {radius:g} px of its drawing position {np.round(xy[i], 1).tolist()} in "
            f"{drawing.path.name} (the nearest stroke is {dist[i]:.1f} px away){more}; place the anchor on a "
            "stroke of the drawing"
        )
    p = sk[k]
    # refine across the stroke: ink-weighted centroid of the 5x5 pixels around the skeleton pixel
    H, W = drawing.shape
    off = np.arange(-2, 3)
    cols = np.clip(np.floor(p[:, 0]).astype(np.int64)[:, None, None] + off[None, None, :], 0, W - 1)
    rows = np.clip(np.floor(p[:, 1]).astype(np.int64)[:, None, None] + off[None, :, None], 0, H - 1)
    w = drawing.ink[rows, cols].astype(np.float64) ** 2
    cx = (w * (cols + 0.5)).sum(axis=(1, 2)) / np.maximum(w.sum(axis=(1, 2)), 1e-12)
    cy = (w * (rows + 0.5)).sum(axis=(1, 2)) / np.maximum(w.sum(axis=(1, 2)), 1e-12)
    q = np.stack([cx, cy], axis=1)
    q = np.where(np.linalg.norm(q - p, axis=1, keepdims=True) <= 1.0, q, p)
    return q, np.linalg.norm(q - xy, axis=1)


def _check_same_place(m_xy, x, on_line, tol: float, where: str) -> None:
    n = len(x)
    if n < 2:
        return
    iu, ju = np.triu_indices(n, 1)
    dm = np.linalg.norm(m_xy[iu] - m_xy[ju], axis=1)
    dx = np.linalg.norm(x[iu] - x[ju], axis=1)
    bad = np.flatnonzero((dm < tol) | (dx < tol))
    if len(bad) == 0:
        return
    i, j = int(iu[bad[0]]), int(ju[bad[0]])
    side = "on the rendering" if dm[bad[0]] < tol else "in the drawing"
    raise BadShotError(
        f"{where}[{i}] and {where}[{j}]: both are at the same place {side} (after snapping, "
        f"{min(dm[bad[0]], dx[bad[0]]):.2f} px apart); remove one of them or move it to another point"
    )


def _chain_graph(chains: ChainLike, bridge_px: float):
    """Sparse graph over chain points: chain steps plus bridges at chain breaks. Returns (csr, is_bridge)."""
    from scipy.sparse import coo_matrix
    from scipy.spatial import cKDTree

    xy = np.asarray(chains.xy, dtype=np.float64)
    P = len(xy)
    start = np.asarray(chains.start, dtype=np.int64)
    C = len(start) - 1
    closed = np.asarray(chains.closed, dtype=bool)
    chain_of = np.repeat(np.arange(C), np.diff(start))
    a = np.arange(P - 1)
    step = a[chain_of[a] == chain_of[a + 1]]
    ea, eb = [step], [step + 1]
    length = np.diff(start)
    cl = np.flatnonzero(closed & (length > 2))
    ea.append(start[cl + 1] - 1)
    eb.append(start[cl])
    n_chain_edges = sum(len(e) for e in ea)
    # bridges: each open end to the nearest point of another chain within bridge_px
    op = np.flatnonzero(~closed & (length > 0))
    ends = np.unique(np.concatenate([start[op], start[op + 1] - 1]))
    if len(ends) and P > 1:
        k = min(8, P)
        d, q = cKDTree(xy).query(xy[ends], k=k, distance_upper_bound=bridge_px)
        d, q = d.reshape(len(ends), k), q.reshape(len(ends), k)
        ok = np.isfinite(d) & (np.where(np.isfinite(d), chain_of[np.minimum(q, P - 1)], -1) != chain_of[ends][:, None])
        has = ok.any(axis=1)
        pick = np.argmax(ok, axis=1)
        ea.append(ends[has])
        eb.append(q[np.arange(len(ends)), pick][has])
    ea, eb = np.concatenate(ea), np.concatenate(eb)
    w = np.maximum(np.linalg.norm(xy[ea] - xy[eb], axis=1), 1e-6)
    g = coo_matrix((w, (ea, eb)), shape=(P, P)).tocsr()
    is_bridge = np.zeros(len(ea), bool)
    is_bridge[n_chain_edges:] = True
    bridge_keys = set()
    if is_bridge.any():
        lo, hi = np.minimum(ea, eb)[is_bridge], np.maximum(ea, eb)[is_bridge]
        bridge_keys = set((lo * P + hi).tolist())
    return g, bridge_keys


def _consecutive(D: np.ndarray) -> list[tuple[int, int]]:
    """Anchor pairs ``(a, b)``, a < b, joined by a shortest path that passes no other anchor. ``D (K, K)``."""
    K = len(D)
    D = np.minimum(D, D.T)
    tol = 0.5
    via = D[:, None, :] + D[None, :, :]  # via[i, j, k] = D[i, k] + D[k, j] (D is symmetric)
    eye = np.eye(K, dtype=bool)
    via = np.where(eye[:, None, :] | eye[None, :, :], np.inf, via)
    blocked = np.any(via <= D[:, :, None] + tol, axis=2)
    ok = np.isfinite(D) & ~blocked & ~eye
    a, b = np.nonzero(np.triu(ok, 1))
    return list(zip(a.tolist(), b.tolist(), strict=True))


@numba.njit(cache=True)
def _trace_path(pred, src, dst):
    """Node path ``src .. dst`` from a Dijkstra predecessor row."""
    n = 0
    v = dst
    while v != src and v >= 0:
        n += 1
        v = pred[v]
    out = np.empty(n + 1, np.int64)
    v = dst
    for k in range(n, -1, -1):
        out[k] = v
        if k:
            v = pred[v]
    return out


def _mesh_curve(path, chains: ChainLike, bridges: set, camera: Camera, V, mesh_graph: _MeshEdges | None):
    """Mesh points and pixels along a chain path; chain breaks are crossed along mesh edges."""
    P = len(chains.xy)
    mv = np.asarray(chains.vertex)[path]
    mb = np.asarray(chains.bary)[path]
    mxy = np.asarray(chains.xy, dtype=np.float64)[path]
    lo, hi = np.minimum(path[:-1], path[1:]), np.maximum(path[:-1], path[1:])
    steps = np.flatnonzero(np.isin(lo * P + hi, np.fromiter(bridges, np.int64, len(bridges))))
    if len(steps) == 0 or mesh_graph is None:
        return mv, mb, mxy, int(len(steps))
    pieces_v, pieces_b, pieces_x = [], [], []
    last = 0
    for s in steps:  # loop over chain breaks on this curve (a few)
        pieces_v.append(mv[last : s + 1])
        pieces_b.append(mb[last : s + 1])
        pieces_x.append(mxy[last : s + 1])
        va = int(mv[s][np.argmax(mb[s])])
        vb = int(mv[s + 1][np.argmax(mb[s + 1])])
        gap = float(np.linalg.norm(mxy[s + 1] - mxy[s]))
        inner = mesh_graph.path(va, vb) if gap >= 1.0 else np.zeros(0, np.int64)  # a junction: no gap to cross
        if len(inner):
            pieces_v.append(np.repeat(inner[:, None], 3, axis=1))
            pieces_b.append(np.tile([1.0, 0.0, 0.0], (len(inner), 1)))
            pieces_x.append(camera.project(V[inner])[0])
        last = s + 1
    pieces_v.append(mv[last:])
    pieces_b.append(mb[last:])
    pieces_x.append(mxy[last:])
    return np.concatenate(pieces_v), np.concatenate(pieces_b), np.concatenate(pieces_x), int(len(steps))


class _MeshEdges:
    """The welded mesh edges as a graph weighted by image length, built on first use."""

    def __init__(self, camera: Camera, V: np.ndarray, topology: LineTopology, weld: np.ndarray | None) -> None:
        self.camera, self.V, self.topology = camera, V, topology
        self.rep = np.arange(len(V)) if weld is None else _representatives(np.asarray(weld))
        self.graph = None

    def path(self, va: int, vb: int) -> np.ndarray:
        """Interior vertices of the shortest path over mesh edges from ``va`` to ``vb``."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        a, b = int(self.rep[va]), int(self.rep[vb])
        if a == b:
            return np.zeros(0, np.int64)
        if self.graph is None:
            e = self.topology.edges
            self.xy = self.camera.project(self.V)[0]
            w = np.maximum(np.linalg.norm(self.xy[e[:, 0]] - self.xy[e[:, 1]], axis=1), 1e-6)
            n = len(self.V)
            self.graph = coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
        direct = float(np.linalg.norm(self.xy[a] - self.xy[b]))
        dist, pred = dijkstra(self.graph, directed=False, indices=a, return_predecessors=True,
                              limit=4.0 * direct + 10.0)  # fmt: skip
        if not np.isfinite(dist[b]):
            return np.zeros(0, np.int64)
        return _trace_path(pred, a, b)[1:-1].astype(np.int64)


def _representatives(weld: np.ndarray) -> np.ndarray:
    """Map each vertex to the first vertex of its welded group (the ids :class:`LineTopology` uses)."""
    rep = np.zeros(int(weld.max(initial=-1)) + 1, np.int64)
    rep[weld[::-1]] = np.arange(len(weld))[::-1]
    return rep[weld]


def _similarity(p0, p1, q0, q1):
    """The similarity (rotation, uniform scale, translation) taking p0 -> q0 and p1 -> q1, as a function."""
    zp0, zp1 = complex(*p0), complex(*p1)
    zq0, zq1 = complex(*q0), complex(*q1)
    a = (zq1 - zq0) / (zp1 - zp0) if abs(zp1 - zp0) > 1e-9 else 1.0 + 0j
    b = zq0 - a * zp0

    def f(pts: np.ndarray) -> np.ndarray:
        z = pts[:, 0] + 1j * pts[:, 1]
        w = a * z + b
        return np.stack([w.real, w.imag], axis=1)

    return f, abs(a)


def _arclength(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])


def _smooth_arclength(xy: np.ndarray, sigma_px: float) -> np.ndarray:
    """Arc length at each vertex of a polyline, measured along the polyline smoothed over ``sigma_px``.

    A face-pair silhouette zigzags and a traced pixel path staircases; measured on the raw polylines
    their lengths grow with that noise, unevenly. Measuring both on curves smoothed at the same scale
    makes their arc-length parametrisations comparable.
    """
    from scipy.ndimage import gaussian_filter1d

    s = _arclength(xy)
    if s[-1] <= 0 or sigma_px <= 0 or len(xy) < 3:
        return s
    step = 0.5
    n = int(np.ceil(s[-1] / step)) + 1
    u = np.linspace(0.0, s[-1], n)
    pts = np.stack([np.interp(u, s, xy[:, 0]), np.interp(u, s, xy[:, 1])], axis=1)
    sm = gaussian_filter1d(pts, sigma_px / step, axis=0, mode="nearest")
    ls = _arclength(sm)
    return np.interp(s, u, ls)


def _rasterise_polyline(xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Pixels (bool image) that a polyline in crop coordinates passes through."""
    H, W = shape
    s = _arclength(xy)
    n = max(2, int(np.ceil(s[-1] / 0.5)) + 1)
    u = np.linspace(0.0, s[-1], n)
    px = np.interp(u, s, xy[:, 0]) if s[-1] > 0 else np.full(n, xy[0, 0])
    py = np.interp(u, s, xy[:, 1]) if s[-1] > 0 else np.full(n, xy[0, 1])
    img = np.zeros((H, W), bool)
    c = np.clip(np.floor(px).astype(np.int64), 0, W - 1)
    r = np.clip(np.floor(py).astype(np.int64), 0, H - 1)
    img[r, c] = True
    return img


def _drawing_curve(cid, ij, mv, mb, mxy, x0, x1, drawing: Drawing, opt: CorrespondOptions, gap_px: float = np.inf):
    """Trace the ink between two snapped drawing positions and pair it with the mesh curve; ``gap_px``: the
    longest stretch off the ink the drawing's gaps justify (:func:`~drawover.stylize.ink_gaps.gap_bound_px`)."""
    from scipy import ndimage
    from skimage.graph import MCP_Geometric

    z3 = np.zeros((0, 3))
    empty = (z3.astype(np.int64), z3, np.zeros((0, 2)), np.zeros((0, 2)))
    Lm = _smooth_arclength(mxy, opt.smooth_px)
    f, scale = _similarity(mxy[0], mxy[-1], x0, x1)
    guide = f(mxy)
    chord = float(np.linalg.norm(x1 - x0))
    band = float(np.clip(opt.band_fraction * max(chord, Lm[-1] * scale * 0.5), *opt.band_px))
    H, W = drawing.shape
    pts = np.concatenate([guide, [x0, x1]])
    c0 = int(max(0, np.floor(pts[:, 0].min() - band - 2)))
    r0 = int(max(0, np.floor(pts[:, 1].min() - band - 2)))
    c1 = int(min(W, np.ceil(pts[:, 0].max() + band + 2)))
    r1 = int(min(H, np.ceil(pts[:, 1].max() + band + 2)))
    sk = drawing.skeleton[r0:r1, c0:c1]
    mk = drawing.mask[r0:r1, c0:c1]
    shape = sk.shape

    def fail(length=0.0, ratio=float("nan"), dmean=float("nan"), dmax=float("nan"), off=float("nan"), curve=None):
        fit = CurveFit(cid, ij, 0, False, float(Lm[-1]), length, ratio, dmean, dmax, off, 0, mxy,
                       np.zeros((0, 2)) if curve is None else curve)  # fmt: skip
        return (fit, *empty)

    if not sk.any() or Lm[-1] <= 0:
        return fail()
    off = np.array([c0, r0], dtype=np.float64)
    g_img = _rasterise_polyline(guide - off, shape)
    d_guide = ndimage.distance_transform_edt(~g_img)
    d_skel = ndimage.distance_transform_edt(~sk)
    cost = 0.05 + np.minimum(d_skel / opt.ink_sigma_px, 6.0) ** 2 + opt.pull * (d_guide / band) ** 2
    cost[d_guide > band] = np.inf
    start = (int(np.clip(np.floor(x0[1] - r0), 0, shape[0] - 1)), int(np.clip(np.floor(x0[0] - c0), 0, shape[1] - 1)))
    end = (int(np.clip(np.floor(x1[1] - r0), 0, shape[0] - 1)), int(np.clip(np.floor(x1[0] - c0), 0, shape[1] - 1)))
    cost[start] = min(cost[start], 1.0) if np.isfinite(cost[start]) else 1.0
    cost[end] = min(cost[end], 1.0) if np.isfinite(cost[end]) else 1.0
    mcp = MCP_Geometric(cost, fully_connected=True)
    cum, _ = mcp.find_costs([start], [end])
    if not np.isfinite(cum[end]):
        return fail()
    rc = np.asarray(mcp.traceback(end), dtype=np.float64)  # (row, col) pixel indices in the crop
    d_ink = ndimage.distance_transform_edt(~mk) if mk.any() else np.full(shape, np.inf)
    di = d_ink[rc[:, 0].astype(np.int64), rc[:, 1].astype(np.int64)]
    path = np.stack([rc[:, 1] + c0 + 0.5, rc[:, 0] + r0 + 0.5], axis=1)
    path[0], path[-1] = x0, x1
    if len(path) > 4:  # take the staircase off the pixel path, ends pinned
        sm = ndimage.gaussian_filter1d(path, 1.0, axis=0, mode="nearest")
        sm[0], sm[-1] = x0, x1
        path = sm
    Ld = _smooth_arclength(path, opt.smooth_px)
    Lg = float(_smooth_arclength(guide, opt.smooth_px)[-1])
    ratio = Ld[-1] / max(Lg, 1e-9)
    dmean, dmax, off_ink = float(di.mean()), float(di.max()), float(np.mean(di > 1.0))
    dev = _polyline_deviation(guide, path)
    # bridges (checked below): the pixel path's stretches off the ink ((row, col) steps: the same lengths)
    run_len, excess = off_ink_stretches(rc, di > 1.0, d_guide[tuple(rc.astype(np.int64).T)])
    longest = float(run_len.max(initial=0.0))
    lo, hi = opt.length_ratio
    winding = Lm[-1] / max(float(np.linalg.norm(mxy[-1] - mxy[0])), 1e-9)
    ok = dmean <= opt.max_ink_distance_px and off_ink <= opt.max_off_ink and lo <= ratio <= hi
    ok = ok and 1.0 / opt.max_scale <= scale <= opt.max_scale
    ok = ok and winding <= opt.max_winding and dev <= max(opt.max_deviation_px[0], opt.max_deviation_px[1] * Lg)
    ok = ok and not bridge_stretches(run_len, excess, gap_px, excess_px=opt.cut_across_px).any()
    if not ok:
        fit, *rest = fail(float(Ld[-1]), float(ratio), dmean, dmax, off_ink, path)
        return (dataclasses.replace(fit, shape_deviation_px=dev, off_ink_run_px=longest), *rest)
    # pairs every spacing px of the mesh curve (the anchors themselves are already pairs)
    n_int = int(np.floor(Lm[-1] / opt.spacing_px))
    if n_int < 2:
        fit = CurveFit(cid, ij, 0, True, float(Lm[-1]), float(Ld[-1]), float(ratio), dmean, dmax, off_ink, 0, mxy, path,
                       dev, off_ink_run_px=longest)  # fmt: skip
        return (fit, *empty)
    target = Lm[-1] * np.arange(1, n_int) / n_int
    pv, pb, pm, u = _sample_mesh_curve(mv, mb, mxy, Lm, target)
    s = _pair_positions(u * Ld[-1], f(pm), path, Ld, opt.closest_px)
    px = np.stack([np.interp(s, Ld, path[:, 0]), np.interp(s, Ld, path[:, 1])], axis=1)
    fit = CurveFit(cid, ij, len(px), True, float(Lm[-1]), float(Ld[-1]), float(ratio), dmean, dmax, off_ink, 0,
                   mxy, path, dev, off_ink_run_px=longest)  # fmt: skip
    return fit, pv, pb, px, pm


def _polyline_deviation(a: np.ndarray, b: np.ndarray) -> float:
    """Mean symmetric distance between two polylines (each sampled every half pixel), pixels."""
    from scipy.spatial import cKDTree

    def dense(p):
        s = _arclength(p)
        u = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / 0.5)) + 1))
        return np.stack([np.interp(u, s, p[:, 0]), np.interp(u, s, p[:, 1])], axis=1) if s[-1] > 0 else p[:1]

    da, db = dense(a), dense(b)
    return 0.5 * float(cKDTree(db).query(da)[0].mean() + cKDTree(da).query(db)[0].mean())


def _pair_positions(s_arc, guide, path, Ld, tau_px: float) -> np.ndarray:
    """Drawing-path arc positions of the pairs: arc-length proportional, or the closest point to the guide.

    ``s_arc`` pairs by arc length (right for a curve stretched evenly or bent a lot). Where the mesh
    sample mapped by the anchors' similarity (``guide``) lies close to the traced path, the path's point
    nearest to it is the better guess (right for a curve pushed out or in across its length, as a bulge
    does); the two are blended with weight ``exp(-(d / tau_px)^2)`` on the closest point, ``d`` the
    guide's distance from the path, and kept in order along the path.
    """
    from scipy.spatial import cKDTree

    if tau_px <= 0 or len(s_arc) == 0:
        return s_arc
    step = 0.25
    u = np.linspace(0.0, Ld[-1], max(2, int(np.ceil(Ld[-1] / step)) + 1))
    dense = np.stack([np.interp(u, Ld, path[:, 0]), np.interp(u, Ld, path[:, 1])], axis=1)
    d, k = cKDTree(dense).query(guide)
    w = np.exp(-((d / tau_px) ** 2))
    s = w * u[k] + (1.0 - w) * s_arc
    s = np.maximum.accumulate(np.clip(s, 0.0, Ld[-1]))
    return s


def _sample_mesh_curve(mv, mb, mxy, L, target):
    """Mesh points at arc lengths ``target`` along a chain path.

    Between two path points the sample is their barycentric blend if together they use at most three
    vertices (one triangle or edge), else the nearer path point. Returns vertex, bary, pixels and the
    arc-length fraction actually taken.
    """
    n = len(target)
    i = np.clip(np.searchsorted(L, target, side="right") - 1, 0, len(L) - 2)
    seg = np.maximum(L[i + 1] - L[i], 1e-12)
    w = np.clip((target - L[i]) / seg, 0.0, 1.0)
    V6 = np.concatenate([mv[i], mv[i + 1]], axis=1)
    W6 = np.concatenate([(1.0 - w)[:, None] * mb[i], w[:, None] * mb[i + 1]], axis=1)
    rows = np.repeat(np.arange(n), 6)
    big = int(V6.max()) + 1
    key = rows * big + V6.reshape(-1)
    uk, inv = np.unique(key, return_inverse=True)
    ws = np.bincount(inv.reshape(-1), W6.reshape(-1), minlength=len(uk))
    ur, uv = uk // big, uk % big
    o = np.lexsort((-ws, ur))
    ur, uv, ws = ur[o], uv[o], ws[o]
    first = np.searchsorted(ur, np.arange(n))
    rank = np.arange(len(ur)) - first[ur]
    keep = rank < 3
    leftover = np.bincount(ur[~keep], ws[~keep], minlength=n)
    out_v = np.repeat(uv[first][:, None], 3, axis=1)
    out_b = np.zeros((n, 3))
    out_v[ur[keep], rank[keep]] = uv[keep]
    out_b[ur[keep], rank[keep]] = ws[keep]
    out_b /= np.maximum(out_b.sum(axis=1, keepdims=True), 1e-12)
    xy = mxy[i] + w[:, None] * (mxy[i + 1] - mxy[i])
    u = target / L[-1]
    bad = leftover > 1e-9  # more than one triangle's vertices: take the nearer path point
    if bad.any():
        near = np.where(w[bad] < 0.5, i[bad], i[bad] + 1)
        out_v[bad], out_b[bad], xy[bad] = mv[near], mb[near], mxy[near]
        u = u.copy()
        u[bad] = L[near] / L[-1]
    return out_v, out_b, xy, u


# --------------------------------------------------------------------------------------------------
# Refinement: push the lines through the current warp, snap them to the ink's centre line, repeat
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class InkCentres:
    """Points of the ink's centre line: skeleton pixels moved across their stroke to its sub-pixel middle.

    Attributes
    ----------
    xy : (K, 2) float64
        Pixels.
    tangent : (K, 2) float64
        Unit direction of the stroke there (sign arbitrary).
    coherence : (K,) float64
        How line-like the skeleton is around the point, in [0, 1] (1: a straight line; low at junctions and
        blobs, where ``tangent`` means little).
    component : (K,) int64
        Connected ink blob (8-connected stroke mask) each point belongs to, ``0 .. n_components - 1``.
    n_components : int
    """

    xy: np.ndarray
    tangent: np.ndarray
    coherence: np.ndarray
    component: np.ndarray
    n_components: int

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def tree(self):
        """A ``scipy.spatial.cKDTree`` of :attr:`xy` (built once)."""
        t = self.__dict__.get("_tree")
        if t is None:
            from scipy.spatial import cKDTree

            t = cKDTree(self.xy)
            object.__setattr__(self, "_tree", t)
        return t


def ink_centres(drawing: Drawing, orient_px: int = 3, profile_px: float = 4.5) -> InkCentres:
    """The ink's centre line as sub-pixel points with stroke directions.

    Each skeleton pixel gets the stroke direction from the second moments of the skeleton pixels within
    ``orient_px`` of it, and is moved along the normal to the ink-weighted centroid of the stroke's profile
    across it (samples every half pixel out to ``profile_px``, only the run of ink that contains the pixel,
    so a neighbouring stroke does not pull it), at most 1.5 px.

    Parameters
    ----------
    drawing : Drawing
    orient_px : int
        Radius of the window for the stroke direction, pixels.
    profile_px : float
        Half-length of the profile across the stroke (a little more than half the widest stroke).

    Returns
    -------
    InkCentres
        The same object for the same drawing and arguments (computed once; it is immutable).
    """
    return _memo(drawing, ("centres", int(orient_px), float(profile_px)),
                 lambda: _ink_centres(drawing, orient_px, profile_px))  # fmt: skip


def _ink_centres(drawing: Drawing, orient_px: int, profile_px: float) -> InkCentres:
    from scipy import ndimage

    sk = np.asarray(drawing.skeleton, dtype=bool)
    rr, cc = np.nonzero(sk)
    K = len(rr)
    if K == 0:
        z = np.zeros((0, 2))
        return InkCentres(z, z.copy(), np.zeros(0), np.zeros(0, np.int64), 0)
    R = int(orient_px)
    dy, dx = np.mgrid[-R : R + 1, -R : R + 1]
    disk = (dx * dx + dy * dy) <= R * R + 0.5
    dx, dy = dx[disk].astype(np.float64), dy[disk].astype(np.float64)
    pad = np.pad(sk, R)
    nb = pad[rr[:, None] + R + dy.astype(np.int64)[None], cc[:, None] + R + dx.astype(np.int64)[None]].astype(
        np.float64
    )
    m0 = np.maximum(nb.sum(axis=1), 1.0)
    mx, my = nb @ dx / m0, nb @ dy / m0
    cxx = nb @ (dx * dx) / m0 - mx * mx
    cyy = nb @ (dy * dy) / m0 - my * my
    cxy = nb @ (dx * dy) / m0 - mx * my
    theta = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    tangent = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    coherence = np.sqrt((cxx - cyy) ** 2 + 4.0 * cxy**2) / np.maximum(cxx + cyy, 1e-12)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    # across the stroke: ink-weighted centroid of the profile's run of ink through the skeleton pixel
    s = np.arange(-profile_px, profile_px + 1e-9, 0.5)
    c0 = int(np.argmin(np.abs(s)))
    px = cc[:, None] + 0.5 + normal[:, 0:1] * s[None]
    py = rr[:, None] + 0.5 + normal[:, 1:2] * s[None]
    v = ndimage.map_coordinates(drawing.ink, [py.ravel() - 0.5, px.ravel() - 0.5], order=1, mode="constant", cval=0.0)
    v = v.reshape(K, len(s)).astype(np.float64)
    on = v >= 0.1
    run = np.zeros_like(on)
    run[:, c0:] = np.cumprod(on[:, c0:], axis=1).astype(bool)
    run[:, : c0 + 1] |= np.cumprod(on[:, c0::-1], axis=1).astype(bool)[:, ::-1]
    w = v * run
    off = np.clip((w @ s) / np.maximum(w.sum(axis=1), 1e-12), -1.5, 1.5)
    xy = np.stack([cc + 0.5, rr + 0.5], axis=1) + normal * off[:, None]
    lab, n_lab = ndimage.label(np.asarray(drawing.mask, dtype=bool), structure=np.ones((3, 3), bool))
    comp = lab[rr, cc].astype(np.int64) - 1
    comp[comp < 0] = n_lab  # a skeleton pixel off the mask (should not happen): its own blob
    return InkCentres(xy, tangent, np.clip(coherence, 0.0, 1.0), comp, int(n_lab) + 1)


def _chain_tangents(xy: np.ndarray, start: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """Unit tangents of polylines (central differences; one-sided at open ends). ``-> (P, 2)``."""
    P = len(xy)
    idx = np.arange(P)
    C = len(start) - 1
    chain_of = np.repeat(np.arange(C), np.diff(start))
    lo, hi = start[chain_of], start[chain_of + 1] - 1
    cl = closed[chain_of]
    prev = np.where(idx > lo, idx - 1, np.where(cl, hi, idx))
    nxt = np.where(idx < hi, idx + 1, np.where(cl, lo, idx))
    t = xy[nxt] - xy[prev]
    return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)


def snap_lines_to_ink(
    corr: Correspondences,
    chains: ChainLike,
    warped_xy: np.ndarray,
    centres: InkCentres,
    radius_px: float,
    options: CorrespondOptions = CorrespondOptions(),  # noqa: B008 - frozen
) -> Correspondences:
    """One refinement step: pair the visible lines, pushed through the current warp, with the ink they land on.

    Every chain point ``c`` of the rendering has a warped position ``w`` (where the current warp puts it).
    It is paired with the foot of the perpendicular from ``w`` on the ink's centre line nearest to it within
    ``radius_px``, provided that

    - the stroke runs along the warped line there (directions within ``options.snap_angle_deg``; ink points
      at junctions, with no clear direction, take any),
    - ``w`` is beside that piece of centre line, not beyond its end (a gap or a stroke's end: no pair),
    - no other warped line (another chain, or a part of the same chain far along it) is much closer to that
      ink (``options.snap_ambiguity`` times the distance),
    - the ink blob belongs to some warped line at all: interior strokes whose points are mostly farther than
      ``radius_px`` from every warped line are left out,
    - the pairs keep their order along each chain (a line does not fold onto itself).

    The pairs are thinned to one every ``options.spacing_px`` along each chain, and none is kept within
    ``options.spacing_px`` of an anchor (anchors win). The anchors of ``corr`` are kept as they are; its
    traced pairs are replaced.

    Parameters
    ----------
    corr : Correspondences
        The current correspondences (their anchors are kept).
    chains : ChainLike
        The visible lines at the example frame (the ones ``corr`` was found on).
    warped_xy : (P, 2) float
        Every chain point pushed through the current warp, pixels.
    centres : InkCentres
        :func:`ink_centres` of the drawing.
    radius_px : float
        Search radius around each warped point.
    options : CorrespondOptions

    Returns
    -------
    Correspondences
        Anchors first, then the snapped pairs; ``curve`` names the traced curve each pair's line point lies
        on, or a curve added for a line that no traced curve covers (anchors ``(-1, -1)``). Curves carry
        ``pairs``, ``snap_distance_px`` and ``snap_coverage``.
    """
    anchors_rows = corr.anchor >= 0
    w = np.asarray(warped_xy, dtype=np.float64).reshape(-1, 2)
    cxy = np.asarray(chains.xy, dtype=np.float64).reshape(-1, 2)
    P = len(cxy)
    base_rows = _subset(corr, anchors_rows)
    if P == 0 or len(centres) == 0 or len(w) != P:
        return dataclasses.replace(base_rows, curves=tuple(dataclasses.replace(c, pairs=0) for c in corr.curves))
    snap = _snap_points(chains, w, centres, radius_px, corr.mesh_xy[anchors_rows], options)
    return _snapped_correspondences(corr, base_rows, chains, snap, options)


@dataclass(frozen=True, eq=False)
class _Snap:
    """Per chain point: whether it snapped, where to, the stroke normal there, distances and arc lengths."""

    has: np.ndarray
    target: np.ndarray
    normal: np.ndarray
    d_self: np.ndarray
    s: np.ndarray
    chain_of: np.ndarray


def _snap_points(chains: ChainLike, w: np.ndarray, centres: InkCentres, radius_px: float, anchor_xy: np.ndarray,
                 options: CorrespondOptions) -> _Snap:  # fmt: skip
    """The matching of :func:`snap_lines_to_ink`, for every chain point (no thinning)."""
    from scipy.spatial import cKDTree

    cxy = np.asarray(chains.xy, dtype=np.float64).reshape(-1, 2)
    P = len(cxy)
    start = np.asarray(chains.start, dtype=np.int64)
    closed = np.asarray(chains.closed, dtype=bool)
    C = len(start) - 1
    chain_of = np.repeat(np.arange(C), np.diff(start))
    tw = _chain_tangents(w, start, closed)
    # arc length of the warped chains (for ordering, thinning and "far along the same chain")
    step = np.zeros(P)
    same = chain_of[1:] == chain_of[:-1]
    step[1:] = np.where(same, np.linalg.norm(np.diff(w, axis=0), axis=1), 0.0)
    s = np.cumsum(step)
    s -= s[start[chain_of]]

    # ink blobs that belong to no warped line (interior strokes): left out
    wtree = cKDTree(w)
    d_ink, _ = wtree.query(centres.xy, k=1, distance_upper_bound=radius_px)
    near = np.isfinite(d_ink)
    frac = np.bincount(centres.component, near.astype(np.float64), minlength=centres.n_components)
    frac /= np.maximum(np.bincount(centres.component, minlength=centres.n_components), 1)
    blob_ok = frac[centres.component] >= options.snap_blob_fraction

    # candidates: nearest centre-line points within the radius
    k = int(min(12, len(centres)))
    dist, cand = centres.tree.query(w, k=k, distance_upper_bound=radius_px)
    dist, cand = dist.reshape(P, k), cand.reshape(P, k)
    valid = np.isfinite(dist)
    ci = np.where(valid, cand, 0)
    tq = centres.tangent[ci]  # (P, k, 2)
    cos = np.abs(np.einsum("pkc,pc->pk", tq, tw))
    loose = centres.coherence[ci] < options.snap_min_coherence
    valid &= (cos >= np.cos(np.radians(options.snap_angle_deg))) | loose
    valid &= blob_ok[ci]
    has = valid.any(axis=1)
    pick = np.argmax(valid, axis=1)  # candidates come sorted by distance
    rows = np.arange(P)
    q = ci[rows, pick]
    cq, tqq = centres.xy[q], centres.tangent[q]
    rel = w - cq
    along = np.einsum("pc,pc->p", rel, tqq)
    # beside the centre line, not beyond its end: the foot of the perpendicular stays within a pixel
    has &= (np.abs(along) <= options.snap_beyond_px) | (centres.coherence[q] < options.snap_min_coherence)
    target = cq + tqq * np.clip(along, -0.5, 0.5)[:, None]
    d_self = np.linalg.norm(target - w, axis=1)
    # another warped line much closer to this ink: not ours
    kk = int(min(8, P))
    d_o, j_o = wtree.query(target, k=kk)
    d_o, j_o = d_o.reshape(P, kk), j_o.reshape(P, kk)
    other = (chain_of[j_o] != chain_of[:, None]) | (
        np.abs(s[j_o] - s[:, None]) > np.maximum(8.0, 4.0 * d_self)[:, None]
    )
    d_other = np.where(other, d_o, np.inf).min(axis=1)
    has &= ~((d_other < options.snap_ambiguity * d_self) & (d_self > 0.75))

    # keep the order along each chain: consecutive pairs must advance the way the warped line does
    idx = np.flatnonzero(has)
    if len(idx) > 1:
        for _ in range(3):
            a, b = idx[:-1], idx[1:]
            link = (chain_of[a] == chain_of[b]) & (s[b] - s[a] <= 4.0 * options.spacing_px)
            fwd = np.einsum("pc,pc->p", target[b] - target[a], w[b] - w[a])
            bad = link & (fwd <= 0.0)
            if not bad.any():
                break
            drop = np.where(d_self[a[bad]] > d_self[b[bad]], a[bad], b[bad])
            has[drop] = False
            idx = np.flatnonzero(has)

    # anchors win: no pair near an anchor's line point
    if len(anchor_xy):
        da, _ = cKDTree(anchor_xy).query(cxy, k=1)
        has &= da > options.spacing_px
    coherent = centres.coherence[q] >= options.snap_min_coherence
    nrm = np.where(coherent[:, None], tqq[:, ::-1] * [-1.0, 1.0], tw[:, ::-1] * [-1.0, 1.0])
    return _Snap(has, target, nrm, d_self, s, chain_of)


def _snapped_correspondences(corr: Correspondences, base_rows: Correspondences, chains: ChainLike, snap: _Snap,
                             options: CorrespondOptions) -> Correspondences:  # fmt: skip
    """Correspondences from snapped chain points: thinned, with curve ids and per-curve fit."""
    has, target, d_self, s, chain_of = snap.has, snap.target, snap.d_self, snap.s, snap.chain_of
    cxy = np.asarray(chains.xy, dtype=np.float64).reshape(-1, 2)
    P = len(cxy)
    start = np.asarray(chains.start, dtype=np.int64)
    C = len(start) - 1
    # thin to one pair every spacing px along each chain
    idx = np.flatnonzero(has)
    bins = chain_of[idx] * (int(s.max() / options.spacing_px) + 2) + np.floor(s[idx] / options.spacing_px).astype(
        np.int64
    )
    _, first = np.unique(bins, return_index=True)
    keep = idx[first]

    # curve ids: the traced curve a line point lies on, else one new curve per chain
    chain_curve = corr.chain_curve if corr.chain_curve is not None and len(corr.chain_curve) == P else None
    cid = np.full(P, -1, np.int64) if chain_curve is None else np.asarray(chain_curve, np.int64).copy()
    curves = list(corr.curves)
    n_traced = sum(1 for c in curves if c.anchors[0] >= 0)
    curves = curves[:n_traced]
    free = cid < 0
    if free.any():
        uc = np.unique(chain_of[free])
        new_id = np.full(C, -1, np.int64)
        new_id[uc] = len(curves) + np.arange(len(uc))
        cid[free] = new_id[chain_of[free]]
        for c in uc.tolist():
            sl = slice(int(start[c]), int(start[c + 1]))
            L = float(s[int(start[c + 1]) - 1]) if start[c + 1] > start[c] else 0.0
            curves.append(CurveFit(len(curves), (-1, -1), 0, False, L, float("nan"), float("nan"), float("nan"),
                                   float("nan"), float("nan"), 0, cxy[sl], np.zeros((0, 2))))  # fmt: skip
    n_cur = len(curves)
    cnt = np.bincount(cid[keep], minlength=n_cur)
    pts_of = np.bincount(cid, minlength=n_cur)
    got = np.bincount(cid[has], minlength=n_cur)
    dsum = np.bincount(cid[has], d_self[has], minlength=n_cur)
    order = keep[np.lexsort((s[keep], chain_of[keep], cid[keep]))]
    out_curves = []
    for c in curves:
        mine = order[cid[order] == c.id] if cnt[c.id] else order[:0]
        cov = float(got[c.id] / pts_of[c.id]) if pts_of[c.id] else float("nan")
        dm = float(dsum[c.id] / got[c.id]) if got[c.id] else float("nan")
        fields = {"pairs": int(cnt[c.id]), "snap_distance_px": dm, "snap_coverage": cov}
        if c.anchors[0] < 0:
            fields.update(
                used=bool(cnt[c.id]),
                drawing_curve=target[mine],
                drawing_length_px=float(np.linalg.norm(np.diff(target[mine], axis=0), axis=1).sum())
                if len(mine) > 1
                else 0.0,
            )
        out_curves.append(dataclasses.replace(c, **fields))
    keep = order
    v = np.asarray(chains.vertex, np.int64)[keep]
    b = np.asarray(chains.bary, np.float64)[keep]
    return Correspondences(
        vertex=np.concatenate([base_rows.vertex, v]),
        bary=np.concatenate([base_rows.bary, b]),
        xy=np.concatenate([base_rows.xy, target[keep]]),
        mesh_xy=np.concatenate([base_rows.mesh_xy, cxy[keep]]),
        curve=np.concatenate([base_rows.curve, cid[keep]]),
        anchor=np.concatenate([base_rows.anchor, np.full(len(keep), -1, np.int64)]),
        curves=tuple(out_curves),
        anchors=corr.anchors,
        warnings=corr.warnings,
        chain_curve=cid,
    )


class _SmoothField:
    """A smooth image-plane displacement ``D(p)``: one cubic B-spline lattice fitted by regularised least squares.

    Data are full constraints (``D(p) = d``: the anchors, weighted ``anchor_w``) and point-to-line
    constraints (``n . D(p) = b``: a line point must land on the stroke's tangent line, its slide along the
    stroke left free), with a thin-plate bending energy on the control lattice. Unlike the exact multilevel
    fit, the slide along a line is then decided by the anchors and by nearby lines of other directions
    through the field's smoothness, not copied from the previous guess.
    """

    def __init__(self, pts: np.ndarray, spacing_px: float, bending: float, margin: int = 2) -> None:
        h = float(spacing_px)
        lo = np.floor(pts.min(axis=0) / h) * h - margin * h
        hi = np.ceil(pts.max(axis=0) / h) * h + margin * h
        self.h, self.lo = h, lo
        self.nx, self.ny = (np.round((hi - lo) / h).astype(np.int64) + 4).tolist()
        self.n = self.nx * self.ny
        self.bending = float(bending)
        self.coef = np.zeros((2, self.n))
        from scipy import sparse

        def d2(m: int):
            return sparse.diags([np.ones(m - 2), -2.0 * np.ones(m - 2), np.ones(m - 2)], [0, 1, 2], shape=(m - 2, m))

        def d1(m: int):
            return sparse.diags([-np.ones(m - 1), np.ones(m - 1)], [0, 1], shape=(m - 1, m))

        ix, iy = sparse.identity(self.nx), sparse.identity(self.ny)
        ops = [
            sparse.kron(iy, d2(self.nx)),
            sparse.kron(d2(self.ny), ix),
            np.sqrt(2.0) * sparse.kron(d1(self.ny), d1(self.nx)),
        ]
        self.R = sum((o.T @ o for o in ops), sparse.csr_matrix((self.n, self.n))).tocsr()

    def basis(self, p: np.ndarray):
        """Lattice indices ``(N, 16)`` and weights ``(N, 16)`` of points ``(N, 2)``."""
        u = (p - self.lo) / self.h
        i0 = np.floor(u).astype(np.int64)
        t = u - i0
        b = np.stack([(1 - t) ** 3, 3 * t**3 - 6 * t**2 + 4, -3 * t**3 + 3 * t**2 + 3 * t + 1, t**3], axis=-1) / 6.0
        ix = np.clip(i0[:, 0:1] + np.arange(4), 0, self.nx - 1)  # (N, 4)
        iy = np.clip(i0[:, 1:2] + np.arange(4), 0, self.ny - 1)
        idx = (iy[:, :, None] * self.nx + ix[:, None, :]).reshape(-1, 16)
        wts = (b[:, 1, :, None] * b[:, 0, None, :]).reshape(-1, 16)
        return idx, wts

    def __call__(self, p: np.ndarray) -> np.ndarray:
        idx, wts = self.basis(p)
        return np.stack([(wts * self.coef[0][idx]).sum(axis=1), (wts * self.coef[1][idx]).sum(axis=1)], axis=1)

    def fit(self, a_xy, a_d, a_w: float, l_xy, l_n, l_b, l_w=None) -> None:
        """Fit to full constraints ``D(a_xy) = a_d`` (weight ``a_w``) and line constraints ``l_n . D(l_xy) = l_b``.

        The normal equations are summed straight into the banded (upper) storage of a banded Cholesky solve
        (:func:`_accumulate_banded`): the unknowns, node by node with their two components, run along the
        lattice's shorter side, so every control couples only with those at most three nodes away.
        """
        from scipy.linalg import solveh_banded

        k_a, k_l = len(a_xy), len(l_xy)
        if k_a == 0 and k_l == 0:
            self.coef[:] = 0.0
            return
        perm, u = self._order()
        ab = np.zeros((u + 1, 2 * self.n))
        rhs = np.zeros(2 * self.n)
        wsum = 0.0
        if k_a:
            idx, wts = self.basis(a_xy)
            # one row per anchor and component: the controls of that component, the weights of the basis
            rows = np.concatenate([2 * perm[idx], 2 * perm[idx] + 1])
            vals = np.concatenate([wts, wts])
            _accumulate_banded(ab, rhs, u, rows, vals, np.full(2 * k_a, float(a_w)),
                               np.concatenate([a_d[:, 0], a_d[:, 1]]).astype(np.float64))  # fmt: skip
            wsum += 2 * k_a * float(a_w)
        if k_l:
            idx, wts = self.basis(l_xy)
            lw = np.ones(k_l) if l_w is None else np.asarray(l_w, dtype=np.float64)
            rows = np.concatenate([2 * perm[idx], 2 * perm[idx] + 1], axis=1)
            vals = np.concatenate([wts * l_n[:, 0:1], wts * l_n[:, 1:2]], axis=1)
            _accumulate_banded(ab, rhs, u, rows, vals, lw, np.asarray(l_b, dtype=np.float64))
            wsum += float(lw.sum())
        scale = max(wsum / max(self.n, 1), 1e-6)
        ab += self._bending_band() * (self.bending * scale)
        ab[u] += 1e-6 * scale
        sol = solveh_banded(ab, rhs, check_finite=False)
        self.coef = np.stack([sol[2 * perm], sol[2 * perm + 1]])

    def _order(self) -> tuple[np.ndarray, int]:
        """Each lattice node's place along the shorter side ``(n,)``, and the band's half width."""
        if not hasattr(self, "_perm"):
            node = np.arange(self.n)
            iy, ix = node // self.nx, node % self.nx
            self._perm = ix * self.ny + iy if self.nx > self.ny else node
            self._u = 2 * (3 * min(self.nx, self.ny) + 3) + 1
        return self._perm, self._u

    def _bending_band(self) -> np.ndarray:
        """The bending energy of both components in the banded storage of :meth:`fit` (computed once)."""
        if not hasattr(self, "_rband"):
            perm, u = self._order()
            R = self.R.tocoo()
            ab = np.zeros((u + 1, 2 * self.n))
            for c in range(2):
                i, j = 2 * perm[R.row] + c, 2 * perm[R.col] + c
                up = i <= j
                ab[u + i[up] - j[up], j[up]] = R.data[up]  # R is summed (no duplicate entries)
            self._rband = ab
        return self._rband


@numba.njit(cache=True)
def _accumulate_banded(ab, rhs, u, rows, vals, w, b):  # pragma: no cover - compiled
    """Add ``Σ_r w_r a_r a_rᵀ`` and ``Σ_r w_r b_r a_r`` for sparse rows ``a_r`` (unknowns ``rows[r]``, values
    ``vals[r]``) to the upper band ``ab`` (LAPACK layout: ``ab[u + i - j, j] = M[i, j]``, ``i ≤ j``) and ``rhs``."""
    for r in range(rows.shape[0]):
        wr = w[r]
        if wr == 0.0:
            continue
        for e in range(rows.shape[1]):
            i = rows[r, e]
            vi = wr * vals[r, e]
            rhs[i] += vi * b[r]
            for f in range(rows.shape[1]):
                j = rows[r, f]
                if i <= j:
                    ab[u + i - j, j] += vi * vals[r, f]


def refine_correspondences(
    corr: Correspondences,
    chains: ChainLike,
    centres: InkCentres,
    options: CorrespondOptions = CorrespondOptions(),  # noqa: B008 - frozen
) -> Correspondences:
    """Refine traced pairs by warping and snapping: an ICP-like loop with a smooth image-plane field.

    The field starts from the anchors (exact, heavily weighted) and the traced pairs, of which only the
    position across the stroke is trusted (point-to-line: arc-length pairing slides along long curves).
    Each pass pushes every visible line point through the field, snaps it to the ink's centre line
    (:func:`snap_lines_to_ink`'s tests, within a radius that shrinks from pass to pass:
    ``options.refine_radius_px``, 12 to 3 px) and refits the field to the anchors and the snapped points,
    again point-to-line, with Cauchy weights and a bending weight that relaxes from pass to pass
    (``options.refine_bending``) — the schedule of :func:`correspond_auto`, held by the anchors. The wide
    first radius matters where the anchors are few and the curves between them were rejected: the field
    from a handful of anchors can leave a part of the drawing 10–20 px from its line (measured on a
    RiggedFigure case with 4 anchors, where radii 6, 4, 3 px left the head and an arm unmatched, 2.3 px mean
    chamfer against 0.8 px now). The result pairs every snapped line point (thinned to
    ``options.spacing_px``) with the foot of its perpendicular on the ink's centre line.

    Parameters
    ----------
    corr : Correspondences
        From the tracing of :func:`correspond` (its anchors and traced pairs).
    chains : ChainLike
        The line chains ``corr`` was found on.
    centres : InkCentres
        :func:`ink_centres` of the drawing.
    options : CorrespondOptions

    Returns
    -------
    Correspondences
        As :func:`snap_lines_to_ink` returns them; ``corr`` itself where there is nothing to refine.
    """
    arow = np.flatnonzero(corr.anchor >= 0)
    if not options.refine_radius_px or len(chains.xy) == 0 or len(centres) == 0 or len(arow) == 0:
        return corr
    cxy = np.asarray(chains.xy, dtype=np.float64).reshape(-1, 2)
    on = (
        np.array([a.on_line for a in corr.anchors], bool)
        if len(corr.anchors) == len(arow)
        else np.ones(len(arow), bool)
    )
    a_xy, a_d = corr.mesh_xy[arow], corr.xy[arow] - corr.mesh_xy[arow]
    bend = _weights(options.refine_bending)
    field = _SmoothField(np.concatenate([cxy, a_xy]), options.refine_spacing_px, bend[0])
    dense = corr.curve >= 0
    l_xy, x = corr.mesh_xy[dense], corr.xy[dense]
    _, q = centres.tree.query(x, k=1)
    t = centres.tangent[q]
    l_n = np.stack([-t[:, 1], t[:, 0]], axis=1)
    field.fit(a_xy, a_d, options.refine_anchor_weight, l_xy, l_n, np.einsum("pc,pc->p", l_n, x - l_xy))
    anchors = (a_xy, a_d, options.refine_anchor_weight, corr.mesh_xy[arow[on]])
    snap = _snap_coarse_to_fine(chains, cxy, cxy, field, centres, options.refine_radius_px, bend, anchors, options)
    return _snapped_correspondences(corr, _subset(corr, corr.anchor >= 0), chains, snap, options)


def _subset(corr: Correspondences, rows: np.ndarray) -> Correspondences:
    """The rows ``rows`` (bool or indices) of ``corr``, with its curves, anchors and warnings."""
    return dataclasses.replace(
        corr,
        vertex=corr.vertex[rows],
        bary=corr.bary[rows],
        xy=corr.xy[rows],
        mesh_xy=corr.mesh_xy[rows],
        curve=corr.curve[rows],
        anchor=corr.anchor[rows],
    )


# --------------------------------------------------------------------------------------------------
# Automatic correspondence (anchors: "auto")
# --------------------------------------------------------------------------------------------------


def _weights(w) -> tuple[float, ...]:
    """A bending schedule as a tuple (a single number is a schedule of one; empty: ``(1.0,)``)."""
    return tuple(float(v) for v in np.atleast_1d(np.asarray(w, dtype=np.float64))) or (1.0,)


def _snap_coarse_to_fine(chains: ChainLike, cxy: np.ndarray, base: np.ndarray, field: _SmoothField,
                         centres: InkCentres, radii, bend, anchors, options: CorrespondOptions) -> _Snap:
    """Snap the lines to the ink through a smooth field refitted between passes; the last pass's snap.

    Each pass moves every line point ``cxy`` (P, 2) to ``base + field(cxy)``, snaps it (:func:`_snap_points`)
    within the pass's radius (``radii``, coarse to fine) and, but after the last, refits the field
    point-to-line to the snapped points with Cauchy weights (``options.auto_robust_px``, two IRLS rounds) and
    the bending weight ``bend[pass]`` (stiff first, so wrong snaps at the coarse radii do not bend it).
    ``anchors`` is None or ``(a_xy, a_d, weight, snap_xy)``: positions, displacements and weight of the
    anchors held in every fit, and where they are on the lines (their points snap where they were placed).
    """
    a_xy, a_d, a_w, anchor_xy = anchors if anchors is not None else (np.zeros((0, 2)), np.zeros((0, 2)), 0.0,
                                                                     np.zeros((0, 2)))  # fmt: skip
    sigma = float(options.auto_robust_px)
    snap = None
    for it, radius in enumerate(radii):
        snap = _snap_points(chains, base + field(cxy), centres, float(radius), anchor_xy, options)
        if it == len(radii) - 1:
            break
        m = np.flatnonzero(snap.has)
        if len(m) < 3 and not len(a_xy):
            continue
        nrm = snap.normal[m]
        rhs = np.einsum("pc,pc->p", nrm, snap.target[m] - base[m])
        field.bending = float(bend[min(it, len(bend) - 1)])
        wt = np.ones(len(m))
        for _ in range(2):  # IRLS: fit, reweight the residuals (Cauchy), refit
            field.fit(a_xy, a_d, a_w, cxy[m], nrm, rhs, wt)
            res = np.einsum("pc,pc->p", nrm, field(cxy[m])) - rhs
            wt = 1.0 / (1.0 + (res / sigma) ** 2)
    return snap


def correspond_auto(
    chains: ChainLike,
    drawing: Drawing | None = None,
    *,
    centres: InkCentres | None = None,
    options: CorrespondOptions = CorrespondOptions(),  # noqa: B008 - frozen
    where: str = "anchors",
) -> Correspondences:
    """Match the visible lines to the drawing's strokes with no anchors (``anchors: "auto"``).

    The refinement of :func:`refine_correspondences`, started from nothing: a global similarity aligns the
    lines to the ink's centre line (a few robust ICP steps, kept only where it lowers the robust cost), then
    a smooth image-plane field, starting from the identity, is fitted coarse to fine. Each pass pushes every
    visible line point through the similarity and the field, snaps it to the ink with
    :func:`snap_lines_to_ink`'s rules (stroke direction, not beyond a stroke's end or across a gap, not to ink
    another line is much closer to, not to interior strokes, in order along the chain) within
    ``options.auto_radius_px`` (12, 8, 5, 3 px), and refits the field point-to-line with Cauchy weights
    (``options.auto_robust_px``) and a bending weight that relaxes from pass to pass
    (``options.auto_bending``). The last pass's snapped points are the pairs, as the anchor-based path
    makes them (one curve per chain, ``anchors == (-1, -1)``).

    Where the match is unsure, a run of line of at least ``options.unsure_run_px`` with no ink support, or
    with a second stroke about as near as the chosen one (two strokes competing), has no pairs and is
    reported: one ``SnapWarning("unsure", ...)`` per region, with its image box (on the rendering) and chains,
    so the user knows where to add an anchor.

    Parameters
    ----------
    chains : ChainLike
        Visible line chains of the shown mesh at the example frame.
    drawing : Drawing, optional
        The example's drawing (its :func:`ink_centres` are found here unless ``centres`` is given).
    centres : InkCentres, optional
        :func:`ink_centres` of the drawing, when already computed.
    options : CorrespondOptions
    where : str
        How messages name the example, e.g. ``"shot.json: examples[0].anchors"``.

    Returns
    -------
    Correspondences
        No anchor rows; dense pairs on every snapped chain (thinned to ``options.spacing_px``), per-chain
        curves with ``snap_distance_px`` and ``snap_coverage``, and the ``"unsure"`` warnings.
    """
    if centres is None:
        if drawing is None:
            raise ValueError("correspond_auto needs the drawing or its ink centres")
        centres = ink_centres(drawing)
    cxy = np.asarray(chains.xy, dtype=np.float64).reshape(-1, 2)
    P = len(cxy)
    if P == 0 or len(centres) == 0:
        what = "no visible lines" if P == 0 else "no ink"
        return _empty_correspondences([SnapWarning("unsure", (), f"{where} = 'auto': {what}; nothing matched")])
    radii = tuple(float(r) for r in options.auto_radius_px) or (3.0,)
    bend = _weights(options.auto_bending)
    sR, t = _global_similarity(cxy, centres, options.auto_global_steps, radii[0])
    base = cxy @ sR.T + t
    field = _SmoothField(cxy, options.refine_spacing_px, bend[0])
    snap = _snap_coarse_to_fine(chains, cxy, base, field, centres, radii, bend, None, options)
    w = base + field(cxy)
    empty = _empty_correspondences()
    out = _snapped_correspondences(empty, empty, chains, snap, options)
    compete = _competing(chains, w, base, snap, centres, radii[0], options)
    return dataclasses.replace(out, warnings=tuple(_unsure_regions(chains, cxy, snap, compete, options, where)))


def _global_similarity(cxy: np.ndarray, centres: InkCentres, steps: int, radius_px: float):
    """Robust ICP of a similarity ``p -> sR p + t`` of the line points onto the ink's centre line.

    Point-to-point Umeyama steps with Cauchy weights (scale annealed from ``1.5 radius_px`` to ``radius_px / 2``)
    on every 4th line point, nearest ink within ``4 radius_px``; the result is kept only where it lowers the
    robust cost by at least 2 % (else the identity).
    Returns ``sR (2, 2)`` and ``t (2,)``.
    """
    eye, zero = np.eye(2), np.zeros(2)
    if steps <= 0 or len(cxy) < 8:
        return eye, zero
    p = cxy[:: max(1, len(cxy) // 1500)] if len(cxy) > 6000 else cxy[::4] if len(cxy) > 40 else cxy
    sig = 0.5 * radius_px
    cap = 4.0 * radius_px

    def cost(sR, t):
        d, _ = centres.tree.query(p @ sR.T + t, k=1, distance_upper_bound=cap)
        return float(np.log1p((np.minimum(d, cap) / sig) ** 2).sum())

    best = (eye, zero)
    c0 = cost(eye, zero)
    sR, t = eye, zero
    n = int(steps)
    for i in range(n):
        w = p @ sR.T + t
        d, q = centres.tree.query(w, k=1, distance_upper_bound=cap)
        ok = np.isfinite(d)
        if ok.sum() < 8:
            break
        a, b = p[ok], centres.xy[q[ok]]
        s_i = sig * 3.0 ** (1.0 - i / max(n - 1, 1))  # annealed: wide first, then robust
        wt = 1.0 / (1.0 + (d[ok] / s_i) ** 2)
        wt /= wt.sum()
        ma, mb = wt @ a, wt @ b
        A, B = a - ma, b - mb
        S = (B * wt[:, None]).T @ A  # cross-covariance
        U, sv, Vt = np.linalg.svd(S)
        D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt))])
        R = U @ D @ Vt
        var = float((wt * (A * A).sum(axis=1)).sum())
        scale = float(np.trace(np.diag(sv) @ D) / max(var, 1e-12))
        scale = float(np.clip(scale, 0.7, 1.4))
        sR, t = scale * R, mb - scale * R @ ma
    c1 = cost(sR, t)
    if c1 < 0.98 * c0:
        best = (sR, t)
    return best


def _competing(chains: ChainLike, w: np.ndarray, base: np.ndarray, snap: _Snap, centres: InkCentres,
               radius_px: float, options: CorrespondOptions) -> np.ndarray:  # fmt: skip
    """Snapped line points that a second stroke competes for. ``-> (P,)``.

    A competitor is centre line along the warped line's direction, at least 2 px across from the chosen ink,
    that no other line snapped to (within 1.5 px), in a blob that belongs to the lines, and about as near to
    the line's starting position ``base`` (within ``options.unsure_compete_px`` of the chosen ink's distance,
    inside ``radius_px``): from where the line started, the drawing does not say which stroke it is.
    """
    from scipy.spatial import cKDTree

    out = np.zeros(len(w), bool)
    idx = np.flatnonzero(snap.has)
    if len(idx) < 2:
        return out
    tw = _chain_tangents(w, np.asarray(chains.start, np.int64), np.asarray(chains.closed, bool))[idx]
    k = int(min(16, len(centres)))
    d1 = np.linalg.norm(snap.target[idx] - base[idx], axis=1)
    dist, cand = centres.tree.query(base[idx], k=k, distance_upper_bound=radius_px)
    dist, cand = dist.reshape(len(idx), k), cand.reshape(len(idx), k)
    valid = np.isfinite(dist) & (dist <= (d1 + options.unsure_compete_px)[:, None])
    ci = np.where(valid, cand, 0)
    cos = np.abs(np.einsum("pkc,pc->pk", centres.tangent[ci], tw))
    valid &= (cos >= np.cos(np.radians(options.snap_angle_deg))) | (centres.coherence[ci] < options.snap_min_coherence)
    valid &= np.abs(np.einsum("pkc,pc->pk", centres.xy[ci] - snap.target[idx][:, None], snap.normal[idx])) > 2.0
    # ink that belongs to the lines at all (the blobs near the final warped lines: not interior strokes)
    d_ink, _ = cKDTree(w).query(centres.xy, k=1, distance_upper_bound=radius_px)
    frac = np.bincount(centres.component, np.isfinite(d_ink).astype(np.float64), minlength=centres.n_components)
    frac /= np.maximum(np.bincount(centres.component, minlength=centres.n_components), 1)
    valid &= (frac >= options.snap_blob_fraction)[centres.component[ci]]
    if not valid.any():
        return out
    # claimed ink: the snapped target of another line (or of a part of this chain far along it) is there
    r, c = np.nonzero(valid)
    kk = int(min(8, len(idx)))
    dt, jt = cKDTree(snap.target[idx]).query(centres.xy[ci[r, c]], k=kk, distance_upper_bound=1.5)
    dt, jt = dt.reshape(len(r), kk), jt.reshape(len(r), kk)
    ok = np.isfinite(dt)
    jt = np.where(ok, jt, 0)
    ch, sa = snap.chain_of[idx], snap.s[idx]
    other = (ch[jt] != ch[r][:, None]) | (np.abs(sa[jt] - sa[r][:, None]) > 8.0)
    free = ~(ok & other).any(axis=1)
    hit = np.zeros(len(idx), bool)
    hit[r[free]] = True
    out[idx] = hit
    return out


def _unsure_regions(chains: ChainLike, cxy: np.ndarray, snap: _Snap, compete: np.ndarray,
                    options: CorrespondOptions, where: str) -> list[SnapWarning]:  # fmt: skip
    """``"unsure"`` warnings: long runs of line points with no ink support or competing strokes, by region."""
    bad = ~snap.has | compete
    P = len(bad)
    if not bad.any():
        return []
    chain_of, s = snap.chain_of, snap.s
    new = np.ones(P, bool)
    new[1:] = ~bad[:-1] | (chain_of[1:] != chain_of[:-1])
    run = np.cumsum(new) - 1
    ids = run[bad]
    bidx = np.flatnonzero(bad)
    first = np.full(run[-1] + 1, -1, np.int64)
    last = np.full(run[-1] + 1, -1, np.int64)
    first[ids[::-1]] = bidx[::-1]
    last[ids] = bidx
    runs = [(int(f), int(la)) for f, la in zip(first, last, strict=True)
            if f >= 0 and s[la] - s[f] >= options.unsure_run_px]  # fmt: skip
    if not runs:
        return []
    boxes = np.array([[*cxy[f : la + 1].min(axis=0), *cxy[f : la + 1].max(axis=0)] for f, la in runs])
    # regions: runs whose boxes (grown by 8 px) overlap
    parent = list(range(len(runs)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    g = 8.0
    for i in range(len(runs)):
        for j in range(i + 1, len(runs)):
            a, b = boxes[i], boxes[j]
            if a[0] - g <= b[2] and b[0] - g <= a[2] and a[1] - g <= b[3] and b[1] - g <= a[3]:
                parent[root(i)] = root(j)
    groups: dict[int, list[int]] = {}
    for i in range(len(runs)):
        groups.setdefault(root(i), []).append(i)
    out = []
    for members in groups.values():
        box = boxes[members]
        bb = (float(box[:, 0].min()), float(box[:, 1].min()), float(box[:, 2].max()), float(box[:, 3].max()))
        pts = np.concatenate([np.arange(runs[i][0], runs[i][1] + 1) for i in members])
        length = float(sum(s[runs[i][1]] - s[runs[i][0]] for i in members))
        n_comp = int(np.count_nonzero(compete[pts]))
        why = ("two strokes compete for the line" if n_comp > 0.5 * len(pts)
               else "no ink follows the line")  # fmt: skip
        ch = tuple(sorted({int(chain_of[runs[i][0]]) for i in members}))
        out.append(SnapWarning(
            "unsure", (),
            f"{where} = 'auto': {why} along {length:.0f} px of the rendering's lines in x {bb[0]:.0f}-{bb[2]:.0f}, "
            f"y {bb[1]:.0f}-{bb[3]:.0f} (chains {list(ch)}); no pairs there. Add an anchor there if the drawing "
            "has that line", length, bb, ch))  # fmt: skip
    out.sort(key=lambda w_: -w_.distance_px)
    return out


# --------------------------------------------------------------------------------------------------
# Picture
# --------------------------------------------------------------------------------------------------

_MESH_RGB = (0.93, 0.45, 0.05)  # orange: the character's lines
_TRACE_RGB = (0.05, 0.65, 0.25)  # green: the traced ink
_INK_RGB = (0.10, 0.16, 0.55)  # dark blue: the drawing
_BAD_RGB = (0.85, 0.05, 0.10)
_GIVEN_RGB = (0.55, 0.15, 0.70)  # purple: pairs given by another program


def correspondence_image(rendering: np.ndarray, drawing: Drawing, corr: Correspondences, title: str = "",
                         given: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:  # fmt: skip
    """A picture of the correspondences for the animator. ``-> (H, W, 3) uint8``.

    The rendering is shown light, the drawing's ink dark blue over it; every matched curve is drawn on
    both sides (orange: the character's line, green: the ink it was matched to; red: a curve that was
    traced but not used), with thin grey ticks joining some of the pairs; each anchor is a numbered dot
    on both sides (orange on the rendering, green on the drawing) joined by a line, red if it has a
    warning; anchors used as placed (no drawing to snap to) are the same dots. Regions of an automatic match
    that are unsure (``SnapWarning("unsure")``) are red boxes. Dense pairs given by another program
    (``given``) are purple ticks from the mesh point to its drawing position.

    Parameters
    ----------
    rendering : (H, W, 4) or (H, W, 3) uint8
        The shown frame (toon or lines-only render).
    drawing : Drawing
    corr : Correspondences
    title : str
        Written in the legend (e.g. ``"frame 30"``).
    given : ((Q, 2), (Q, 2)) float, optional
        The example's given pairs: mesh points at te and drawing positions, pixels.
    """
    from PIL import Image, ImageDraw, ImageFont

    H, W = drawing.shape
    img = np.asarray(rendering)
    if img.shape[2] == 4:
        a = img[..., 3:4].astype(np.float64) / 255.0
        base = img[..., :3].astype(np.float64) / 255.0 * a + (1.0 - a)
    else:
        base = img[..., :3].astype(np.float64) / 255.0
    base = 0.62 + 0.38 * base  # light
    ink = drawing.ink.astype(np.float64)[..., None] * 0.85
    base = base * (1.0 - ink) + np.asarray(_INK_RGB) * ink
    scale = 2 if max(H, W) <= 1000 else 1  # draw at 2x for legible marks and text
    im = Image.fromarray(np.round(np.clip(base, 0, 1) * 255).astype(np.uint8)).resize(
        (W * scale, H * scale), Image.Resampling.BICUBIC
    )
    d = ImageDraw.Draw(im, "RGBA")
    rgb = lambda c, a=255: (int(c[0] * 255), int(c[1] * 255), int(c[2] * 255), a)  # noqa: E731
    S = lambda p: [(float(x) * scale, float(y) * scale) for x, y in p]  # noqa: E731
    for c in corr.curves:
        if len(c.drawing_curve) and not c.used:
            d.line(S(c.drawing_curve), fill=rgb(_BAD_RGB, 200), width=2 * scale)
    rows = np.flatnonzero(corr.curve >= 0)
    for k in rows[::3]:
        d.line(S([corr.mesh_xy[k], corr.xy[k]]), fill=(90, 90, 90, 150), width=1)
    n_given = 0 if given is None else len(given[0])
    if n_given:
        g_mesh, g_xy = np.asarray(given[0], np.float64), np.asarray(given[1], np.float64)
        for k in range(0, n_given, max(1, n_given // 400)):  # at most ~400 ticks: legible
            d.line(S([g_mesh[k], g_xy[k]]), fill=rgb(_GIVEN_RGB, 170), width=max(1, scale))
            d.point(S([g_xy[k]]), fill=rgb(_GIVEN_RGB, 255))
    for c in corr.curves:
        d.line(S(c.mesh_curve), fill=rgb(_MESH_RGB, 230), width=int(1.5 * scale))
        if c.used:  # a snapped curve's points, in order along its chains: not joined across what they skip
            dc = np.asarray(c.drawing_curve, dtype=np.float64).reshape(-1, 2)
            cut = np.flatnonzero(np.linalg.norm(np.diff(dc, axis=0), axis=1) > 12.0) + 1
            for piece in np.split(dc, cut) if c.anchors[0] < 0 else [dc]:
                d.line(S(piece), fill=rgb(_TRACE_RGB, 230), width=int(1.5 * scale))
    try:
        font = ImageFont.load_default(size=11 * scale)
        small = ImageFont.load_default(size=9 * scale)
    except TypeError:  # Pillow without FreeType
        font = small = ImageFont.load_default()
    unsure = [w for w in corr.warnings if w.kind == "unsure" and w.bbox is not None]
    for w in unsure:
        x0, y0, x1, y1 = w.bbox
        d.rectangle([(x0 - 3) * scale, (y0 - 3) * scale, (x1 + 3) * scale, (y1 + 3) * scale],
                    outline=rgb(_BAD_RGB, 230), width=2 * scale)  # fmt: skip
    warned = {i for w in corr.warnings if w.kind == "no_line_near" for i in w.anchors}
    rad = 3.5 * scale
    snapped = {a.index for a in corr.anchors}
    placed = [(int(i), corr.mesh_xy[r], corr.xy[r]) for r, i in enumerate(corr.anchor) if i >= 0 and i not in snapped]
    dots = [(a.index, a.mesh_xy, a.xy) for a in corr.anchors] + placed
    for index, m_xy, d_xy in dots:
        (mx, my), (xx, xy_) = np.asarray(m_xy) * scale, np.asarray(d_xy) * scale
        d.line([(mx, my), (xx, xy_)], fill=(20, 20, 20, 220), width=max(1, scale))
        col_m = _BAD_RGB if index in warned else _MESH_RGB
        d.ellipse([mx - rad, my - rad, mx + rad, my + rad], fill=rgb(col_m), outline=(0, 0, 0, 255))
        d.ellipse([xx - rad, xy_ - rad, xx + rad, xy_ + rad], fill=rgb(_TRACE_RGB), outline=(0, 0, 0, 255))
        d.text((xx + rad + 1, xy_ - rad - 2 * scale), str(index), font=font, fill=(0, 0, 0, 255),
               stroke_width=2, stroke_fill=(255, 255, 255, 255))  # fmt: skip
    used = sum(c.used for c in corr.curves)
    legend = [
        (None, title or "correspondences"),
        (_MESH_RGB, "character's lines (rendering)"),
        (_INK_RGB, "drawing's ink"),
        (_TRACE_RGB, f"traced ink: {used} curves, {corr.n_pairs} pairs"),
    ]
    if n_given:
        legend.append((_GIVEN_RGB, f"given pairs: {n_given} (used as given)"))
    if any(not c.used for c in corr.curves):
        legend.append((_BAD_RGB, "traced but not used (see report)"))
    if unsure:
        legend.append((_BAD_RGB, f"unsure: {len(unsure)} region(s), add anchors"))
    if corr.warnings:
        legend.append((None, f"{len(corr.warnings)} warning(s) in report.json"))
    x0, y0, lh = 6 * scale, 6 * scale, 12 * scale
    d.rectangle([x0 - 3 * scale, y0 - 3 * scale, x0 + 190 * scale, y0 + lh * len(legend) + 2 * scale],
                fill=(255, 255, 255, 215), outline=(120, 120, 120, 255))  # fmt: skip
    for k, (col, text) in enumerate(legend):
        y = y0 + k * lh
        if col is not None:
            d.line([(x0, y + lh / 2), (x0 + 14 * scale, y + lh / 2)], fill=rgb(col), width=3 * scale)
        d.text((x0 + (18 * scale if col is not None else 0), y), text, font=small if col else font,
               fill=(0, 0, 0, 255))  # fmt: skip
    return np.asarray(im.convert("RGB"))
