"""Bridges: traced drawing-side curves that leave the ink where the drawing's own gaps do not explain it.

Between two anchors the drawing-side curve is a minimal-cost path over the ink
(:func:`drawover.stylize.correspond.correspond`). Where the strokes are broken (an animator's gaps) the
path must step off the ink to cross a gap; where the ink around a part is broken enough, the cheapest path
may instead cut across the part's inside — across a foot, across the neck — and pair the line with ink of
its other side. Averaged over a long curve, such a *bridge* passes the tracer's other checks (coverage,
mean distance from the ink, length, shape). Here:

- :func:`stroke_gaps` measures the drawing's gaps from its ink alone: the skeleton's end points
  (:func:`skeleton_ends`), each with the direction its stroke leaves in, paired with the nearest end point
  that faces it; a gap's length is the distance between the two ink ends.
- :func:`gap_bound_px` turns those into the longest stretch off the ink that the gaps justify.
- :func:`off_ink_stretches` measures a traced path's stretches off the ink: their lengths, and how far each
  leaves the course of the mesh curve mapped onto the anchors (a gap keeps to it, a cut across a part does not).
- :func:`bridge_stretches` says which stretches are bridges.

All positions are image pixels (x right, y down, pixel centres at +0.5).
"""

from __future__ import annotations

import numpy as np

from drawover.io.drawing import Drawing

__all__ = ["bridge_stretches", "gap_bound_px", "off_ink_stretches", "skeleton_ends", "stroke_gaps"]


def skeleton_ends(skeleton: np.ndarray, radius_px: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """End points of a one-pixel-wide skeleton and the direction their stroke leaves in.

    Parameters
    ----------
    skeleton : (H, W) bool
        A thinned ink mask (:attr:`~drawover.io.drawing.Drawing.skeleton`).
    radius_px : int
        Half-size of the square window whose skeleton pixels give the stroke's direction at an end.

    Returns
    -------
    xy : (E, 2) float64
        Pixel centres of the end pixels (those with exactly one 8-neighbour on the skeleton).
    outward : (E, 2) float64
        Unit vectors pointing out of the stroke, away from the mean of the skeleton pixels near the end
        (zero where that mean is the end itself).
    """
    from scipy import ndimage

    sk = np.asarray(skeleton, dtype=bool)
    nb = ndimage.convolve(sk.astype(np.int16), np.ones((3, 3), np.int16), mode="constant") - sk
    rr, cc = np.nonzero(sk & (nb == 1))
    R = int(radius_px)
    dy, dx = np.mgrid[-R : R + 1, -R : R + 1]
    dy, dx = dy.ravel(), dx.ravel()
    pad = np.pad(sk, R)
    win = pad[rr[:, None] + R + dy[None], cc[:, None] + R + dx[None]].astype(np.float64)  # (E, (2R+1)^2)
    n = np.maximum(win.sum(axis=1), 1.0)
    m = np.stack([win @ dx, win @ dy], axis=1) / n[:, None]
    norm = np.linalg.norm(m, axis=1, keepdims=True)
    outward = np.where(norm > 1e-9, -m / np.maximum(norm, 1e-12), 0.0)
    return np.stack([cc + 0.5, rr + 0.5], axis=1).astype(np.float64), outward


def stroke_gaps(drawing: Drawing, max_px: float = 40.0, cos_min: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The gaps in a drawing's strokes: pairs of stroke ends that face each other across the paper.

    Two skeleton end points ``a`` and ``b`` bound a gap when the line from ``a`` to ``b`` leaves ``a`` along
    its stroke's outward direction and arrives at ``b`` against ``b``'s (cosines at least ``cos_min``), the
    ink's ends (each skeleton end moved outward by the stroke's half width there, the ink mask's distance
    transform) are at most ``max_px`` apart, and each is the other's nearest such end.

    Returns
    -------
    ends : (G, 2, 2) float64
        The two ink ends of each gap, pixels.
    length : (G,) float64
        The distance between them: the stretch a path along the stroke spends off the ink there, pixels.
    """
    from scipy import ndimage
    from scipy.spatial import cKDTree

    xy, out = skeleton_ends(drawing.skeleton)
    E = len(xy)
    if E < 2:
        return np.zeros((0, 2, 2)), np.zeros(0)
    half = ndimage.distance_transform_edt(np.asarray(drawing.mask, dtype=bool))
    r = half[(xy[:, 1] - 0.5).astype(np.int64), (xy[:, 0] - 0.5).astype(np.int64)]
    tip = xy + out * r[:, None]
    k = min(8, E)
    d, j = cKDTree(tip).query(tip, k=k, distance_upper_bound=max_px)
    d, j = d.reshape(E, k), j.reshape(E, k)
    ok = np.isfinite(d) & (d > 0)
    jj = np.where(ok, j, 0)
    v = (xy[jj] - xy[:, None]) / np.maximum(np.linalg.norm(xy[jj] - xy[:, None], axis=2), 1e-9)[..., None]
    ok &= (np.einsum("ekc,ec->ek", v, out) >= cos_min) & (np.einsum("ekc,ekc->ek", -v, out[jj]) >= cos_min)
    has = ok.any(axis=1)
    best = np.where(has, jj[np.arange(E), np.argmax(ok, axis=1)], -1)  # candidates come sorted by distance
    a = np.flatnonzero(has)
    a = a[(best[best[a]] == a) & (a < best[a])]
    ends = np.stack([tip[a], tip[best[a]]], axis=1)
    return ends, np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)


def gap_bound_px(gaps: np.ndarray, quantile: float = 0.9, factor: float = 1.25,
                    limits_px: tuple[float, float] = (6.0, 30.0)) -> float:  # fmt: skip
    """The longest stretch off the ink a traced curve may have: ``factor`` times the ``quantile`` of the
    drawing's gap lengths (:func:`gap_lengths`, pixels), within ``limits_px`` (the lower limit where the
    drawing has no gaps: ink that is merely thin or anti-aliased away for a few pixels)."""
    g = np.asarray(gaps, dtype=np.float64)
    if g.size == 0:
        return float(limits_px[0])
    return float(np.clip(factor * np.quantile(g, quantile), *limits_px))


def off_ink_stretches(xy: np.ndarray, off: np.ndarray, guide_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The stretches of a traced path off the ink: their lengths and how far they leave the line's course.

    Parameters
    ----------
    xy : (N, 2) float
        Samples along the path, in order (a pixel path: steps of 1 or sqrt(2) px).
    off : (N,) bool
        Whether each sample is off the ink.
    guide_px : (N,) float
        Each sample's distance from the guide: the mesh curve mapped onto the curve's two anchors, pixels.

    Returns
    -------
    length : (S,) float64
        Arc length of each stretch, from the last sample on the ink before it to the first one after it (or
        the path's end), pixels.
    excess : (S,) float64
        How much farther from the guide the stretch goes than its two ends are, pixels: about 0 where the path
        crosses a gap along the line, about half the part's width where it cuts across the part's interior.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    off = np.asarray(off, dtype=bool).ravel()
    g = np.asarray(guide_px, dtype=np.float64).ravel()
    if len(xy) < 2 or not off.any():
        return np.zeros(0), np.zeros(0)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    in_run = off[:-1] | off[1:]  # steps touching an off-ink sample; consecutive ones form one stretch
    start = in_run & ~np.r_[False, in_run[:-1]]
    run = (np.cumsum(start) - 1)[in_run]
    steps = np.flatnonzero(in_run)
    length = np.bincount(run, step[in_run])
    far = np.full(run[-1] + 1, -np.inf)
    np.maximum.at(far, run, np.maximum(g[steps], g[steps + 1]))
    first = np.full(run[-1] + 1, len(xy))
    np.minimum.at(first, run, steps)
    last = np.zeros(run[-1] + 1, np.int64)
    np.maximum.at(last, run, steps + 1)
    ends = np.maximum(g[first], g[last])
    return length, np.maximum(far - ends, 0.0)


def bridge_stretches(length: np.ndarray, excess: np.ndarray, bound_px: float, short_px: float = 6.0,
            excess_px: float = 3.0, excess_fraction: float = 0.3) -> np.ndarray:  # fmt: skip
    """Which off-ink stretches (:func:`off_ink_stretches`) are bridges. ``(S,), (S,) -> (S,) bool``.

    A stretch longer than ``bound_px`` (the drawing's gaps, :func:`gap_bound_px`) is one; so is one longer than
    ``short_px`` that leaves the line's course by more than ``max(excess_px, excess_fraction * length)``: a short
    cut across a part, where a gap would keep to the line.
    """
    length, excess = np.asarray(length, np.float64), np.asarray(excess, np.float64)
    across = (length > short_px) & (excess > np.maximum(excess_px, excess_fraction * length))
    return (length > bound_px) | across
