"""The ease curve shared by the motion edit (stage 1) and the assembly weights (stage 6).

Around an example frame ``te`` with ``before`` frames of lead-in and ``after`` frames of follow-out,
the weight is ``h(s) = 3 s^2 - 2 s^3`` where ``s`` is the normalised distance from the nearer range end:
1 at ``te``, 0 at ``te - before`` and ``te + after`` and beyond, with zero slope at all three.
A zero-length side means a step: full weight at ``te`` and none on that side.
"""

from __future__ import annotations

import numpy as np


def hermite(s: np.ndarray) -> np.ndarray:
    """``h(s) = 3 s^2 - 2 s^3`` on [0, 1] (clamped outside). Any shape."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def ease_weight(t: np.ndarray, te: float, before: float, after: float) -> np.ndarray:
    """Weight of an example at frames ``t`` (frames may be fractional). ``(T,) -> (T,)`` float64 in [0, 1]."""
    t = np.asarray(t, dtype=np.float64)
    s = np.zeros_like(t)
    left = t <= te
    if before > 0:
        s = np.where(left, (t - (te - before)) / before, s)
    else:
        s = np.where(left, (t == te).astype(np.float64), s)
    if after > 0:
        s = np.where(~left, ((te + after) - t) / after, s)
    return hermite(s)


def ease_slope(t: np.ndarray, te: float, before: float, after: float) -> np.ndarray:
    """d(weight)/dt in 1/frames, for tests and for anyone fitting timing. ``(T,) -> (T,)``."""
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros_like(t)
    if before > 0:
        s = (t - (te - before)) / before
        m = (s > 0) & (s < 1) & (t <= te)
        out = np.where(m, 6 * s * (1 - s) / before, out)
    if after > 0:
        s = ((te + after) - t) / after
        m = (s > 0) & (s < 1) & (t > te)
        out = np.where(m, -6 * s * (1 - s) / after, out)
    return out
