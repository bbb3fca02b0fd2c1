"""A clip: local joint transforms sampled at a fixed frame rate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drawover.rig.skeleton import Skeleton


@dataclass(frozen=True, eq=False)
class Clip:
    """Dense per-frame local transforms of every skeleton node.

    Attributes
    ----------
    name : str
    fps : float
        Frames per second; frame ``k`` is at time ``start_time + k / fps`` on the source clip.
    start_time : float
        Time of frame 0 in the source clip's timeline (seconds).
    rotation : (T, J, 4) float64
        Local rotations ``quat_xyzw``.
    translation : (T, J, 3) float64
        Local translations.
    scale : (T, J, 3) float64
        Local scales.
    morph_weights : (T, M) float64
        Weights of the character's morph targets.
    """

    name: str
    fps: float
    start_time: float
    rotation: np.ndarray
    translation: np.ndarray
    scale: np.ndarray
    morph_weights: np.ndarray

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return int(self.rotation.shape[0])

    @property
    def times(self) -> np.ndarray:
        """Time of each frame on the source timeline, seconds. ``(T,)``."""
        return self.start_time + np.arange(self.n_frames) / self.fps

    @property
    def duration(self) -> float:
        """Time from the first to the last frame, seconds."""
        return (self.n_frames - 1) / self.fps

    def frames(self, index: np.ndarray | slice | int) -> Clip:
        """The sub-clip of the given frames (a slice, an index array or one index)."""
        idx = np.atleast_1d(np.arange(self.n_frames)[index])
        start = self.start_time + (idx[0] / self.fps if len(idx) else 0.0)
        return Clip(
            self.name,
            self.fps,
            start,
            self.rotation[idx],
            self.translation[idx],
            self.scale[idx],
            self.morph_weights[idx],
        )


def rest_clip(skeleton: Skeleton, n_morph: int = 0, fps: float = 24.0) -> Clip:
    """A one-frame clip holding the skeleton's rest pose and zero morph weights."""
    return Clip(
        name="rest",
        fps=fps,
        start_time=0.0,
        rotation=skeleton.rest_rotation[None].copy(),
        translation=skeleton.rest_translation[None].copy(),
        scale=skeleton.rest_scale[None].copy(),
        morph_weights=np.zeros((1, n_morph)),
    )
