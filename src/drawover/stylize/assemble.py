"""Stage 6, assembly (paper §3.7): each example's morph target weighted by its ease curve."""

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


def stylized_bind_positions(positions: np.ndarray, offsets: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Bind positions with every example's offsets applied: ``v_hat + sum_k alpha_k d_k``.

    ``(V, 3), (K, V, 3), (T, K) -> (T, V, 3)``.
    """
    return positions[None] + np.einsum("tk,kvc->tvc", alpha, offsets)
