"""Keyframed animation channels (as glTF stores them) and their sampling into a :class:`Clip`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drawover.geometry.transforms import quat_normalize, quat_slerp
from drawover.rig.clip import Clip
from drawover.rig.skeleton import Skeleton

PATHS = ("translation", "rotation", "scale", "weights")
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")


@dataclass(frozen=True, eq=False)
class Channel:
    """One animated property of one node.

    Attributes
    ----------
    node : int
        Skeleton node index (for ``weights``: the node whose mesh owns the morph targets).
    path : str
        ``translation``, ``rotation`` (``quat_xyzw``), ``scale`` or ``weights``.
    interpolation : str
        ``LINEAR`` (rotations slerped), ``STEP`` or ``CUBICSPLINE``.
    times : (K,) float64
        Key times in seconds, increasing.
    values : (K, C) or (K, 3, C) float64
        Key values; for ``CUBICSPLINE`` each key holds (in-tangent, value, out-tangent).
    targets : (C,) int64 or None
        For ``weights``: the global morph-target index of each of the C components.
    """

    node: int
    path: str
    interpolation: str
    times: np.ndarray
    values: np.ndarray
    targets: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Animation:
    """A named set of channels: one clip of the source file, before sampling."""

    name: str
    channels: tuple[Channel, ...]

    @property
    def start(self) -> float:
        """Earliest key time (seconds); glTF clips may start after 0."""
        return min((float(c.times[0]) for c in self.channels), default=0.0)

    @property
    def end(self) -> float:
        """Latest key time (seconds)."""
        return max((float(c.times[-1]) for c in self.channels), default=0.0)

    @property
    def duration(self) -> float:
        """``end - start`` in seconds."""
        return self.end - self.start


def evaluate_channel(channel: Channel, t: np.ndarray) -> np.ndarray:
    """Values of a channel at times ``t`` (seconds). ``(T,) -> (T, C)``; clamped outside the keys."""
    t = np.asarray(t, dtype=np.float64)
    times = channel.times
    vals = channel.values
    cubic = channel.interpolation == "CUBICSPLINE"
    points = vals[:, 1] if cubic else vals
    k_count = len(times)
    if k_count == 1:
        out = np.repeat(points[:1], len(t), axis=0)
    elif channel.interpolation == "STEP":
        k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, k_count - 1)
        out = points[k]
    else:
        k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, k_count - 2)
        dt = times[k + 1] - times[k]
        u = np.clip((t - times[k]) / np.where(dt > 0, dt, 1.0), 0.0, 1.0)
        if cubic:
            u2, u3 = u * u, u * u * u
            h00 = 2 * u3 - 3 * u2 + 1
            h10 = u3 - 2 * u2 + u
            h01 = -2 * u3 + 3 * u2
            h11 = u3 - u2
            out = (
                h00[:, None] * points[k]
                + (h10 * dt)[:, None] * vals[k, 2]
                + h01[:, None] * points[k + 1]
                + (h11 * dt)[:, None] * vals[k + 1, 0]
            )
        elif channel.path == "rotation":
            out = quat_slerp(points[k], points[k + 1], u)
        else:
            out = points[k] + u[:, None] * (points[k + 1] - points[k])
    if channel.path == "rotation":
        out = quat_normalize(out)
    return out


def frame_times(animation: Animation, fps: float) -> np.ndarray:
    """Sample times ``start + k / fps`` covering the animation. ``(T,) float64`` seconds."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    # a thousandth of a frame of slack: glTF key times are float32, so 124/30 s reads back as 123.99999 frames
    n = int(np.floor(animation.duration * fps + 1e-3)) + 1
    return animation.start + np.arange(n) / fps


def sample_animation(
    animation: Animation,
    skeleton: Skeleton,
    fps: float,
    morph_default: np.ndarray | None = None,
    times: np.ndarray | None = None,
) -> Clip:
    """Sample an animation at a fixed frame rate into a dense :class:`Clip`.

    Nodes the animation does not drive keep their rest transform; morph weights not driven keep
    their default.

    Parameters
    ----------
    animation : Animation
    skeleton : Skeleton
    fps : float
        Frames per second of the result.
    morph_default : (M,) float, optional
        Default morph weights of the character's targets.
    times : (T,) float, optional
        Explicit sample times (seconds); default :func:`frame_times`.
    """
    t = frame_times(animation, fps) if times is None else np.asarray(times, dtype=np.float64)
    n_t, n_j = len(t), skeleton.n_nodes
    rot = np.broadcast_to(skeleton.rest_rotation, (n_t, n_j, 4)).copy()
    tra = np.broadcast_to(skeleton.rest_translation, (n_t, n_j, 3)).copy()
    sca = np.broadcast_to(skeleton.rest_scale, (n_t, n_j, 3)).copy()
    md = np.zeros(0) if morph_default is None else np.asarray(morph_default, dtype=np.float64)
    mw = np.broadcast_to(md, (n_t, len(md))).copy()
    for ch in animation.channels:  # loop over channels; each is vectorised over frames
        v = evaluate_channel(ch, t)
        if ch.path == "rotation":
            rot[:, ch.node] = v
        elif ch.path == "translation":
            tra[:, ch.node] = v
        elif ch.path == "scale":
            sca[:, ch.node] = v
        elif ch.targets is not None:
            mw[:, ch.targets] = v[:, : len(ch.targets)]
    return Clip(
        name=animation.name,
        fps=float(fps),
        start_time=float(t[0]) if n_t else 0.0,
        rotation=rot,
        translation=tra,
        scale=sca,
        morph_weights=mw,
    )
