"""Picking well-spread points."""

from __future__ import annotations

import numpy as np


def farthest_point_order(xy: np.ndarray, n: int, first: int = 0, scale: np.ndarray | None = None) -> list[int]:
    """Indices of ``n`` points chosen greedily, each the farthest from those already chosen.

    Parameters
    ----------
    xy : (N, D) float
        Points (e.g. pixels).
    n : int
        How many to pick (at most N).
    first : int
        The first pick.
    scale : (N,) float, optional
        Multiplies each point's distance, so points with a larger scale count as farther away.

    Returns
    -------
    list of int
        Picks in order; the first ``m`` of them are the picks for ``n = m`` (nested sets).
    """
    p = np.asarray(xy, dtype=np.float64)
    if len(p) == 0 or n <= 0:
        return []
    s = np.ones(len(p)) if scale is None else np.asarray(scale, dtype=np.float64)
    chosen = [int(first)]
    d = np.linalg.norm(p - p[first], axis=1) * s
    while len(chosen) < min(n, len(p)):
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(p - p[k], axis=1) * s)
    return chosen
