"""Anchor snapping for the editor: a click on the rendering snaps to a visible line point, a click on the
drawing snaps to the ink.

A thin adapter over the library: the line points are the visible chains the correspondence stage uses
(:func:`drawover.view.silhouettes.extract_chains`, as the pipeline extracts them), and
the ink is :func:`drawover.io.drawing.load_drawing`'s stroke mask and centre lines. What is added here is
only the nearest-point look-up and the step from a chain point (a barycentric point of a triangle) to
what a shot file stores (a vertex, or a point ``t`` along a triangle edge).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = ["InkMap", "MeshSnap", "load_ink", "snap_to_chains"]

VERTEX_SNAP_T = 0.02
"""A line point this close (as a fraction of its edge) to an end becomes a vertex anchor."""


@dataclass(frozen=True)
class MeshSnap:
    """A click snapped to a visible line point of the rendering.

    Attributes
    ----------
    anchor : dict
        ``{"vertex": i}`` or ``{"edge": [a, b], "t": t}``, as a shot file writes the mesh point.
    at : (2,) float
        Where that point is in the image, pixels.
    distance : float
        Pixels from the click to ``at``.
    """

    anchor: dict
    at: tuple[float, float]
    distance: float


def snap_to_chains(chains, xy: np.ndarray, radius_px: float = 30.0) -> MeshSnap | None:
    """The visible chain point nearest to ``xy``, within ``radius_px``.

    Parameters
    ----------
    chains : ChainSet or LineChains
        Anything with ``xy (P, 2)``, ``vertex (P, 3)`` and ``bary (P, 3)``.
    xy : (2,) float
        The click, pixels.
    radius_px : float

    Returns
    -------
    MeshSnap or None
        None when no line point is that close. A chain point lies on a triangle; the shot file stores a
        vertex or a point on an edge, so the point becomes the vertex it sits on or the edge it lies on (for
        a point inside a triangle, from a refined silhouette, the smallest weight is dropped: a fraction of a
        pixel on a fine mesh).
    """
    if chains is None or len(chains.xy) == 0:
        return None
    p = np.asarray(xy, dtype=np.float64).reshape(2)
    d = np.linalg.norm(np.asarray(chains.xy) - p, axis=1)
    i = int(np.argmin(d))
    if d[i] > radius_px:
        return None
    vert = np.asarray(chains.vertex[i], dtype=np.int64)
    bary = np.asarray(chains.bary[i], dtype=np.float64)
    at = (float(chains.xy[i][0]), float(chains.xy[i][1]))
    keep = np.argsort(-bary, kind="stable")[:2]  # the two largest weights
    a, b = int(vert[keep[0]]), int(vert[keep[1]])
    wa, wb = float(bary[keep[0]]), float(bary[keep[1]])
    t = wb / (wa + wb) if wa + wb > 0 else 0.0
    if t <= VERTEX_SNAP_T or a == b:
        return MeshSnap({"vertex": a}, at, float(d[i]))
    return MeshSnap({"edge": [a, b], "t": round(t, 4)}, at, float(d[i]))


class InkMap:
    """Nearest-ink look-ups on one drawing.

    Parameters
    ----------
    mask : (H, W) bool
        Stroke pixels (:attr:`drawover.io.drawing.Drawing.mask`).
    centre : (H, W) bool, optional
        The strokes' centre lines (:attr:`~drawover.io.drawing.Drawing.skeleton`): a snap goes to the centre
        line next to the nearest ink, else to the deepest ink pixel near it.
    """

    def __init__(self, mask: np.ndarray, centre: np.ndarray | None = None) -> None:
        self.ink = np.asarray(mask, dtype=bool)
        self.shape = self.ink.shape
        self.has_ink = bool(self.ink.any())
        self._centre = None
        if centre is not None and np.any(centre):
            _, self._centre = ndimage.distance_transform_edt(~np.asarray(centre, dtype=bool), return_indices=True)
        if self.has_ink:
            # for every pixel the nearest ink pixel, and inside strokes the distance to the paper
            _, self._nearest = ndimage.distance_transform_edt(~self.ink, return_indices=True)
            self._depth = ndimage.distance_transform_edt(self.ink)

    def _pixel(self, xy) -> tuple[int, int, float, float]:
        H, W = self.shape
        x, y = (float(v) for v in np.asarray(xy, dtype=np.float64).reshape(2))
        return int(np.clip(np.floor(y), 0, H - 1)), int(np.clip(np.floor(x), 0, W - 1)), x, y

    def snap(self, xy: np.ndarray, radius_px: float = 40.0) -> tuple[float, float] | None:
        """The middle of the ink stroke nearest to ``xy`` (a pixel centre); None when none is within ``radius_px``."""
        if not self.has_ink:
            return None
        row, col, x, y = self._pixel(xy)
        r, c = (int(v) for v in self._nearest[:, row, col])
        if np.hypot(c + 0.5 - x, r + 0.5 - y) > radius_px:
            return None
        if self._centre is not None:
            rc, cc = (int(v) for v in self._centre[:, r, c])  # the centre line nearest to that ink
            if self.ink[rc, cc] and np.hypot(cc - c, rc - r) <= 6:
                return float(cc + 0.5), float(rc + 0.5)
        H, W = self.shape
        r0, r1, c0, c1 = max(r - 3, 0), min(r + 4, H), max(c - 3, 0), min(c + 4, W)
        win = self._depth[r0:r1, c0:c1]
        dr, dc = np.unravel_index(int(np.argmax(win)), win.shape)
        return float(c0 + dc + 0.5), float(r0 + dr + 0.5)

    def on_ink(self, xy: np.ndarray) -> bool:
        """True when the pixel under ``xy`` is ink."""
        row, col, _, _ = self._pixel(xy)
        return bool(self.ink[row, col])


def load_ink(path, size: tuple[int, int]):
    """The ink of a drawing file: an :class:`InkMap`, and the library's ``Drawing`` (None when it has no ink).

    The drawing is read by :func:`drawover.io.drawing.load_drawing` (the paper is estimated, so scans and
    coloured paper work) exactly as the pipeline reads it.
    """
    from drawover.io.drawing import load_drawing

    d = load_drawing(path, size, allow_empty=True)
    return InkMap(d.mask, centre=d.skeleton), (d if d.mask.any() else None)
