"""Keyframes of an exported clip: a dense clip as glTF channels, and the source keys an unedited channel keeps.

:func:`clip_to_animation` writes a key at every frame; :func:`kept_keys` says when a channel of the edited
clip is still the source clip's (the edit did not touch that joint) and which of the source's keys then
play it: the stylized clip need not carry a per-frame copy of motion the file already holds.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from drawover.rig.animation import Animation, Channel, evaluate_channel
from drawover.rig.clip import Clip
from drawover.rig.skeleton import Skeleton

__all__ = ["KEEP_TOL", "clip_to_animation", "kept_keys"]

_TRS_PATHS = ("translation", "rotation", "scale")
KEEP_TOL = 1e-6
"""A channel within this (x max(1, largest |value|)) of the source's at every frame keeps the source's keys."""


def clip_to_animation(
    clip: Clip,
    skeleton: Skeleton,
    nodes: Iterable[int] | None = None,
    *,
    force: Iterable[tuple[int, str]] = (),
    morph_node: np.ndarray | None = None,
    name: str | None = None,
    tol: float = 1e-9,
) -> Animation:
    """Keyframes at every frame of a dense clip: LINEAR channels with key ``k`` at ``k / fps``.

    The keyframed clip starts at t = 0 even when ``clip.start_time`` is later (glTF players start a clip
    at its first key; a leading hold would only delay it).

    Parameters
    ----------
    clip : Clip
        Dense local transforms ``(T, J, ...)`` and morph weights ``(T, M)``.
    skeleton : Skeleton
        The skeleton the clip poses (``J`` nodes); its rest pose decides which channels are needed.
    nodes : iterable of int, optional
        Skeleton nodes that may get channels (default: all).
    force : iterable of (int, str), optional
        ``(node, path)`` pairs written even when the clip keeps them at rest (e.g. every property another
        clip of the file animates, so switching clips in a player resets it).
    morph_node : (M,) int, optional
        Skeleton node owning each morph target; one ``weights`` channel per distinct node, listing its
        targets in order. Default: no ``weights`` channels.
    name : str, optional
        Animation name; default ``clip.name``.
    tol : float
        A translation / rotation / scale channel of a node in ``nodes`` is written when some frame differs
        from the rest value by more than ``tol`` (absolute, per component; rotations up to sign).

    Returns
    -------
    Animation
        Channels addressed by skeleton node index; ``rotation`` keys are unit and sign-continuous so
        that slerp between consecutive frames takes the short way, as the clip meant.
    """
    T, J = clip.n_frames, skeleton.n_nodes
    if clip.rotation.shape[:2] != (T, J):
        raise ValueError(f"clip_to_animation: the clip has {clip.rotation.shape[1]} nodes, the skeleton {J}")
    times = np.arange(T, dtype=np.float64) / clip.fps
    allowed = np.zeros(J, dtype=bool)
    allowed[np.arange(J) if nodes is None else np.fromiter(nodes, dtype=np.int64)] = True
    q = clip.rotation / np.linalg.norm(clip.rotation, axis=-1, keepdims=True)
    if T > 1:  # flip signs so consecutive keys lie in one hemisphere (same rotations)
        flip = np.sum(q[1:] * q[:-1], axis=-1) < 0
        sign = np.concatenate([np.ones((1, J)), np.cumprod(np.where(flip, -1.0, 1.0), axis=0)])
        q = q * sign[..., None]
    rest_q = skeleton.rest_rotation / np.linalg.norm(skeleton.rest_rotation, axis=-1, keepdims=True)
    d_rot = np.minimum(np.abs(q - rest_q[None]).max(axis=(0, 2)), np.abs(q + rest_q[None]).max(axis=(0, 2)))
    changed = {
        "translation": np.abs(clip.translation - skeleton.rest_translation[None]).max(axis=(0, 2), initial=0) > tol,
        "rotation": d_rot > tol if T else np.zeros(J, dtype=bool),
        "scale": np.abs(clip.scale - skeleton.rest_scale[None]).max(axis=(0, 2), initial=0) > tol,
    }
    for path in _TRS_PATHS:
        changed[path] &= allowed
    for node, path in force:
        changed[path][int(node)] = True
    values = {"translation": clip.translation, "rotation": q, "scale": clip.scale}
    channels = []
    for j in range(J):  # a loop over nodes; each channel holds every frame
        for path in _TRS_PATHS:
            if changed[path][j]:
                channels.append(Channel(j, path, "LINEAR", times, np.array(values[path][:, j], dtype=np.float64)))
    if morph_node is not None and clip.morph_weights.shape[1]:
        morph_node = np.asarray(morph_node, dtype=np.int64)
        if morph_node.shape != (clip.morph_weights.shape[1],):
            raise ValueError(
                f"clip_to_animation: morph_node has shape {morph_node.shape}, "
                f"the clip has {clip.morph_weights.shape[1]} morph targets"
            )
        for node in np.unique(morph_node):  # a loop over mesh nodes
            targets = np.flatnonzero(morph_node == node)
            channels.append(Channel(int(node), "weights", "LINEAR", times, clip.morph_weights[:, targets], targets))
    return Animation(name=clip.name if name is None else name, channels=tuple(channels))


def kept_keys(source: Channel, clip: Clip, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """The keys of ``source`` that play the edited channel ``values`` over ``clip``'s frames, or None.

    Parameters
    ----------
    source : Channel
        A translation / rotation / scale channel of the clip ``clip`` was sampled from (source timeline).
    clip : Clip
        The edited clip; its frame ``k`` is at ``clip.start_time + k / fps`` on the source timeline and
        at ``k / fps`` in the export.
    values : (T, C) float
        The edited channel at every frame (rotations up to sign).

    Returns
    -------
    (times, values, shared) or None
        None when ``values`` differ from ``source`` at some frame by more than ``KEEP_TOL``, or when the
        clip has one frame: the channel is then written at every frame. Otherwise the key times (from
        t = 0 of the export) and values: ``shared`` is True when those are all of the source's keys
        (the values unchanged, the times shifted by the clip's start), so its output can be referenced;
        False when only the keys inside the clip's span are kept, with the values at both ends added as
        keys (never for CUBICSPLINE, whose cut tangents would need rescaling).
    """
    if clip.n_frames < 2:
        return None
    t = clip.times
    got = evaluate_channel(source, t)
    diff = np.abs(got - values).max(axis=1)
    if source.path == "rotation":  # q and -q are one rotation
        diff = np.minimum(diff, np.abs(got + values).max(axis=1))
    if not np.all(diff <= KEEP_TOL * max(1.0, float(np.abs(values).max()))):
        return None
    times, t0, t1 = source.times, float(t[0]), float(t[-1])
    eps = 1e-3 / clip.fps  # a thousandth of a frame: key times are float32
    if times[0] >= t0 - eps and times[-1] <= t1 + eps:
        shifted = times if abs(t0) <= eps else np.maximum(times - t0, 0.0)
        return shifted, source.values, True
    if source.interpolation == "CUBICSPLINE":
        return None
    inner = (times > t0 + eps) & (times < t1 - eps)
    ends = evaluate_channel(source, np.array([t0, t1]))
    key_v = np.concatenate([ends[:1], source.values[inner], ends[1:]])
    if source.path == "rotation" and source.interpolation == "LINEAR":  # end keys the short way to their neighbours
        key_v[0] *= np.sign(np.dot(key_v[0], key_v[1])) or 1.0
        key_v[-1] *= np.sign(np.dot(key_v[-1], key_v[-2])) or 1.0
    return np.concatenate([[0.0], times[inner] - t0, [t1 - t0]]), key_v, False
