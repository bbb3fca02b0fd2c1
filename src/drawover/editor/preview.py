"""The editor's live preview: one example's stylized frame at its own frame ``te``, fast.

It runs the stage functions :func:`drawover.stylize.pipeline.stylize` runs for one example — stage 2
(:func:`drawover.stylize.correspond.correspond`: anchors snapped to the visible line chains and the ink,
curves traced between them), then the same per-example warp (:func:`drawover.stylize.example_warp.guarded_warp`:
the zero-disparity support points, the multi-layer warp, the image-plane interpretation and the per-part
guard) — but keeps what an anchor drag does not change: the posed mesh at ``te``, its raster
buffers, lines and chains (:class:`ExampleFrame`), and the drawing's ink.

Other examples are not solved against this one (the pipeline does that when their ranges overlap, on
export); for examples whose ranges do not cover each other's frames the preview is what the export
shows at ``te``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drawover.io.shot import Anchor, Example
from drawover.rig.character import Character
from drawover.stylize.correspond import (
    Correspondences,
    anchor_mesh_points,
    correspond,
    correspond_auto,
    interpolate_mesh_points,
)
from drawover.stylize.example_warp import guarded_warp
from drawover.stylize.pipeline import StylizeOptions
from drawover.view.camera import Camera
from drawover.view.lines import LineSet, LineTopology
from drawover.view.raster import RasterBuffers

__all__ = ["ExampleFrame", "carry_over", "example_correspondences", "preview_offsets"]


@dataclass(frozen=True, eq=False)
class ExampleFrame:
    """What the preview of one example reuses while only its anchors change.

    Attributes
    ----------
    vertices : (V, 3) float64
        The posed (edited) mesh at ``te``, world space.
    buffers : RasterBuffers
        Its raster buffers at the camera's size (depth, face ids).
    lines : LineSet
        Its visible face-pair line segments (what the support points are sampled from).
    chains : ChainSet or LineChains
        Its visible line chains, as the pipeline's correspondence stage sees them: anchors snap to these.
    """

    vertices: np.ndarray
    buffers: RasterBuffers
    lines: LineSet
    chains: object


def example_correspondences(
    camera: Camera,
    frame: ExampleFrame,
    anchors: list[Anchor],
    drawing,
    topology: LineTopology,
    weld: np.ndarray,
    options: StylizeOptions = StylizeOptions(),  # noqa: B008 - frozen
    where: str = "anchors",
    auto: bool = False,
) -> Correspondences:
    """Stage 2 for one example: snapped anchors and the pairs traced between them.

    With no drawing (or no ink) the anchors are used as placed, as the pipeline does. With ``auto`` (the
    example's ``anchors`` are ``"auto"``) and a drawing, the lines are matched to the strokes with no anchors
    (:func:`~drawover.stylize.correspond.correspond_auto`), as the pipeline does.

    Raises
    ------
    BadShotError
        From :func:`~drawover.stylize.correspond.correspond`: an anchor with no ink near it, two anchors at
        one place, an anchor on a hidden part.
    """
    if auto and drawing is not None:
        return correspond_auto(frame.chains, drawing, options=options.correspond, where=where)
    if drawing is None or not anchors:
        vertex, bary = anchor_mesh_points(anchors)
        xy = np.array([a.xy for a in anchors], dtype=np.float64).reshape(-1, 2)
        n = len(anchors)
        r = camera.project(interpolate_mesh_points(vertex, bary, frame.vertices))[0]
        return Correspondences(vertex, bary, xy, r, np.full(n, -1, np.int64), np.arange(n, dtype=np.int64))
    return correspond(anchors, frame.chains, drawing, camera, frame.vertices, frame.buffers, topology=topology,
                      weld=weld, options=options.correspond, where=where)  # fmt: skip


def carry_over(previous: Correspondences, old_anchors: list[dict], anchors: list[Anchor],
               new_anchors: list[dict]) -> Correspondences:  # fmt: skip
    """A quick stand-in for stage 2 after an anchor changed: earlier traced curves that still hold, kept.

    Correspondences are the anchors followed by the pairs traced along each curve between two consecutive
    anchors. When one anchor is dragged, added or deleted, the curves between anchors that did not change
    are still right; only those touching the changed anchor must be traced again (which takes the time).
    This keeps the former, drops the latter and uses every anchor as placed (the editor already snapped
    them to the lines and the ink), so the preview follows a drag at once; the full
    :func:`example_correspondences` replaces it when it is ready.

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


def preview_offsets(
    camera: Camera,
    character: Character,
    frame: ExampleFrame,
    example: Example,
    found: Correspondences,
    weights: np.ndarray,
    weld: np.ndarray,
    topology: LineTopology,
    layers: str = "layered",
    options: StylizeOptions = StylizeOptions(),  # noqa: B008 - frozen
    drawing=None,
) -> np.ndarray:
    """World offsets ``M(te, v)`` that make the mesh at ``te`` match the example's correspondences.

    The pipeline's own per-example warp (:func:`~drawover.stylize.example_warp.guarded_warp`): support points, the
    multi-layer warp, the interpretation, and with ``drawing`` the per-part guard.

    Parameters
    ----------
    camera : Camera
    character : Character
    frame : ExampleFrame
        The posed mesh at ``te``, its buffers and lines (cached by the caller).
    example : Example
        Its ``pairs`` (made by another program) are used as given.
    found : Correspondences
        From :func:`example_correspondences`.
    weights : (V, B) float
        Dense skin weights of the mesh.
    weld, topology
        Of the character's mesh (cached by the caller).
    layers : {"layered", "single"}
    options : StylizeOptions
        The pipeline's knobs (support radius and spacing, lattice spacings, the guard).
    drawing : Drawing, optional
        The example's drawing (as :func:`example_correspondences` got it): the traced pairs of a part they move
        away from it are left out, as the pipeline does. None: no guard.

    Returns
    -------
    (V, 3) float64
        Zero when the example has no correspondences.
    """
    return guarded_warp(camera, character, frame.vertices, found, example.pairs, drawing, weights, frame, weld,
                        topology, layers, options)[1].offsets  # fmt: skip
