"""The renderer's front door: toon frames (cel shading + black lines) and line-only "drawing" frames."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from drawover.geometry.mesh import vertex_normals, weld_by_position
from drawover.view.camera import Camera
from drawover.view.lines import (
    SILHOUETTE,
    LineSet,
    LineTopology,
    auto_line_width,
    draw_lines,
    extract_lines,
    line_topology,
)
from drawover.view.raster import RasterBuffers, rasterize
from drawover.view.silhouettes import ChainSet, extract_chains
from drawover.view.toon import shade

__all__ = ["FrameRender", "RenderStyle", "render_buffers", "render_frame"]

_SMOOTH_REACH_PX = 3.0  # a refined silhouette this close to the polygonal outline draws that part of it


@dataclass(frozen=True)
class RenderStyle:
    """How a frame looks.

    Attributes
    ----------
    bands : int
        Cel-shading tone steps.
    line_width_px : float or None
        Stroke width in pixels; None scales 2 px at 640×480 with the image diagonal.
    crease_deg : float
        Dihedral angle above which an edge is drawn as a crease.
    lines_only : bool
        Black lines on opaque white, no shading (a "drawing" for tracing and tests).
    background : (4,) float in [0, 1] or None
        Straight RGBA composited under the frame; None leaves it transparent (ignored in lines-only mode).
    line_color : (3,) float in [0, 1]
    min_silhouette_widths : float
        Inner silhouette chains shorter than this many stroke widths are not drawn (see
        :func:`~drawover.view.silhouettes.extract_chains`); 0 draws them all.
    line_method : {"chains", "face-pair"}
        ``"chains"``: smooth silhouettes, creases and boundaries as visible chains of mesh points
        (:func:`~drawover.view.silhouettes.extract_chains`), the lines the correspondence stage uses.
        ``"face-pair"``: the simple fallback, edges between front and back faces
        (:func:`~drawover.view.lines.extract_lines`).
    refine : int or None
        Sub-division level for smooth silhouettes of coarse meshes (``"chains"`` only); None picks it from
        the projected edge length, 1 is off.
    """

    bands: int = 3
    line_width_px: float | None = None
    crease_deg: float = 60.0
    lines_only: bool = False
    background: tuple[float, float, float, float] | None = None
    line_color: tuple[float, float, float] = (0.0, 0.0, 0.0)
    min_silhouette_widths: float = 2.0
    line_method: str = "chains"
    refine: int | None = None


_LINE_METHODS = ("chains", "face-pair")


@dataclass(frozen=True, eq=False)
class FrameRender:
    """A rendered frame with what was computed on the way (for line picking, visibility and metrics).

    Attributes
    ----------
    image : (H, W, 4) uint8
        Straight-alpha RGBA.
    buffers : RasterBuffers
    line_coverage : (H, W) float32
        Stroke coverage in [0, 1]. With ``"chains"`` it also inks the few pieces of the polygonal outline that
        the smooth silhouettes of a coarse mesh pass inside of by more than a pixel.
    chains : ChainSet or None
        The visible line chains drawn into the image (``line_method="chains"``, the default).
    lines : LineSet
        Visible face-pair line segments on mesh edges (:func:`~drawover.view.lines.extract_lines`): drawn
        with ``line_method="face-pair"``; with ``"chains"`` computed on first access, for callers that
        want points on mesh edges.
    """

    image: np.ndarray
    buffers: RasterBuffers
    line_coverage: np.ndarray
    chains: ChainSet | None = None
    _lines: LineSet | None = field(default=None, repr=False)
    _lines_fn: Callable[[], LineSet] | None = field(default=None, repr=False)

    @property
    def lines(self) -> LineSet:
        """Face-pair segments (see the class notes); computed once on first access."""
        if self._lines is None and self._lines_fn is not None:
            object.__setattr__(self, "_lines", self._lines_fn())
        return self._lines


def render_buffers(
    camera: Camera,
    vertices_world: np.ndarray,
    faces: np.ndarray,
    colors: np.ndarray,
    style: RenderStyle = RenderStyle(),  # noqa: B008 - frozen, immutable default
    weld: np.ndarray | None = None,
    topology: LineTopology | None = None,
    normals_world: np.ndarray | None = None,
) -> FrameRender:
    """Render one frame and keep the raster buffers and lines.

    Parameters
    ----------
    camera : Camera
    vertices_world : (V, 3) float
        Posed vertices in world space.
    faces : (F, 3) int
        Counter-clockwise seen from the front.
    colors : (V, 4), (V, 3) or (4,) float in [0, 1]
        Straight RGBA base colour per vertex (or one for all).
    style : RenderStyle
    weld : (V,) int, optional
        :func:`~drawover.geometry.mesh.weld_by_position` of the mesh; computed once here when omitted.
        Smooth shading normals and line adjacency use it, so unwelded meshes shade smoothly and show no
        seams.
    topology : LineTopology, optional
        :func:`~drawover.view.lines.line_topology` of the mesh, to skip rebuilding it every frame.
    normals_world : (V, 3) float, optional
        Shading normals of the posed vertices, e.g. the mesh's bind normals skinned with
        :func:`~drawover.rig.skinning.skin_normals` (smoother than facet normals of a coarse or
        marching-cubes mesh); default: area-weighted normals of the posed, welded positions.

    Returns
    -------
    FrameRender
    """
    v = np.asarray(vertices_world, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"render: vertices must have shape (V, 3), got {v.shape}")
    if style.line_method not in _LINE_METHODS:
        raise ValueError(f"render: line_method {style.line_method!r} is not one of {_LINE_METHODS}")
    if normals_world is not None:
        normals_world = np.asarray(normals_world, dtype=np.float64)
        if normals_world.shape != v.shape:
            raise ValueError(f"render: normals_world must have shape {v.shape}, got {normals_world.shape}")
    if weld is None and (topology is None or not style.lines_only):
        weld = weld_by_position(v)
    buffers = rasterize(camera, v, f, barycentrics=not style.lines_only)  # only the cel shading reads them
    H, W = buffers.shape
    topo = line_topology(v, f, weld) if topology is None else topology
    width = auto_line_width(W, H) if style.line_width_px is None else style.line_width_px
    min_px = style.min_silhouette_widths * width

    def face_pair() -> LineSet:
        return extract_lines(camera, v, f, buffers, topo, crease_deg=style.crease_deg, min_silhouette_px=min_px)

    chains = None
    lines = None
    if style.line_method == "chains":
        chains = extract_chains(camera, v, f, buffers, topology=topo,
                                crease_deg=style.crease_deg, refine=style.refine, spacing_px=1.0,
                                min_inner_silhouette_px=min_px)  # fmt: skip
        cov = draw_lines(chains.segments(), (H, W), width)
        gaps = _outline_gaps(camera, v, f, buffers, topo, cov, chains, width)
        if len(gaps):
            cov = np.maximum(cov, draw_lines(gaps, (H, W), width))
    else:
        lines = face_pair()
        cov = draw_lines(lines, (H, W), width)
    ink = np.asarray(style.line_color, np.float32).reshape(3)
    bg = np.zeros(4, np.float32) if style.background is None else np.asarray(style.background, np.float32).reshape(4)
    if style.lines_only:
        base = np.zeros((1, 1, 4), np.float32)  # not read
    else:
        normals = vertex_normals(v, f, weld=weld) if normals_world is None else normals_world
        base = shade(buffers, camera, v, f, colors, normals, bands=style.bands)
        if getattr(chains, "lift", None) is not None:
            base = _fill_to_smooth_outline(camera, v, chains, buffers, base)
    image = np.empty((H, W, 4), np.uint8)
    _composite(np.ascontiguousarray(base, np.float32), np.ascontiguousarray(cov, np.float32), ink, bg,
               bool(style.lines_only), image)  # fmt: skip
    return FrameRender(
        image=image, buffers=buffers, line_coverage=cov, chains=chains, _lines=lines, _lines_fn=face_pair
    )


@numba.njit(cache=True)
def _composite(base, cov, ink, bg, lines_only, out):  # pragma: no cover - compiled
    """Lines over the shaded fill over the background, straight alpha, in one pass. ``-> out (H, W, 4) uint8``.

    ``base (H, W, 4)`` straight-alpha fill, ``cov (H, W)`` line coverage, ``ink (3,)``, ``bg (4,)`` straight
    alpha (alpha 0: none), all float32 and computed in float32 as the array expressions would be. With
    ``c = cov``: ``α = c + (1 - c) α_fill``, premultiplied colour ``c ink + (1 - c) α_fill rgb_fill``, then
    the background under both; colour divided by α again. ``lines_only``: ink on opaque white.
    """
    H, W = cov.shape
    one, zero, full = np.float32(1.0), np.float32(0.0), np.float32(255.0)
    for y in numba.prange(H):
        for x in range(W):
            c = cov[y, x]
            if lines_only:
                for k in range(3):
                    v = one - c * (one - ink[k])
                    out[y, x, k] = np.uint8(np.rint(min(max(v, zero), one) * full))
                out[y, x, 3] = 255
                continue
            a_s = base[y, x, 3]
            alpha = c + (one - c) * a_s
            keep = (one - alpha) * bg[3]
            a_out = alpha + keep
            for k in range(3):
                pm = c * ink[k] + (one - c) * a_s * base[y, x, k]
                if bg[3] > zero:
                    pm = pm + keep * bg[k]
                v = pm / a_out if a_out > zero else zero
                out[y, x, k] = np.uint8(np.rint(min(max(v, zero), one) * full))
            out[y, x, 3] = np.uint8(np.rint(min(max(a_out, zero), one) * full))


def _outline_gaps(camera, v, f, buffers, topo, cov, chains: ChainSet | None = None, width: float = 1.0) -> np.ndarray:
    """Face-pair outline segments that the drawn chains miss, ``(S, 2, 2)``.

    The smooth silhouette can run a pixel or two inside the polygonal outline that is rasterised; where the
    stroke does not reach a piece of that outline (its middle has no ink and touches the background), the
    piece itself is drawn, so the body's edge is always inked. On a refined coarse mesh (``chains.lift`` set)
    the silhouette lies on the smooth patch over the faces, a few pixels off the polygonal outline on either
    side; there every piece whose middle touches the background is walked pixel by pixel and only its runs
    farther than :data:`_SMOOTH_REACH_PX` (plus half a stroke) from every silhouette point are drawn, so the
    outline is neither drawn twice nor left bare where the smooth line turns away from it.
    """
    fp = extract_lines(camera, v, f, buffers, topo, kinds=(SILHOUETTE,))
    if len(fp) == 0:
        return np.zeros((0, 2, 2))
    H, W = buffers.shape
    mid = 0.5 * (fp.segments[:, 0] + fp.segments[:, 1])
    px = np.clip(np.floor(mid[:, 0]).astype(np.int64), 0, W - 1)
    py = np.clip(np.floor(mid[:, 1]).astype(np.int64), 0, H - 1)
    bg = ~buffers.coverage
    near_bg = np.zeros(len(mid), bool)
    for dy in (-1, 0, 1):  # 3x3 neighbourhood
        for dx in (-1, 0, 1):
            near_bg |= bg[np.clip(py + dy, 0, H - 1), np.clip(px + dx, 0, W - 1)]
    if getattr(chains, "lift", None) is None:
        return fp.segments[near_bg & (cov[py, px] < 0.5)]
    from scipy.spatial import cKDTree

    seg = fp.segments[near_bg]
    sil = chains.xy[np.repeat(chains.kind == SILHOUETTE, np.diff(chains.start))]
    if len(seg) == 0 or len(sil) == 0:
        return seg
    # samples about a pixel apart along every piece, both ends included
    n = np.maximum(1, np.ceil(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)).astype(np.int64))
    sid = np.repeat(np.arange(len(seg)), n + 1)
    u = (np.arange(len(sid)) - np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)) / np.repeat(n, n + 1)
    q = seg[sid, 0] + u[:, None] * (seg[sid, 1] - seg[sid, 0])
    reach = _SMOOTH_REACH_PX + 0.5 * width
    d, _ = cKDTree(sil).query(q, distance_upper_bound=reach + 1.0)
    bare = d > reach
    # grown by the reach along its piece, so a drawn run meets the smooth line it leaves
    grown = bare.copy()
    for k in range(1, int(np.ceil(reach)) + 1):
        grown[k:] |= bare[:-k] & (sid[k:] == sid[:-k])
        grown[:-k] |= bare[k:] & (sid[:-k] == sid[k:])
    bare = grown
    # consecutive bare samples of one piece make a drawn sub-segment
    k = np.flatnonzero(bare[:-1] & bare[1:] & (sid[:-1] == sid[1:]))
    return np.stack([q[k], q[k + 1]], axis=1)


def _fill_to_smooth_outline(camera: Camera, v: np.ndarray, chains: ChainSet, buffers: RasterBuffers,
                            base: np.ndarray) -> np.ndarray:  # fmt: skip
    """The flat fill grown out to a refined silhouette that is drawn beyond it (``chains.lift`` set).

    Between every drawn silhouette step and its support on the flat faces lies a thin quad (its world points,
    :meth:`ChainSet.world`, and their supports, :meth:`ChainSet.weights`); the background pixels those quads
    cover take the colour of the nearest shaded pixel, so the fill meets its outline. ``base (H, W, 4)``.
    """
    on = np.repeat(chains.kind == SILHOUETTE, np.diff(chains.start))
    P = chains.n_points
    nxt = np.arange(1, P + 1)
    nxt[chains.start[1:] - 1] = np.where(chains.closed, chains.start[:-1], -1)
    i = np.flatnonzero(on & (nxt >= 0))
    if len(i) == 0:
        return base
    j = nxt[i]
    pts = np.concatenate([chains.weights(v), chains.world(v)])
    tris = np.concatenate([np.stack([i, j, P + i], axis=1), np.stack([j, P + j, P + i], axis=1)])
    paint = (rasterize(camera, pts, tris, barycentrics=False).face_id >= 0) & (buffers.face_id < 0)
    if not paint.any():
        return base
    from scipy.spatial import cKDTree

    # the nearest shaded pixel is on the fill's border: a covered pixel with a background 4-neighbour
    cov = np.pad(buffers.face_id >= 0, 1)
    inner = cov[1:-1, 1:-1]
    border = inner & ~(cov[:-2, 1:-1] & cov[2:, 1:-1] & cov[1:-1, :-2] & cov[1:-1, 2:])
    by, bx = np.nonzero(border)
    if len(by) == 0:
        return base
    py, px = np.nonzero(paint)
    _, k = cKDTree(np.stack([by, bx], axis=1)).query(np.stack([py, px], axis=1))
    out = base.copy()
    out[py, px] = base[by[k], bx[k]]
    return out


def render_frame(
    camera: Camera,
    vertices_world: np.ndarray,
    faces: np.ndarray,
    colors: np.ndarray,
    style: RenderStyle = RenderStyle(),  # noqa: B008 - frozen, immutable default
    weld: np.ndarray | None = None,
    topology: LineTopology | None = None,
    normals_world: np.ndarray | None = None,
) -> np.ndarray:
    """Render one toon frame. See :func:`render_buffers` for the parameters.

    Returns
    -------
    (H, W, 4) uint8
        Straight-alpha RGBA: cel-shaded mesh with black lines on a transparent background (or on
        ``style.background``); in ``style.lines_only`` mode black lines on opaque white.
    """
    return render_buffers(camera, vertices_world, faces, colors, style, weld, topology, normals_world).image
