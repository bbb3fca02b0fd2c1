"""The stylization pipeline: wires stages 1–6 (DESIGN §1) for one shot.

Every stage is a pure function in its own module; this module only gathers their inputs, runs them in
order and keeps timings. Correspondences (stage 2, :mod:`drawover.stylize.correspond`) are the shot's
anchors snapped to the visible lines and the drawing's ink, the dense pairs traced along the lines between
consecutive anchors, and the shot's ``pairs`` as given. Where an example's drawing is missing or has no
ink, its anchors are used as placed (and the report says so).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drawover.errors import BadFileError, BadShotError
from drawover.geometry.mesh import weld_by_position
from drawover.io.drawing import Drawing, EmptyDrawingError, load_drawing
from drawover.io.shot import Anchor, Example, Shot
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics
from drawover.rig.skinning import morphed_positions, skin_positions
from drawover.stylize.assemble import example_weights
from drawover.stylize.correspond import (
    Correspondences,
    CorrespondOptions,
    SnapWarning,
    anchor_mesh_points,
    anchors_visible,
    correspond,
    correspond_auto,
    interpolate_mesh_points,
)
from drawover.stylize.guard import GuardOptions
from drawover.stylize.motion_edit import MotionEdit, apply_motion_edits, pose_offset
from drawover.stylize.propagate import bind_space_offsets
from drawover.view.camera import Camera
from drawover.view.lines import LineSet, line_topology
from drawover.view.render import FrameRender, RenderStyle, render_buffers
from drawover.view.silhouettes import extract_chains


@dataclass(frozen=True)
class StylizeOptions:
    """Knobs of the pipeline that a shot file does not carry.

    Attributes
    ----------
    support_radius_px : float or None
        A visible line point farther than this from every correspondence becomes a zero-disparity
        support point of its bones' layers. None: 6 % of the image diagonal (48 px at 640x480).
    support_spacing_px : float
        Support points are thinned to about one per this many pixels of line.
    overlap_iterations : int
        Passes over the examples when their ranges overlap (each example is refitted against what the
        others show at its frame).
    finest_spacing_px : float
        Finest lattice spacing of the warp layers.
    coarsest_spacing_px : float or None
        First (coarsest) lattice spacing of every layer. None: 10 % of the image diagonal (64 px at
        640x480). A layer's own data often cover only one side of its bone (the other side hidden), so it
        starts coarse enough for its smooth part to reach across the bone's interior.
    base_spacing_px : float or None
        Finest spacing of the coarse single warp fitted before the layers
        (:func:`~drawover.stylize.layered_warp.fit_layers`, ``base_spacing``). None: 5 % of the image
        diagonal (32 px at 640x480); 0: no base, the paper's plain layers.
    correspond : CorrespondOptions
    guard : GuardOptions
        The per-part guard after each example's warp (:mod:`drawover.stylize.guard`).
    """

    support_radius_px: float | None = None
    support_spacing_px: float = 6.0
    overlap_iterations: int = 3
    finest_spacing_px: float = 4.0
    coarsest_spacing_px: float | None = None
    base_spacing_px: float | None = None
    correspond: CorrespondOptions = field(default_factory=CorrespondOptions)
    guard: GuardOptions = field(default_factory=GuardOptions)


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
class StylizeResult:
    """Everything the pipeline produced.

    Attributes
    ----------
    clip : Clip
        The edited clip (all frames of the source clip at the shot's fps).
    original : Clip
        The unedited clip.
    camera : Camera
    offsets : (K, V, 3) float64
        Bind-space offset of each example: one morph target each.
    alpha : (T, K) float64
        Weight of each example at every clip frame.
    frames : (T',) int64
        The shot's frames.
    reports : tuple of ExampleReport
    timings : dict of str to float
        Seconds per stage.
    correspondences : tuple of ExampleCorrespondence
        Stage 2's result per example (from the last pass).
    """

    clip: Clip
    original: Clip
    camera: Camera
    offsets: np.ndarray
    alpha: np.ndarray
    frames: np.ndarray
    reports: tuple[ExampleReport, ...]
    timings: dict[str, float] = field(default_factory=dict)
    correspondences: tuple[ExampleCorrespondence, ...] = ()


def edited_clip(shot: Shot, character: Character, clip: Clip, fits: dict | None = None) -> Clip:
    """Stage 1 for a shot: the clip with every example's pose edit eased in and out.

    ``fits``, when given, receives the :class:`~drawover.stylize.pose_fit.PoseFit` of every ``pose: "auto"``
    example by example index.
    """
    edits = []
    for k, ex in enumerate(shot.examples):
        if ex.pose == "auto":
            fit = _fit_auto_pose(shot, k, ex, character, clip, edits)
            if fits is not None:
                fits[k] = fit
            edits.append(MotionEdit(ex.frame, ex.before, ex.after, fit.offset))
            continue
        off = pose_offset(
            character.skeleton, clip, ex.frame, ex.pose.joints, ex.pose.root_offset, f"examples[{k}].pose"
        )
        if not off.is_zero():
            edits.append(MotionEdit(ex.frame, ex.before, ex.after, off))
    return apply_motion_edits(clip, edits)


def _fit_auto_pose(shot: Shot, k: int, ex: Example, character: Character, clip: Clip, edits: list):
    """``pose: "auto"``: fit the example's pose offset to its drawing (and anchors). Returns the ``PoseFit``.

    The fit starts from ``clip`` with ``edits`` (those of the examples before this one) applied; the camera is
    the shot's, resolved on the unedited ``clip`` as :func:`stylize` gets it. Raises :class:`SolverError` with the
    fit's "could not fit" message (naming the residual), or its "partly fitted" message (naming each drawn stroke
    the fitted pose leaves unexplained, or part it moved off the ink, and where), rather than returning a doubtful
    pose.
    """
    from drawover.errors import SolverError
    from drawover.io.shot import resolve_camera
    from drawover.stylize.pose_fit import fit_pose

    where = f"{shot.path}: examples[{k}].pose = 'auto'"
    camera = resolve_camera(shot, character, clip)
    base = apply_motion_edits(clip, edits)
    path = Path(ex.drawing)
    if not path.is_file():
        raise BadShotError(f"{where}: the drawing {path} is missing; the pose is fitted to it")
    try:
        drawing = load_drawing(path, (camera.width, camera.height), allow_empty=True)
    except (BadShotError, BadFileError) as e:
        raise BadShotError(f"{where}: {e}") from None
    anchors = list(ex.anchors) if ex.anchors != "auto" else []
    fit = fit_pose(character, base, int(ex.frame), camera, drawing, anchors=anchors)
    if not fit.converged:
        raise SolverError(f"{where}: {fit.message}")
    if fit.partial:
        raise SolverError(f"{where}: could not fit the whole pose: {fit.message}")
    return fit


def _pose_fit_report(fit) -> dict | None:
    """report.json's ``pose_fit`` entry of a :class:`~drawover.stylize.pose_fit.PoseFit` (None: no fit)."""
    if fit is None:
        return None
    r = lambda a: [round(float(x), 6) for x in np.asarray(a).ravel()]  # noqa: E731
    return {
        "message": fit.message,
        "residual_px_before": round(float(fit.residual_px_before), 3),
        "residual_px_after": round(float(fit.residual_px_after), 3),
        "seconds": round(float(fit.seconds), 3),
        "pose": {"joints": {name: {"rotvec": r(v)} for name, v in fit.joints.items()},
                 "root_offset": r(fit.root_offset)},
        "prior_cost": round(float(fit.prior_cost), 4),
        "flags": [f.as_dict() for f in fit.flags],
        "alternatives": [a.as_dict() for a in fit.alternatives],
    }  # fmt: skip


def shown_vertices(character: Character, T_world_node: np.ndarray, bind: np.ndarray) -> np.ndarray:
    """LBS of explicit bind positions at one pose. ``(J, 4, 4), (V, 3) -> (V, 3)``."""
    return skin_positions(character.mesh, np.asarray(T_world_node)[None], bind)[0]


MeshPoints = tuple[np.ndarray, np.ndarray]
"""Barycentric mesh points: ``vertex (N, 3) int64`` and ``bary (N, 3) float64``."""


def mesh_points(points: Sequence[Anchor] | MeshPoints, values: np.ndarray) -> np.ndarray:
    """Interpolate per-vertex ``values (V, C)`` at mesh points. ``-> (N, C)``.

    ``points`` are anchors (a vertex, or ``t`` along an edge) or barycentric points ``(vertex, bary)``
    (each ``(N, 3)``: the point is ``sum(bary * V[vertex])``).
    """
    if isinstance(points, tuple) and len(points) == 2 and isinstance(points[0], np.ndarray):
        vertex, bary = points
    else:
        vertex, bary = anchor_mesh_points(list(points))
    return interpolate_mesh_points(vertex, bary, values)


def support_points(
    camera: Camera,
    character: Character,
    V_te: np.ndarray,
    weights: np.ndarray,
    covered_xy: np.ndarray,
    radius_px: float,
    spacing_px: float,
    weld: np.ndarray,
    topology,
    lines: LineSet | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Zero-disparity support: visible line points at te that no correspondence covers.

    ``lines``: the visible lines at te when already rendered (else rendered here).
    Returns their image positions ``(S, 2)`` and dense skin weights ``(S, B)``.
    """
    if lines is None:
        fr = render_buffers(camera, V_te, character.mesh.faces, character.mesh.colors, RenderStyle(lines_only=True),
                            weld=weld, topology=topology)  # fmt: skip
        lines = fr.lines
    if len(lines) == 0:
        return np.zeros((0, 2)), np.zeros((0, weights.shape[1]))
    seg = lines.segments
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    # sample every segment every ~spacing px (at least its midpoint), as fractions u along the segment
    n = np.maximum(1, np.ceil(length / spacing_px)).astype(np.int64)
    sid = np.repeat(np.arange(len(seg)), n)
    first = np.cumsum(n) - n
    u = (np.arange(n.sum()) - first[sid] + 0.5) / n[sid]
    xy = seg[sid, 0] + u[:, None] * (seg[sid, 1] - seg[sid, 0])
    tt = lines.t[sid, 0] + u * (lines.t[sid, 1] - lines.t[sid, 0])  # linear along the projected edge
    a, b = lines.edge[sid, 0], lines.edge[sid, 1]
    w = (1.0 - tt)[:, None] * weights[a] + tt[:, None] * weights[b]
    H, W = camera.height, camera.width
    keep = (xy[:, 0] >= 0) & (xy[:, 0] <= W) & (xy[:, 1] >= 0) & (xy[:, 1] <= H)
    if len(covered_xy):
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(covered_xy).query(xy)
        keep &= dist > radius_px
    xy, w = xy[keep], w[keep]
    # thin to one point per spacing-sized cell so long lines do not outvote the drawing
    cell = np.floor(xy / spacing_px).astype(np.int64)
    _, first_in_cell = np.unique(cell[:, 0] * 1_000_003 + cell[:, 1], return_index=True)
    return xy[first_in_cell], w[first_in_cell]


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


def stylize(
    shot: Shot,
    character: Character,
    clip: Clip,
    camera: Camera,
    options: StylizeOptions = StylizeOptions(),  # noqa: B008 - frozen
    progress: Callable[[str], None] | None = None,
) -> StylizeResult:
    """Run stages 1 and 3–6 on a validated shot.

    Parameters
    ----------
    shot, character, clip : from :func:`drawover.io.shot.open_shot` (``clip`` at the shot's fps).
    camera : Camera
        From :func:`drawover.io.shot.resolve_camera`.
    options : StylizeOptions
    progress : callable, optional
        Called with a short label as each step starts.

    Returns
    -------
    StylizeResult
    """
    from drawover.stylize.example_warp import guarded_warp  # it builds on this module's support_points

    say = progress or (lambda _label: None)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    say("motion edit")
    fits: dict = {}
    edited = edited_clip(shot, character, clip, fits)
    timings["motion_edit"] = time.perf_counter() - t0

    mesh = character.mesh
    examples: tuple[Example, ...] = shot.examples
    K = len(examples)
    alpha = example_weights(edited.n_frames, [(e.frame, e.before, e.after) for e in examples])
    offsets = np.zeros((K, mesh.n_vertices, 3))
    weights = mesh.dense_weights()
    weld = weld_by_position(mesh.positions)
    topology = None
    te_frames = np.array([e.frame for e in examples], dtype=np.int64)
    G_te = forward_kinematics(character.skeleton, edited.frames(te_frames)) if K else np.zeros((0,))
    base_bind = np.broadcast_to(morphed_positions(mesh, edited.morph_weights[te_frames]), (K, mesh.n_vertices, 3))
    # examples whose range covers another's frame must be solved against each other
    overlapping = K > 1 and np.any((alpha[te_frames] > 0).sum(axis=1) > 1)
    passes = options.overlap_iterations if overlapping else 1
    timings.update(correspond=0.0, warp=0.0, interpret_propagate=0.0)
    reports: list[ExampleReport] = [None] * K  # type: ignore[list-item]
    seen: list[ExampleCorrespondence] = [None] * K  # type: ignore[list-item]
    t_draw = time.perf_counter()
    drawings = [_example_drawing(shot, k, ex, (camera.width, camera.height)) for k, ex in enumerate(examples)]
    timings["drawings"] = time.perf_counter() - t_draw
    for it in range(passes):
        for k, ex in enumerate(examples):
            say(f"example {k + 1}/{K} (frame {ex.frame})" + (f", pass {it + 1}/{passes}" if passes > 1 else ""))
            t1 = time.perf_counter()
            others = alpha[ex.frame].copy()
            others[k] = 0.0
            bind = base_bind[k] + np.einsum("k,kvc->vc", others, offsets)
            V_te = shown_vertices(character, G_te[k], bind)
            p = camera.project(V_te)[0]  # the fold-over count's reference
            auto = ex.anchors == "auto"
            anchors = [] if auto else list(ex.anchors)
            if topology is None:
                topology = line_topology(mesh.positions, mesh.faces, weld)
            drawing, draw_warnings = drawings[k]
            fr = render_buffers(camera, V_te, mesh.faces, mesh.colors, RenderStyle(), weld=weld, topology=topology)
            # an example that brings its own dense pairs is not traced: they are the correspondence
            traced_drawing = drawing if not ex.pairs else None
            if auto and traced_drawing is not None:  # anchors "auto": match the lines to the strokes, no anchors
                chains = extract_chains(camera, V_te, mesh.faces, fr.buffers, topology=topology)
                found = correspond_auto(chains, traced_drawing, options=options.correspond,
                                        where=f"{shot.path}: examples[{k}].anchors")  # fmt: skip
            elif auto and not ex.pairs:
                raise BadShotError(f"{shot.path}: examples[{k}].anchors = 'auto': the drawing {ex.drawing} is missing "
                                   "or has no ink; the correspondences are found on it")  # fmt: skip
            else:
                if ex.pose == "auto" and anchors:  # the user never saw the fitted pose: hidden anchors are dropped
                    anchors, hidden_warnings = _visible_anchors(shot, k, anchors, camera, V_te, fr)
                    draw_warnings = [*draw_warnings, *hidden_warnings]
                found = _correspond_example(shot, k, anchors, traced_drawing, camera, V_te, mesh.faces, fr, topology,
                                            weld, options.correspond)  # fmt: skip
            found = dataclasses.replace(found, warnings=tuple(draw_warnings) + found.warnings)
            t2 = time.perf_counter()
            timings["correspond"] += t2 - t1
            # stages 3-4, and again without the traced pairs of any part they moved away from the drawing
            found, w, guard = guarded_warp(camera, character, V_te, found, ex.pairs, traced_drawing, weights, fr, weld,
                                           topology, shot.layers, options)  # fmt: skip
            given_xy = np.array([c.xy for c in ex.pairs], dtype=np.float64).reshape(-1, 2)
            seen[k] = ExampleCorrespondence(int(ex.frame), fr.image, drawing, found, w.r[len(found) :].copy(), given_xy)
            t3 = time.perf_counter()
            timings["warp"] += t3 - t2
            M = w.offsets
            offsets[k] = bind_space_offsets(mesh, G_te[k], M)
            timings["interpret_propagate"] += time.perf_counter() - t3
            xy_after = camera.project(V_te + M)[0]
            r_after = camera.project(mesh_points(w.points, V_te + M))[0] + w.lift
            res = np.linalg.norm(r_after - w.x, axis=1) if len(w.x) else np.zeros(0)
            res0 = np.linalg.norm(w.r - w.x, axis=1) if len(w.x) else np.zeros(0)
            summary = found.report()
            reports[k] = ExampleReport(
                frame=int(ex.frame),
                anchors=len(anchors),
                pairs=len(ex.pairs),
                support_points=w.support,
                residual_px_mean=float(res.mean()) if len(res) else 0.0,
                residual_px_max=float(res.max()) if len(res) else 0.0,
                foldovers=count_foldovers(p, xy_after, mesh.faces),
                residual_before_px_mean=float(res0.mean()) if len(res0) else 0.0,
                traced_pairs=int(summary["traced_pairs"]),
                curves=tuple(summary["curves"]),
                anchor_snaps=tuple(summary["anchor_snaps"]),
                warnings=tuple(summary["warnings"]),
                auto_anchors=auto,
                pose_fit=_pose_fit_report(fits.get(k)),
                guard=guard,
            )
    if overlapping:  # report what each example frame finally shows, with every example applied
        reports = [_final_report(character, camera, G_te[k], base_bind[k], offsets, alpha[ex.frame], ex, rep,
                                 seen[k].correspondences)
                   for k, (ex, rep) in enumerate(zip(examples, reports, strict=True))]  # fmt: skip
    timings["total"] = time.perf_counter() - t0
    return StylizeResult(
        clip=edited,
        original=clip,
        camera=camera,
        offsets=offsets,
        alpha=alpha,
        frames=shot.frame_indices,
        reports=tuple(reports),
        timings=timings,
        correspondences=tuple(seen),
    )


def _final_report(character, camera, G, base, offsets, alpha_te, ex: Example, rep: ExampleReport,
                  found: Correspondences) -> ExampleReport:  # fmt: skip
    pv, pb = anchor_mesh_points(list(ex.pairs))
    points = (np.concatenate([found.vertex, pv]), np.concatenate([found.bary, pb]))
    x = np.concatenate([found.xy, np.array([c.xy for c in ex.pairs], dtype=np.float64).reshape(-1, 2)])
    if not len(x):
        return rep
    V = shown_vertices(character, G, base + np.einsum("k,kvc->vc", alpha_te, offsets))
    res = np.linalg.norm(camera.project(mesh_points(points, V))[0] - x, axis=1)
    return dataclasses.replace(rep, residual_px_mean=float(res.mean()), residual_px_max=float(res.max()))


def _example_drawing(shot: Shot, k: int, ex: Example, size: tuple[int, int]) -> tuple[Drawing | None, list]:
    """The example's drawing with its ink, or None (and a warning) where it is missing or has no ink."""
    where = f"examples[{k}].drawing"
    has_anchors = ex.anchors != "auto" and len(ex.anchors) > 0
    path = Path(ex.drawing)
    if not path.is_file():
        if not has_anchors:
            return None, []
        return None, [SnapWarning("drawing_missing", (), f"{shot.path}: {where}: {path} not found; the anchors are "
                                  "used as placed, no lines traced")]  # fmt: skip
    try:
        drawing = load_drawing(path, size)
    except EmptyDrawingError:
        if not has_anchors:
            return None, []
        return None, [SnapWarning("drawing_empty", (), f"{shot.path}: {where}: no ink found in {path.name}; the "
                                  "anchors are used as placed, no lines traced")]  # fmt: skip
    except BadShotError as e:
        raise BadShotError(f"{shot.path}: {where}: {e}") from None
    except BadFileError as e:
        raise BadShotError(f"{shot.path}: {where}: {e}") from None
    return drawing, []


def _visible_anchors(shot: Shot, k: int, anchors: list[Anchor], camera: Camera, V_te: np.ndarray,
                     fr: FrameRender) -> tuple[list[Anchor], list[SnapWarning]]:  # fmt: skip
    """``pose: "auto"``: the anchors visible at the fitted pose, and one warning naming those that are not.

    The fit has used every anchor; one still hidden (or outside the image) at the fitted pose cannot be matched to
    a line, and the user placed it on a pose they never saw, so it is left out of the correspondence rather than
    refused as :func:`~drawover.stylize.correspond.correspond` refuses a hidden anchor.
    """
    ok = anchors_visible(anchors, camera, V_te, fr.buffers)
    if ok.all():
        return anchors, []
    bad = np.flatnonzero(~ok).tolist()
    msg = (f"{shot.path}: examples[{k}].anchors{bad}: hidden or outside the image at the fitted pose (pose "
           "'auto'); used by the pose fit but not for the correspondence. Check the fitted pose there, or move "
           "the anchor")  # fmt: skip
    return [a for a, v in zip(anchors, ok, strict=True) if v], [SnapWarning("anchor_hidden", tuple(bad), msg)]


def _correspond_example(shot: Shot, k: int, anchors: list[Anchor], drawing: Drawing | None, camera: Camera,
                        V_te: np.ndarray, faces: np.ndarray, fr: FrameRender, topology, weld,
                        options: CorrespondOptions) -> Correspondences:  # fmt: skip
    """Stage 2 for one example: snapped anchors and traced pairs, or the anchors as placed without ink."""
    if drawing is None or not anchors:
        vertex, bary = anchor_mesh_points(anchors)
        xy = np.array([a.xy for a in anchors], dtype=np.float64).reshape(-1, 2)
        n = len(anchors)
        return Correspondences(vertex, bary, xy, camera.project(interpolate_mesh_points(vertex, bary, V_te))[0],
                               np.full(n, -1, np.int64), np.arange(n, dtype=np.int64))  # fmt: skip
    chains = extract_chains(camera, V_te, faces, fr.buffers, topology=topology)
    return correspond(anchors, chains, drawing, camera, V_te, fr.buffers, topology=topology, weld=weld,
                      options=options, where=f"{shot.path}: examples[{k}].anchors")  # fmt: skip


def stylized_vertices(character: Character, result: StylizeResult, frames: np.ndarray,
                      out: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """World vertices of the stylized animation at clip ``frames``. ``(T',) -> (T', V, 3)``.

    Linear blend skinning of ``v_hat + morphs + sum_k alpha_k(t) d_k`` with the edited clip — exactly
    what the exported glTF shows. ``out`` (``(T', V, 3)`` float64, C-contiguous), when given, receives the
    result: baking a long clip chunk by chunk into one array then writes every vertex once.
    """
    frames = np.asarray(frames, dtype=np.int64)
    sub = result.clip.frames(frames)
    G = forward_kinematics(character.skeleton, sub)
    mesh = character.mesh
    return skin_positions(mesh, G, morphed_positions(mesh, sub.morph_weights), result.offsets, result.alpha[frames],
                          out=out)  # fmt: skip
