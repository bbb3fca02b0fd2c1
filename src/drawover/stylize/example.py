"""One example solved at its own frame: stages 2–5 for one drawing, the one solver every caller uses.

:func:`solve_example` is what the pipeline (:func:`drawover.stylize.pipeline.stylize`) runs for each example in each
pass, and what the editor's preview runs for the example it shows, so the preview is what the export writes:

1. the mesh shown at ``te`` (the pose-edited clip, with the other examples' changes that reach ``te``) is
   rendered once (:class:`PosedFrame`: its raster buffers, lines and, on first use, the visible chains);
2. stage 2 (:func:`find_correspondences`): anchors snapped to the chains and the ink and curves traced between
   them, or lines matched to the strokes with ``anchors: "auto"``; with ``pose: "auto"`` the anchors the fitted
   pose hides are left out (the user placed them on a pose they never saw); an example with its own dense
   ``pairs`` is not traced;
3. stages 3–4 with the per-part guard (:func:`~drawover.stylize.example_warp.guarded_warp`);
4. the world offsets carried into bind space (:func:`~drawover.stylize.propagate.bind_space_offsets`): the
   example's morph target.

The callable ``correspond`` (default :func:`find_correspondences`) is how the editor brings its cached (or
quick) correspondences into the same solve.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from drawover.errors import BadFileError, BadShotError
from drawover.geometry.mesh import weld_by_position
from drawover.io.drawing import Drawing, EmptyDrawingError, load_drawing
from drawover.rig.character import Character
from drawover.rig.skinning import skin_positions
from drawover.shot.model import Anchor, Shot
from drawover.stylize.correspond import (
    Correspondences,
    SnapWarning,
    anchor_mesh_points,
    anchors_visible,
    correspond,
    correspond_auto,
    interpolate_mesh_points,
)
from drawover.stylize.example_warp import ExampleWarp, guarded_warp, mesh_points
from drawover.stylize.options import StylizeOptions
from drawover.stylize.propagate import bind_space_offsets
from drawover.view.camera import Camera
from drawover.view.lines import LineTopology, line_topology
from drawover.view.render import FrameRender, RenderStyle, render_buffers
from drawover.view.silhouettes import ChainSet, extract_chains

__all__ = [
    "Correspond",
    "ExampleContext",
    "ExampleCorrespondence",
    "ExampleReport",
    "ExampleSolution",
    "PosedFrame",
    "count_foldovers",
    "example_drawing",
    "find_correspondences",
    "posed_frame",
    "shown_vertices",
    "solve_example",
]


@dataclass(frozen=True, eq=False)
class ExampleContext:
    """What solving any example of a shot shares (fixed for the shot and its character).

    Attributes
    ----------
    camera : Camera
    character : Character
    options : StylizeOptions
        Resolved for the camera's image size (:meth:`~drawover.stylize.options.StylizeOptions.resolved`).
    layers : {"layered", "single"}
        The shot's warp layers.
    weights : (V, B) float64
        Dense skin weights.
    weld : (V,) int64
        The mesh's vertices welded by position.
    topology : LineTopology
        The welded mesh's line topology.
    """

    camera: Camera
    character: Character
    options: StylizeOptions
    layers: str
    weights: np.ndarray
    weld: np.ndarray
    topology: LineTopology

    @classmethod
    def of(cls, shot: Shot, character: Character, camera: Camera,
           options: StylizeOptions = StylizeOptions()) -> ExampleContext:  # noqa: B008 - frozen  # fmt: skip
        """The context of ``shot`` (its ``layers``) for ``character`` seen by ``camera``."""
        mesh = character.mesh
        weld = weld_by_position(mesh.positions)
        return cls(camera, character, options.resolved(camera.width, camera.height), shot.layers,
                   mesh.dense_weights(), weld, line_topology(mesh.positions, mesh.faces, weld))  # fmt: skip


@dataclass(frozen=True, eq=False)
class PosedFrame:
    """The mesh shown at an example frame, rendered as the pipeline renders it (reused while the pose holds).

    Attributes
    ----------
    vertices : (V, 3) float64
        World positions.
    render : FrameRender
        The toon render (image, raster buffers, lines).
    """

    vertices: np.ndarray
    render: FrameRender
    _context: ExampleContext = field(repr=False)

    @cached_property
    def chains(self) -> ChainSet:
        """The visible line chains anchors snap to and curves are traced along (computed on first use)."""
        c = self._context
        return extract_chains(c.camera, self.vertices, c.character.mesh.faces, self.render.buffers,
                              topology=c.topology)  # fmt: skip


def posed_frame(context: ExampleContext, vertices: np.ndarray) -> PosedFrame:
    """Render ``vertices (V, 3)`` (world) as an example frame."""
    mesh = context.character.mesh
    fr = render_buffers(context.camera, vertices, mesh.faces, mesh.colors, RenderStyle(), weld=context.weld,
                        topology=context.topology)  # fmt: skip
    return PosedFrame(np.asarray(vertices, dtype=np.float64), fr, context)


@dataclass(frozen=True, eq=False)
class ExampleReport:
    """Diagnostics of one example at its own frame.

    ``anchors`` and ``pairs`` count the shot's anchors and given pairs; ``traced_pairs`` the dense pairs
    traced between anchors (or found with ``anchors: "auto"``, then ``auto_anchors``); ``curves`` has one
    entry per traced curve (pairs, fit to the ink); ``anchor_snaps`` where each anchor snapped to;
    ``warnings`` what the user should look at. ``pose_fit`` (``pose: "auto"``): what the fit reached, and the
    fitted pose in the shot's ``pose`` form (``{"joints": {name: {"rotvec": ...}}, "root_offset": ...}``), so
    it can be pasted into the shot and edited by hand. ``guard``: the per-part guard
    (:func:`~drawover.stylize.guard.guard_example`): parts checked, traced pairs before and after, and each part
    whose traced pairs were dropped (name, pairs, mean distance to the ink of its pose-edited, stylized and
    re-warped lines); None where it did not run (no drawing, no traced pairs).
    """

    frame: int
    anchors: int
    pairs: int
    support_points: int
    residual_px_mean: float
    residual_px_max: float
    foldovers: int
    residual_before_px_mean: float
    traced_pairs: int = 0
    curves: tuple = ()
    anchor_snaps: tuple = ()
    warnings: tuple = ()
    auto_anchors: bool = False
    pose_fit: dict | None = None
    guard: dict | None = None

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        for k in ("curves", "anchor_snaps", "warnings"):
            d[k] = list(d[k])
        return d


@dataclass(frozen=True, eq=False)
class ExampleCorrespondence:
    """What stage 2 saw and found for one example, for the correspondence picture.

    Attributes
    ----------
    frame : int
    rendering : (H, W, 4) uint8
        The shown frame at te (toon render).
    drawing : Drawing or None
        None where the drawing is missing or empty (anchors used as placed).
    correspondences : Correspondences
    pairs_mesh_xy, pairs_xy : (Q, 2) float64
        The example's given dense ``pairs`` (made by another program, used as given): where their mesh points
        are at te and their drawing positions, pixels.
    """

    frame: int
    rendering: np.ndarray
    drawing: Drawing | None
    correspondences: Correspondences
    pairs_mesh_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    pairs_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass(frozen=True, eq=False)
class ExampleSolution:
    """One example solved at its frame (:func:`solve_example`).

    Attributes
    ----------
    frame : PosedFrame
        The mesh shown at ``te`` before this example's change, and its render.
    found : Correspondences
        The correspondences used (after the guard).
    warp : ExampleWarp
        Stages 3–4: the disparity and world offsets ``M(te, v)``.
    offsets : (V, 3) float64
        The example's bind-space offset (its morph target).
    report : ExampleReport
    correspondence : ExampleCorrespondence
    seconds : dict of str to float
        ``"correspond"``, ``"warp"``, ``"interpret_propagate"``.
    """

    frame: PosedFrame
    found: Correspondences
    warp: ExampleWarp
    offsets: np.ndarray
    report: ExampleReport
    correspondence: ExampleCorrespondence
    seconds: dict = field(default_factory=dict)


def shown_vertices(character: Character, T_world_node: np.ndarray, bind: np.ndarray) -> np.ndarray:
    """LBS of explicit bind positions at one pose. ``(J, 4, 4), (V, 3) -> (V, 3)``."""
    return skin_positions(character.mesh, np.asarray(T_world_node)[None], bind)[0]


def count_foldovers(xy_before: np.ndarray, xy_after: np.ndarray, faces: np.ndarray) -> int:
    """Front-facing triangles whose 2D orientation flips. ``(V, 2), (V, 2), (F, 3) -> int``.

    In y-down image coordinates a counter-clockwise (front) triangle has negative signed area.
    """

    def area(xy: np.ndarray) -> np.ndarray:
        p0, p1, p2 = xy[faces[:, 0]], xy[faces[:, 1]], xy[faces[:, 2]]
        e1, e2 = p1 - p0, p2 - p0
        return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]

    a0, a1 = area(xy_before), area(xy_after)
    front = a0 < -1e-6
    return int(np.count_nonzero(front & (a1 > 0)))


def example_drawing(shot: Shot, k: int, size: tuple[int, int],
                    path: Path | None = None) -> tuple[Drawing | None, tuple[SnapWarning, ...]]:  # fmt: skip
    """Example ``k``'s drawing with its ink, or None (and a warning) where it is missing or has no ink.

    ``path``: where to read it (default the shot's ``drawing``; the editor passes an upload not saved yet).
    """
    ex = shot.examples[k]
    where = f"examples[{k}].drawing"
    has_anchors = ex.anchors != "auto" and len(ex.anchors) > 0
    path = Path(ex.drawing if path is None else path)
    if not path.is_file():
        if not has_anchors:
            return None, ()
        return None, (SnapWarning("drawing_missing", (), f"{shot.path}: {where}: {path} not found; the anchors are "
                                  "used as placed, no lines traced"),)  # fmt: skip
    try:
        drawing = load_drawing(path, size)
    except EmptyDrawingError:
        if not has_anchors:
            return None, ()
        return None, (SnapWarning("drawing_empty", (), f"{shot.path}: {where}: no ink found in {path.name}; the "
                                  "anchors are used as placed, no lines traced"),)  # fmt: skip
    except (BadShotError, BadFileError) as e:
        raise BadShotError(f"{shot.path}: {where}: {e}") from None
    return drawing, ()


def find_correspondences(context: ExampleContext, shot: Shot, k: int, frame: PosedFrame,
                         drawing: Drawing | None) -> Correspondences:  # fmt: skip
    """Stage 2 for example ``k`` at its frame (see the module notes).

    ``drawing``: the example's drawing, None where it is missing or has no ink (the anchors are then used as
    placed). The warnings say what the user should look at.

    Raises
    ------
    BadShotError
        ``anchors: "auto"`` with no drawing or ink (and no given pairs); from
        :func:`~drawover.stylize.correspond.correspond`: an anchor with no ink near it, two anchors at one place,
        an anchor on a hidden part.
    """
    ex = shot.examples[k]
    c = context
    where = f"{shot.path}: examples[{k}].anchors"
    traced = drawing if not ex.pairs else None  # an example that brings its own dense pairs is not traced
    if ex.anchors == "auto":
        if traced is not None:
            return correspond_auto(frame.chains, traced, options=c.options.correspond, where=where)
        if not ex.pairs:
            raise BadShotError(f"{where} = 'auto': the drawing {ex.drawing} is missing or has no ink; the "
                               "correspondences are found on it")  # fmt: skip
    anchors, warnings = ([], ()) if ex.anchors == "auto" else _shown_anchors(shot, k, list(ex.anchors), c, frame)
    if traced is None or not anchors:
        vertex, bary = anchor_mesh_points(anchors)
        xy = np.array([a.xy for a in anchors], dtype=np.float64).reshape(-1, 2)
        n = len(anchors)
        r = c.camera.project(interpolate_mesh_points(vertex, bary, frame.vertices))[0]
        found = Correspondences(vertex, bary, xy, r, np.full(n, -1, np.int64), np.arange(n, dtype=np.int64))
    else:
        found = correspond(anchors, frame.chains, traced, c.camera, frame.vertices, frame.render.buffers,
                           topology=c.topology, weld=c.weld, options=c.options.correspond, where=where)  # fmt: skip
    return dataclasses.replace(found, warnings=tuple(warnings) + found.warnings)


def _shown_anchors(shot: Shot, k: int, anchors: list[Anchor], context: ExampleContext,
                   frame: PosedFrame) -> tuple[list[Anchor], tuple[SnapWarning, ...]]:  # fmt: skip
    """The anchors to match; with ``pose: "auto"`` those visible at the fitted pose, and one warning naming the rest.

    The fit has used every anchor; one still hidden (or outside the image) at the fitted pose cannot be matched to
    a line, and the user placed it on a pose they never saw, so it is left out of the correspondence rather than
    refused as :func:`~drawover.stylize.correspond.correspond` refuses a hidden anchor.
    """
    if shot.examples[k].pose != "auto" or not anchors:
        return anchors, ()
    ok = anchors_visible(anchors, context.camera, frame.vertices, frame.render.buffers)
    if ok.all():
        return anchors, ()
    bad = np.flatnonzero(~ok).tolist()
    msg = (f"{shot.path}: examples[{k}].anchors{bad}: hidden or outside the image at the fitted pose (pose "
           "'auto'); used by the pose fit but not for the correspondence. Check the fitted pose there, or move "
           "the anchor")  # fmt: skip
    return [a for a, v in zip(anchors, ok, strict=True) if v], (SnapWarning("anchor_hidden", tuple(bad), msg),)


Correspond = Callable[[ExampleContext, Shot, int, PosedFrame, "Drawing | None"], Correspondences]
"""Stage 2 as :func:`solve_example` calls it: :func:`find_correspondences`'s signature."""


def solve_example(context: ExampleContext, shot: Shot, k: int, T_world_node: np.ndarray, bind: np.ndarray,
                  drawing: tuple[Drawing | None, tuple] = (None, ()), *, frame: PosedFrame | None = None,
                  correspond: Correspond = find_correspondences,
                  pose_fit: dict | None = None) -> ExampleSolution:  # fmt: skip
    """Solve example ``k`` at its frame ``te``: stages 2–5 (see the module notes).

    Parameters
    ----------
    context : ExampleContext
    shot : Shot
    k : int
        The example.
    T_world_node : (J, 4, 4) float64
        The pose-edited skeleton at ``te``.
    bind : (V, 3) float64
        The bind positions shown at ``te``: morphed, plus the other examples' offsets weighted as they reach
        ``te``.
    drawing : (Drawing or None, tuple of SnapWarning)
        From :func:`example_drawing`.
    frame : PosedFrame, optional
        The render of this pose when the caller keeps it (else rendered here).
    correspond : callable
        Stage 2 (default :func:`find_correspondences`; the editor passes its cache).
    pose_fit : dict, optional
        report.json's ``pose_fit`` entry (:func:`~drawover.stylize.example_pose.pose_fit_report`).

    Returns
    -------
    ExampleSolution
    """
    c = context
    ex = shot.examples[k]
    mesh = c.character.mesh
    t0 = time.perf_counter()
    if frame is None:
        frame = posed_frame(c, shown_vertices(c.character, T_world_node, bind))
    V_te = frame.vertices
    ink, draw_warnings = drawing
    found = correspond(c, shot, k, frame, ink)
    found = dataclasses.replace(found, warnings=tuple(draw_warnings) + found.warnings)
    t1 = time.perf_counter()
    traced = ink if not ex.pairs else None
    found, w, guard = guarded_warp(c.camera, c.character, V_te, found, ex.pairs, traced, c.weights, frame.render,
                                   c.weld, c.topology, c.layers, c.options)  # fmt: skip
    t2 = time.perf_counter()
    offsets = bind_space_offsets(mesh, T_world_node, w.offsets)
    t3 = time.perf_counter()
    given_xy = np.array([p.xy for p in ex.pairs], dtype=np.float64).reshape(-1, 2)
    seen = ExampleCorrespondence(int(ex.frame), frame.render.image, ink, found, w.r[len(found):].copy(), given_xy)
    report = _report(c, ex, frame, found, w, guard, pose_fit)
    return ExampleSolution(frame, found, w, offsets, report, seen,
                           {"correspond": t1 - t0, "warp": t2 - t1, "interpret_propagate": t3 - t2})  # fmt: skip


def _report(context: ExampleContext, ex, frame: PosedFrame, found: Correspondences, w: ExampleWarp,
            guard: dict | None, pose_fit: dict | None) -> ExampleReport:  # fmt: skip
    """The example's diagnostics at its frame, before any other example is applied there."""
    cam = context.camera
    V_te, M = frame.vertices, w.offsets
    r_after = cam.project(mesh_points(w.points, V_te + M))[0] + w.lift
    res = np.linalg.norm(r_after - w.x, axis=1) if len(w.x) else np.zeros(0)
    res0 = np.linalg.norm(w.r - w.x, axis=1) if len(w.x) else np.zeros(0)
    summary = found.report()
    return ExampleReport(
        frame=int(ex.frame),
        anchors=0 if ex.anchors == "auto" else int(np.count_nonzero(found.anchor >= 0)),
        pairs=len(ex.pairs),
        support_points=w.support,
        residual_px_mean=float(res.mean()) if len(res) else 0.0,
        residual_px_max=float(res.max()) if len(res) else 0.0,
        foldovers=count_foldovers(cam.project(V_te)[0], cam.project(V_te + M)[0], context.character.mesh.faces),
        residual_before_px_mean=float(res0.mean()) if len(res0) else 0.0,
        traced_pairs=int(summary["traced_pairs"]),
        curves=tuple(summary["curves"]),
        anchor_snaps=tuple(summary["anchor_snaps"]),
        warnings=tuple(summary["warnings"]),
        auto_anchors=ex.anchors == "auto",
        pose_fit=pose_fit,
        guard=guard,
    )
