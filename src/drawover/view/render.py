"""The renderer's front door: toon frames (cel shading + black lines) and line-only "drawing" frames."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drawover.errors import DrawoverError
from drawover.geometry.mesh import vertex_normals, weld_by_position
from drawover.view.camera import Camera
from drawover.view.lines import LineSet, LineTopology, auto_line_width, draw_lines, extract_lines, line_topology
from drawover.view.raster import RasterBuffers, rasterize
from drawover.view.toon import shade

__all__ = ["FrameRender", "RenderStyle", "render_buffers", "render_frame"]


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
        :func:`~drawover.view.lines.extract_lines`); 0 draws them all.
    """

    bands: int = 3
    line_width_px: float | None = None
    crease_deg: float = 60.0
    lines_only: bool = False
    background: tuple[float, float, float, float] | None = None
    line_color: tuple[float, float, float] = (0.0, 0.0, 0.0)
    min_silhouette_widths: float = 2.0


@dataclass(frozen=True, eq=False)
class FrameRender:
    """A rendered frame with what was computed on the way (for line picking, visibility and metrics).

    Attributes
    ----------
    image : (H, W, 4) uint8
        Straight-alpha RGBA.
    buffers : RasterBuffers
    lines : LineSet
        Visible line segments drawn into the image.
    line_coverage : (H, W) float32
        Stroke coverage in [0, 1].
    """

    image: np.ndarray
    buffers: RasterBuffers
    lines: LineSet
    line_coverage: np.ndarray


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
        raise DrawoverError(f"render: vertices must have shape (V, 3), got {v.shape}")
    if weld is None and (topology is None or not style.lines_only):
        weld = weld_by_position(v)
    buffers = rasterize(camera, v, f)
    H, W = buffers.shape
    topo = line_topology(v, f, weld) if topology is None else topology
    width = auto_line_width(W, H) if style.line_width_px is None else style.line_width_px
    lines = extract_lines(
        camera, v, f, buffers, topo, crease_deg=style.crease_deg, min_silhouette_px=style.min_silhouette_widths * width
    )
    cov = draw_lines(lines, (H, W), width)
    c = cov[..., None]
    ink = np.asarray(style.line_color, np.float32).reshape(3)
    if style.lines_only:
        rgba = np.ones((H, W, 4), np.float32)
        rgba[..., :3] = 1.0 - c * (1.0 - ink)
    else:
        if normals_world is None:
            normals = vertex_normals(v, f, weld=weld)
        else:
            normals = np.asarray(normals_world, dtype=np.float64)
            if normals.shape != v.shape:
                raise DrawoverError(f"render: normals_world must have shape {v.shape}, got {normals.shape}")
        base = shade(buffers, camera, v, f, colors, normals, bands=style.bands)
        a_s = base[..., 3:4]
        alpha = c + (1.0 - c) * a_s
        premul = c * ink + (1.0 - c) * a_s * base[..., :3]
        if style.background is not None:
            bg = np.asarray(style.background, np.float32).reshape(4)
            premul = premul + (1.0 - alpha) * bg[3] * bg[:3]
            alpha = alpha + (1.0 - alpha) * bg[3]
        rgb = np.divide(premul, alpha, out=np.zeros_like(premul), where=alpha > 0)
        rgba = np.concatenate([rgb, alpha], axis=-1)
    image = np.round(np.clip(rgba, 0.0, 1.0) * 255.0).astype(np.uint8)
    return FrameRender(image=image, buffers=buffers, lines=lines, line_coverage=cov)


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
