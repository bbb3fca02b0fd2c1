"""Stage 6, assembly (paper §3.7): each example's morph target weighted by its ease curve.

The stylized mesh is linear blend skinning of ``v_hat + sum_k alpha_k(t) d_k``;
:func:`drawover.rig.skinning.skin_positions` skins it frame by frame without storing that sum.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from drawover.stylize.ease import ease_weight


def example_weights(n_frames: int, examples: Sequence[tuple[float, float, float]]) -> np.ndarray:
    """Weights ``alpha_k(t)`` of every example at every frame.

    Parameters
    ----------
    n_frames : int
        Frames 0..T-1 of the clip.
    examples : sequence of (te, before, after)
        Example frame and its range lengths, in frames.

    Returns
    -------
    (T, K) float64
        1 at each ``te``, 0 at and beyond its range ends, C1 in between.
    """
    t = np.arange(n_frames, dtype=np.float64)
    if not examples:
        return np.zeros((n_frames, 0))
    return np.stack([ease_weight(t, te, b, a) for te, b, a in examples], axis=1)
