"""One example's warp at its own frame (stages 3 and 4 for one example), with the per-part guard.

:func:`drawover.stylize.pipeline.stylize` and the editor's preview
(:func:`drawover.editor.preview.preview_offsets`) both call :func:`guarded_warp`: the correspondences and the
example's given pairs are warped (zero-disparity support on the lines no correspondence covers, the
multi-layer warp, the image-plane interpretation), and where that moves a part's lines away from the drawing
the part's traced pairs are dropped and the example warped again (:mod:`drawover.stylize.guard`).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from drawover.io.drawing import Drawing
from drawover.rig.character import Character
from drawover.shot.model import Anchor
from drawover.stylize.correspond import Correspondences, anchor_mesh_points, ink_centres, interpolate_mesh_points
from drawover.stylize.guard import frame_lines, guard_example
from drawover.stylize.interpret import disparity_to_world
from drawover.stylize.layered_warp import fit_layers
from drawover.stylize.options import StylizeOptions
from drawover.view.camera import Camera
from drawover.view.lines import LineSet
from drawover.view.render import FrameRender

__all__ = ["ExampleWarp", "MeshPoints", "guarded_warp", "mesh_points", "support_points", "warp_example"]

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
        from drawover.view.render import RenderStyle, render_buffers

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


@dataclass(frozen=True, eq=False)
class ExampleWarp:
    """What the warp of one example at its frame ``te`` made.

    Attributes
    ----------
    points : (vertex (N, 3) int64, bary (N, 3) float64)
        The correspondences' mesh points, then the given pairs'.
    r : (N, 2) float64
        Where they are drawn at ``te`` (projection plus ``lift``), pixels. Pairs with ``r`` or ``x`` outside the
        image are recorded but not warped to.
    x : (N, 2) float64
        Their drawing positions, pixels.
    lift : (N, 2) float64
        Image offset of a line point drawn off its flat face (a refined silhouette), pixels; 0 elsewhere.
    support : int
        Zero-disparity support points used.
    disp : (V, 2) float64
        Pixel disparity of every vertex at ``te`` (zero behind the camera, and without correspondences).
    offsets : (V, 3) float64
        World offset ``M(te, v)`` of every vertex: its projection moves by ``disp``.
    seconds : dict of str to float
        ``"support"`` and ``"warp"`` (the layers' fit and evaluation), ``"interpret"``.
    """

    points: tuple[np.ndarray, np.ndarray]
    r: np.ndarray
    x: np.ndarray
    lift: np.ndarray
    support: int
    disp: np.ndarray
    offsets: np.ndarray
    seconds: dict = field(default_factory=dict)


def warp_example(camera: Camera, character: Character, V_te: np.ndarray, found: Correspondences,
                 given: Sequence[Anchor], weights: np.ndarray, fr: FrameRender, weld: np.ndarray, topology,
                 layers: str = "layered", options: StylizeOptions = StylizeOptions()) -> ExampleWarp:  # noqa: B008  # fmt: skip
    """Warp one example's frame onto its correspondences and given pairs.

    Parameters
    ----------
    camera, character
    V_te : (V, 3) float
        The shown (pose-edited) mesh at ``te``.
    found : Correspondences
        Stage 2's result (anchors, traced pairs).
    given : sequence of Anchor
        The example's own dense ``pairs``, used as given.
    weights : (V, B) float
        Dense skin weights.
    fr : FrameRender
        The render of ``V_te``: its visible lines (support points) and chains (lifted or not). Anything with
        ``lines`` and ``chains`` does.
    weld, topology
        Of the character's mesh.
    layers : {"layered", "single"}
    options : StylizeOptions

    Returns
    -------
    ExampleWarp
    """
    t0 = time.perf_counter()
    size = (camera.width, camera.height)
    options = options.resolved(*size)
    pv, pb = anchor_mesh_points(list(given))
    points = (np.concatenate([found.vertex, pv]), np.concatenate([found.bary, pb]))
    r = camera.project(mesh_points(points, V_te))[0]
    # a line point is where its line was drawn (a refined silhouette lies on the smooth patch, off its support on
    # the flat face): the warp moves that position, and the offset travels with the point
    lift = np.zeros_like(r)
    if getattr(fr.chains, "lift", None) is not None:
        n = len(found)
        lift[:n] = np.where(np.isfinite(found.mesh_xy), found.mesh_xy - r[:n], 0.0)
    r = r + lift
    x = np.concatenate([found.xy, np.array([c.xy for c in given], dtype=np.float64).reshape(-1, 2)])
    s_xy, s_w = support_points(camera, character, V_te, weights, np.concatenate([r, x]), options.support_radius_px,
                               options.support_spacing_px, weld, topology, lines=fr.lines)  # fmt: skip
    t1 = time.perf_counter()
    p, depth = camera.project(V_te)
    disp = np.zeros_like(p)
    # a pair whose mesh point the edited pose puts outside the picture (a character drawn at the frame's edge)
    # cannot be warped there: it is left out of the fit, and kept in the record
    box = np.array(size, dtype=np.float64)
    inside = np.all((r >= 0.0) & (r <= box) & (x >= 0.0) & (x <= box), axis=1)
    if inside.any():
        used = (points[0][inside], points[1][inside])
        warp = fit_layers(r[inside], x[inside], mesh_points(used, weights), size, s_xy, s_w, mode=layers,
                          finest_spacing=options.finest_spacing_px,
                          coarsest_spacing=options.coarsest_spacing_px,
                          base_spacing=options.base_spacing_px or None)  # fmt: skip
        disp = warp.disparity(p, weights)
        disp[depth <= 0] = 0.0
    t2 = time.perf_counter()
    M = disparity_to_world(camera, V_te, disp)
    seconds = {"support": t1 - t0, "warp": t2 - t1, "interpret": time.perf_counter() - t2}
    return ExampleWarp(points, r, x, lift, int(len(s_xy)), disp, M, seconds)


def guarded_warp(camera: Camera, character: Character, V_te: np.ndarray, found: Correspondences,
                 given: Sequence[Anchor], drawing: Drawing | None, weights: np.ndarray, fr: FrameRender,
                 weld: np.ndarray, topology, layers: str = "layered",
                 options: StylizeOptions = StylizeOptions()) -> tuple[Correspondences, ExampleWarp, dict | None]:  # noqa: B008  # fmt: skip
    """:func:`warp_example`, then the per-part guard (:func:`~drawover.stylize.guard.guard_example`) against
    ``drawing`` (none: no guard). Parameters as :func:`warp_example`'s; returns the correspondences used (the
    dropped parts' traced pairs left out), their warp and report.json's ``guard`` entry (None: not judged)."""

    def warp(f: Correspondences) -> ExampleWarp:
        return warp_example(camera, character, V_te, f, given, weights, fr, weld, topology, layers, options)

    if drawing is None or not options.guard.enabled:
        return found, warp(found), None

    names = [character.skeleton.names[int(n)] for n in character.mesh.bone_node]
    return guard_example(found, warp, frame_lines(fr), ink_centres(drawing), weights, names, options.guard)
