"""The editor's caches plugged into the one per-example solver, and the quick stand-in for its stage 2.

:class:`CorrespondenceCache` is the ``correspond`` callable :func:`drawover.stylize.example.solve_example` takes,
:class:`FitCache` the pipeline's pose-fit callable, each keeping its results in the session's one
:class:`~drawover.editor.cache.Cache` under keys that say what a result depends on (see
:mod:`~drawover.editor.preview`). :func:`carry_over` is the quick stand-in for stage 2 while an anchor is dragged:
the curves found before, less those next to a changed anchor.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from contextlib import nullcontext
from typing import Any

import numpy as np

from drawover.shot import Anchor, Shot
from drawover.stylize.correspond import Correspondences, anchor_mesh_points
from drawover.stylize.example import Correspond, ExampleContext, PosedFrame, find_correspondences
from drawover.stylize.example_pose import FitStart, PoseFitter, fit_example_pose

from .cache import Cache

__all__ = ["CorrespondenceCache", "FitCache", "carry_over", "vertex_key"]


def vertex_key(vertices: np.ndarray) -> str:
    """A short digest of a posed mesh's vertices (cache keys of what was found on it)."""
    return hashlib.blake2b(np.ascontiguousarray(vertices, dtype=np.float64).tobytes(), digest_size=12).hexdigest()


class CorrespondenceCache:
    """Stage 2 results of the editor's examples, keyed by what they depend on.

    ``describe(k)`` gives, for example ``k`` of the shot being solved, ``(frame, anchors_key, drawing_id, entry)``:
    a key of its anchors (and pose kind and pairs), of its drawing's content, and its anchors as the shot file
    has them (for :func:`carry_over`).
    """

    def __init__(self, cache: Cache) -> None:
        self.cache = cache  # kinds "found" and "found_last" (the last full result on a mesh and drawing)

    def hook(self, describe: Callable[[int], tuple], quick: bool = False, lock=None) -> Correspond:
        """A ``correspond`` callable for :func:`~drawover.stylize.example.solve_example`.

        With ``quick``, where the full result is not ready but one for earlier anchors on the same mesh and drawing
        is, the earlier one with the curves next to changed anchors left out (:func:`carry_over`) comes back at
        once. ``lock``: held while the cache is read and written (not while tracing).
        """

        def correspond(context: ExampleContext, shot: Shot, k: int, frame: PosedFrame, drawing) -> Correspondences:
            fkey, akey, did, entry = describe(k)
            mesh = vertex_key(frame.vertices)
            key = (fkey, akey, did, mesh)
            with lock or nullcontext():
                if ("found", key) in self.cache:
                    return self.cache.get("found", key)
                last = self.cache.get("found_last", (fkey, mesh, did))
            ex = shot.examples[k]
            if quick and last is not None and isinstance(entry, list) and isinstance(last[0], list):
                anchors = list(ex.anchors) if ex.anchors != "auto" else []
                return carry_over(last[1], last[0], anchors, entry)
            found = find_correspondences(context, shot, k, frame, drawing)
            with lock or nullcontext():
                self.cache.put("found", key, found)
                self.cache.put("found_last", (fkey, mesh, did), (entry, found))
            return found

        return correspond


class FitCache:
    """Pose fits of ``pose: "auto"`` examples, keyed by what they depend on (see the module notes)."""

    def __init__(self, cache: Cache) -> None:
        self.cache = cache  # kind "fit"

    def hook(self, key_of: Callable[[int], Any], shot: Shot, character, camera,
             drawing_of: Callable[[int], Any]) -> PoseFitter:  # fmt: skip
        """A ``fitter`` for :func:`~drawover.stylize.example_pose.edited_clip`: ``key_of(k)`` keys example ``k``'s
        fit, ``drawing_of(k)`` gives its drawing (a ``Drawing``, or None when it has no ink)."""

        def fitter(k: int, start: FitStart):
            return self.cache.get("fit", key_of(k), lambda: fit_example_pose(shot, k, character, camera, start,
                                                                             drawing_of(k)))  # fmt: skip

        return fitter


def carry_over(previous: Correspondences, old_anchors: list[dict], anchors: list[Anchor],
               new_anchors: list[dict]) -> Correspondences:  # fmt: skip
    """A quick stand-in for stage 2 after an anchor changed: earlier traced curves that still hold, kept.

    Correspondences are the anchors followed by the pairs traced along each curve between two consecutive
    anchors. When one anchor is dragged, added or deleted, the curves between anchors that did not change
    are still right; only those touching the changed anchor must be traced again (which takes the time).
    This keeps the former, drops the latter and uses every anchor as placed (the editor already snapped
    them to the lines and the ink), so the preview follows a drag at once; the full result replaces it when it
    is ready.

    Parameters
    ----------
    previous : Correspondences
        The full result for ``old_anchors`` (same pose, same drawing).
    old_anchors, new_anchors : list of dict
        The anchor entries (as in the shot file) before and now.
    anchors : list of Anchor
        ``new_anchors`` parsed.
    """
    same = {}
    for i, a in enumerate(old_anchors):
        for j, b in enumerate(new_anchors):
            if a == b and j not in same.values():
                same[i] = j
                break
    vertex, bary = anchor_mesh_points(anchors)
    n = len(anchors)
    keep = np.zeros(len(previous.xy), dtype=bool)
    for c in previous.curves:
        if c.used and c.anchors[0] in same and c.anchors[1] in same:
            keep |= previous.curve == c.id
    xy = np.array([a.xy for a in anchors], dtype=np.float64).reshape(-1, 2)
    return Correspondences(
        np.concatenate([vertex, previous.vertex[keep]]),
        np.concatenate([bary, previous.bary[keep]]),
        np.concatenate([xy, previous.xy[keep]]),
        np.concatenate([np.full((n, 2), np.nan), previous.mesh_xy[keep]]),
        np.concatenate([np.full(n, -1, np.int64), previous.curve[keep]]),
        np.concatenate([np.arange(n, dtype=np.int64), np.full(int(keep.sum()), -1, np.int64)]),
    )
