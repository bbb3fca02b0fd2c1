"""The stylization pipeline: wires stages 1–6 (DESIGN §1) for one shot.

Every stage is a pure function in its own module; this module only gathers their inputs, runs them in
order and keeps timings. Stage 1 (the pose edits, fitted where the shot says ``pose: "auto"``) is
:func:`~drawover.stylize.example_pose.edited_clip`; stages 2–5 for one example are
:func:`~drawover.stylize.example.solve_example`, the one per-example solver the editor's preview runs too. Where
examples' ranges cover each other's frames, each example is solved again against what the others show at its
frame (``overlap_iterations`` passes). Stage 6 (blending the examples' morph targets over time) is
:func:`~drawover.stylize.assemble.example_weights` and :func:`stylized_vertices`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics
from drawover.rig.skinning import morphed_positions, skin_positions
from drawover.shot.model import Example, Shot
from drawover.stylize.assemble import example_weights
from drawover.stylize.correspond import Correspondences, anchor_mesh_points
from drawover.stylize.example import (
    Correspond,
    ExampleContext,
    ExampleCorrespondence,
    ExampleReport,
    example_drawing,
    find_correspondences,
    shown_vertices,
    solve_example,
)
from drawover.stylize.example_pose import PoseFitter, edited_clip, pose_fit_report
from drawover.stylize.example_warp import mesh_points
from drawover.stylize.options import StylizeOptions
from drawover.view.camera import Camera

__all__ = ["StylizeOptions", "StylizeResult", "example_frames", "stylize", "stylized_vertices"]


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


def example_frames(character: Character, edited: Clip, frames) -> tuple[np.ndarray, np.ndarray]:
    """The skeleton and morphed bind positions at example frames. ``(K,) -> (K, J, 4, 4), (K, V, 3)``."""
    te = np.asarray(frames, dtype=np.int64)
    G = forward_kinematics(character.skeleton, edited.frames(te)) if len(te) else np.zeros((0, 0, 4, 4))
    bind = morphed_positions(character.mesh, edited.morph_weights[te])  # (V, 3) when the mesh has no morphs
    return G, np.broadcast_to(bind, (len(te), character.mesh.n_vertices, 3))


def stylize(
    shot: Shot,
    character: Character,
    clip: Clip,
    camera: Camera,
    options: StylizeOptions = StylizeOptions(),  # noqa: B008 - frozen
    progress: Callable[[str], None] | None = None,
    *,
    context: ExampleContext | None = None,
    correspond: Correspond = find_correspondences,
    fitter: PoseFitter | None = None,
    drawings: list | None = None,
) -> StylizeResult:
    """Run stages 1 and 3–6 on a validated shot.

    Parameters
    ----------
    shot, character, clip : from :func:`drawover.shot.open_shot` (``clip`` at the shot's fps).
    camera : Camera
        From :func:`drawover.shot.resolve_camera`.
    options : StylizeOptions
    progress : callable, optional
        Called with a short label as each step starts.
    context : ExampleContext, optional
        :meth:`ExampleContext.of <drawover.stylize.example.ExampleContext.of>` of this shot, when the caller keeps
        one (with ``options`` resolved; ``options`` is then not read).
    correspond, fitter : callable, optional
        Stage 2 and the pose fit as :func:`~drawover.stylize.example.solve_example` and
        :func:`~drawover.stylize.example_pose.edited_clip` take them (the editor passes its caches).
    drawings : list of (Drawing or None, tuple), optional
        Each example's :func:`~drawover.stylize.example.example_drawing`, when already loaded.

    Returns
    -------
    StylizeResult
    """
    say = progress or (lambda _label: None)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    say("motion edit")
    fits: dict = {}
    edited = edited_clip(shot, character, clip, fits, fitter)
    timings["motion_edit"] = time.perf_counter() - t0

    ctx = context or ExampleContext.of(shot, character, camera, options)
    examples: tuple[Example, ...] = shot.examples
    K = len(examples)
    alpha = example_weights(edited.n_frames, [(e.frame, e.before, e.after) for e in examples])
    offsets = np.zeros((K, character.mesh.n_vertices, 3))
    G_te, base_bind = example_frames(character, edited, [e.frame for e in examples])
    te_frames = np.array([e.frame for e in examples], dtype=np.int64)
    # examples whose range covers another's frame must be solved against each other
    overlapping = K > 1 and np.any((alpha[te_frames] > 0).sum(axis=1) > 1)
    passes = ctx.options.overlap_iterations if overlapping else 1
    timings.update(correspond=0.0, warp=0.0, interpret_propagate=0.0)
    solved: list = [None] * K
    t_draw = time.perf_counter()
    if drawings is None:
        drawings = [example_drawing(shot, k, (camera.width, camera.height)) for k in range(K)]
    timings["drawings"] = time.perf_counter() - t_draw
    for it in range(passes):
        for k, ex in enumerate(examples):
            say(f"example {k + 1}/{K} (frame {ex.frame})" + (f", pass {it + 1}/{passes}" if passes > 1 else ""))
            others = alpha[ex.frame].copy()
            others[k] = 0.0
            bind = base_bind[k] + np.einsum("k,kvc->vc", others, offsets)
            solved[k] = solve_example(ctx, shot, k, G_te[k], bind, drawings[k], correspond=correspond,
                                      pose_fit=pose_fit_report(fits.get(k)))  # fmt: skip
            offsets[k] = solved[k].offsets
            for name, sec in solved[k].seconds.items():
                timings[name] += sec
    reports = [s.report for s in solved]
    if overlapping:  # report what each example frame finally shows, with every example applied
        reports = [_final_report(character, camera, G_te[k], base_bind[k], offsets, alpha[ex.frame], ex, s.report,
                                 s.found)
                   for k, (ex, s) in enumerate(zip(examples, solved, strict=True))]  # fmt: skip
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
        correspondences=tuple(s.correspondence for s in solved),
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
