"""Measuring how well a stylized frame matches its drawing: line chamfer, silhouette IoU, pair errors.

Definitions (used by the correspondence tests and the quality table):

- **Line samples.** A set of 2D line segments (pixels) is turned into points every
  :data:`SPACING_PX` along each segment, both ends included (:func:`segment_points`). Curves given as
  dense samples (a synthetic drawing's centrelines) are used as they are.
- **Mean symmetric chamfer distance** between point sets ``A`` and ``B``:
  ``0.5 * (mean_{a in A} min_{b in B} |a - b| + mean_{b in B} min_{a in A} |a - b|)``, exact Euclidean
  distances from a KD-tree, in pixels (:func:`chamfer`). Both directions are reported as well, and the
  95th percentile and maximum of the pooled distances.
- **The stylized frame's visible silhouette** is every visible line the renderer draws on the stylized
  mesh at the example frame (smooth silhouettes, creases and boundaries:
  :func:`~drawover.view.render.render_buffers` in lines-only style, its chains), as segments
  (:func:`visible_line_segments`). A synthetic drawing is made from the same renderer's lines of the true
  frame, so the two are alike in kind.
- **The drawing's lines** are the true centrelines of its outline strokes after the wobble, gaps not
  removed (a gap is erased ink, not missing line) and the extra interior strokes left out
  (:meth:`~drawover.demo.drawing.SyntheticDrawing.line_points`).
- **Mask chamfer** (:func:`mask_chamfer`): the same mean symmetric distance between two boolean masks,
  from :func:`scipy.ndimage.distance_transform_edt` (pixel-centre distances, so quantised to the grid);
  for rasterised lines where no segments are at hand.
- **Silhouette IoU** (:func:`iou`): ``|A ∩ B| / |A ∪ B|`` of two coverage masks, e.g. the pixels each
  mesh covers (:func:`coverage_mask`); 1 for two empty masks.
- **Pair error** (:func:`pair_errors`): the Euclidean distance between each found drawing position and
  the true one of the same mesh point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drawover.view.camera import Camera

__all__ = [
    "SPACING_PX",
    "Chamfer",
    "ErrorStats",
    "chamfer",
    "coverage_mask",
    "iou",
    "mask_chamfer",
    "pair_errors",
    "segment_points",
    "visible_line_segments",
]

#: Sample spacing along segments, pixels.
SPACING_PX = 0.25


@dataclass(frozen=True)
class Chamfer:
    """Chamfer distances between two point sets ``A`` and ``B`` (pixels).

    Attributes
    ----------
    symmetric : float
        ``0.5 * (a_to_b + b_to_a)``: the mean symmetric chamfer distance.
    a_to_b : float
        Mean distance from a point of ``A`` to the nearest point of ``B``.
    b_to_a : float
        Mean distance from a point of ``B`` to the nearest point of ``A``.
    p95 : float
        95th percentile of both directions' distances pooled.
    max : float
        Largest of them (the Hausdorff distance).
    """

    symmetric: float
    a_to_b: float
    b_to_a: float
    p95: float
    max: float


@dataclass(frozen=True)
class ErrorStats:
    """Summary of per-point errors (pixels).

    Attributes
    ----------
    mean, median, p95, max : float
    n : int
        Number of points.
    """

    mean: float
    median: float
    p95: float
    max: float
    n: int


def segment_points(segments: np.ndarray, spacing_px: float = SPACING_PX) -> np.ndarray:
    """Points along segments at most ``spacing_px`` apart, both ends of every segment included.

    Parameters
    ----------
    segments : (S, 2, 2) float
        End points ``(x, y)`` in pixels.
    spacing_px : float

    Returns
    -------
    (N, 2) float64
    """
    seg = np.asarray(segments, dtype=np.float64)
    if seg.size == 0:
        return np.zeros((0, 2))
    if seg.ndim != 3 or seg.shape[1:] != (2, 2):
        raise ValueError(f"segment_points: segments must have shape (S, 2, 2), got {seg.shape}")
    if not spacing_px > 0:
        raise ValueError(f"segment_points: spacing_px must be positive, got {spacing_px}")
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    n = np.maximum(1, np.ceil(length / spacing_px)).astype(np.int64) + 1
    sid = np.repeat(np.arange(len(seg)), n)
    u = (np.arange(n.sum()) - (np.cumsum(n) - n)[sid]) / (n[sid] - 1)
    return seg[sid, 0] + u[:, None] * (seg[sid, 1] - seg[sid, 0])


def chamfer(a: np.ndarray, b: np.ndarray) -> Chamfer:
    """Mean symmetric chamfer distance between two point sets (exact, with KD-trees).

    Parameters
    ----------
    a : (N, 2) float
    b : (M, 2) float
        Pixels; for curves, dense samples (:func:`segment_points`).

    Returns
    -------
    Chamfer
        All ``inf`` when exactly one set is empty, all 0 when both are.
    """
    from scipy.spatial import cKDTree

    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    if len(a) == 0 and len(b) == 0:
        return Chamfer(0.0, 0.0, 0.0, 0.0, 0.0)
    if len(a) == 0 or len(b) == 0:
        inf = float("inf")
        return Chamfer(inf, inf, inf, inf, inf)
    d_ab, _ = cKDTree(b).query(a)
    d_ba, _ = cKDTree(a).query(b)
    both = np.concatenate([d_ab, d_ba])
    ab, ba = float(d_ab.mean()), float(d_ba.mean())
    return Chamfer(0.5 * (ab + ba), ab, ba, float(np.percentile(both, 95)), float(both.max()))


def mask_chamfer(a: np.ndarray, b: np.ndarray) -> Chamfer:
    """Mean symmetric chamfer distance between two boolean masks, by Euclidean distance transforms.

    Distances are between pixel centres (so a 1-pixel-wide line shifted by 0.3 px may measure 0 or 1).

    Parameters
    ----------
    a, b : (H, W) bool

    Returns
    -------
    Chamfer
    """
    from scipy.ndimage import distance_transform_edt

    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"mask_chamfer: masks differ in shape, {a.shape} and {b.shape}")
    if not a.any() and not b.any():
        return Chamfer(0.0, 0.0, 0.0, 0.0, 0.0)
    if not a.any() or not b.any():
        inf = float("inf")
        return Chamfer(inf, inf, inf, inf, inf)
    d_ab = distance_transform_edt(~b)[a]
    d_ba = distance_transform_edt(~a)[b]
    both = np.concatenate([d_ab, d_ba])
    ab, ba = float(d_ab.mean()), float(d_ba.mean())
    return Chamfer(0.5 * (ab + ba), ab, ba, float(np.percentile(both, 95)), float(both.max()))


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks of one shape (1.0 when both are empty)."""
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"iou: masks differ in shape, {a.shape} and {b.shape}")
    union = int(np.count_nonzero(a | b))
    return 1.0 if union == 0 else int(np.count_nonzero(a & b)) / union


def pair_errors(found_xy: np.ndarray, true_xy: np.ndarray) -> ErrorStats:
    """Distances between found and true drawing positions of the same mesh points.

    Parameters
    ----------
    found_xy, true_xy : (N, 2) float
        Pixels, row ``i`` of both for the same mesh point.

    Returns
    -------
    ErrorStats
        NaN statistics for no points.
    """
    f = np.asarray(found_xy, dtype=np.float64).reshape(-1, 2)
    t = np.asarray(true_xy, dtype=np.float64).reshape(-1, 2)
    if f.shape != t.shape:
        raise ValueError(f"pair_errors: {len(f)} found positions for {len(t)} true ones")
    if len(f) == 0:
        nan = float("nan")
        return ErrorStats(nan, nan, nan, nan, 0)
    e = np.linalg.norm(f - t, axis=1)
    return ErrorStats(float(e.mean()), float(np.median(e)), float(np.percentile(e, 95)), float(e.max()), len(e))


def visible_line_segments(
    camera: Camera,
    vertices_world: np.ndarray,
    faces: np.ndarray,
    *,
    weld: np.ndarray | None = None,
) -> np.ndarray:
    """The visible lines the renderer draws on a posed mesh, as segments. ``-> (S, 2, 2)`` pixels.

    Silhouettes, creases and boundaries, as :func:`~drawover.view.render.render_buffers` draws them in
    lines-only style (short inner silhouette loops dropped, as in every rendered frame): its smooth line
    chains where the renderer draws those, else its face-pair segments.
    """
    from drawover.view.render import RenderStyle, render_buffers

    fr = render_buffers(camera, vertices_world, faces, np.ones(4), RenderStyle(lines_only=True), weld=weld)
    chains = getattr(fr, "chains", None)
    return chains.segments() if chains is not None else fr.lines.segments


def coverage_mask(camera: Camera, vertices_world: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Pixels whose centre a posed mesh covers. ``-> (H, W) bool``."""
    from drawover.view.raster import rasterize

    buf = rasterize(camera, np.asarray(vertices_world, dtype=np.float64), np.asarray(faces), barycentrics=False)
    return buf.face_id >= 0
