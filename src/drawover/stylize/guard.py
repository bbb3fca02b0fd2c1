"""The per-part guard: correspondences never worse than none (issue 12).

After an example's warp, the pose-edited (unwarped) frame's visible line points are followed through the warp
(each moves by its mesh point's disparity) and compared with where they were, part by part: a *part* is a skin
bone's region, the line points whose dominant skin weight is that bone. Where a part's warped lines end farther
from the drawing's ink than they were, its correspondences made it worse — a curve traced across the body,
strokes matched to the wrong line — and the traced pairs of that part are dropped; the example is then warped
once more, and that second warp is kept where it leaves the lines as a whole no farther from the ink (the
anchors the user placed and the pairs a shot gives are always kept). :func:`guard_example` does that with the
warp it is handed; the rest are pure functions of arrays.

Distances are from line points to the nearest point of the ink's centre line
(:func:`~drawover.stylize.correspond.ink_centres`), capped at ``GuardOptions.cap_px`` (a part with no ink near
it counts the cap, warped or not), averaged over the part's visible lines weighted by length, pixels. The same
points of the mesh are measured before and after: lines that the warp merely uncovers or hides do not count.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drawover.stylize.correspond import Correspondences, InkCentres, SnapWarning, _subset

__all__ = ["GuardOptions", "PartDistances", "drop_parts", "frame_lines", "guard_example", "mean_distance",
           "pair_parts", "part_distances", "point_parts", "worse_parts"]  # fmt: skip


@dataclass(frozen=True)
class GuardOptions:
    """Knobs of the per-part guard.

    Attributes
    ----------
    enabled : bool
    tolerance_px : float
        A part is worse when its stylized lines are more than this much farther from the ink (mean) than its
        pose-edited lines.
    min_line_px : float
        Parts with less visible line than this are not judged: too few points to say.
    cap_px : float
        Distances to the ink are capped here (the first, widest snapping radius of the correspondence).
    """

    enabled: bool = True
    tolerance_px: float = 0.1
    min_line_px: float = 20.0
    cap_px: float = 12.0


@dataclass(frozen=True)
class PartDistances:
    """How far each part's visible lines are from the ink.

    Attributes
    ----------
    length_px : (B,) float64
        Visible line length of each bone's part, pixels.
    mean_px : (B,) float64
        Its length-weighted mean distance to the ink (capped), pixels; nan where the part shows no line.
    """

    length_px: np.ndarray
    mean_px: np.ndarray


def frame_lines(fr) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The visible lines of a rendered frame as weighted points on the mesh.

    Parameters
    ----------
    fr : FrameRender
        From :func:`~drawover.view.render.render_buffers`: its line chains, else its face-pair segments.

    Returns
    -------
    xy : (P, 2) float64
        Line points, pixels: the chain points, or each segment's midpoint.
    length : (P,) float64
        The length of line each stands for (half of each step to a neighbour on its chain; a segment's
        length), pixels.
    vertex : (P, K) int64
    bary : (P, K) float64
        Their mesh points, ``sum(bary * V[vertex])``.
    """
    ch = fr.chains
    if ch is not None:
        xy = np.asarray(ch.xy, dtype=np.float64).reshape(-1, 2)
        step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        chain_of = np.repeat(np.arange(len(ch.start) - 1), np.diff(ch.start))
        step = np.where(chain_of[1:] == chain_of[:-1], step, 0.0)
        length = 0.5 * (np.r_[0.0, step] + np.r_[step, 0.0])
        return xy, length, np.asarray(ch.vertex, np.int64), np.asarray(ch.bary, np.float64)
    lines = fr.lines
    seg = np.asarray(lines.segments, dtype=np.float64).reshape(-1, 2, 2)
    tm = np.asarray(lines.t, dtype=np.float64).reshape(-1, 2).mean(axis=1)
    return (seg.mean(axis=1), np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1), np.asarray(lines.edge, np.int64),
            np.stack([1.0 - tm, tm], axis=1))  # fmt: skip


def point_parts(vertex: np.ndarray, bary: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Dominant skin bone of mesh points ``sum(bary * V[vertex])``. ``(P, K), (P, K), (V, B) -> (P,) int64``.

    Their skin weights are interpolated with ``bary``.
    """
    w = np.einsum("pk,pkb->pb", np.asarray(bary, np.float64), np.asarray(weights)[np.asarray(vertex)])
    return np.argmax(w, axis=1).astype(np.int64) if len(w) else np.zeros(0, np.int64)


def part_distances(xy: np.ndarray, length: np.ndarray, bone: np.ndarray, centres: InkCentres, n_bones: int,
                   cap_px: float) -> PartDistances:  # fmt: skip
    """Length-weighted mean distance (capped at ``cap_px``) from each part's line points to the ink's centre line.

    ``xy (S, 2)`` pixels, ``length (S,)`` pixels (:func:`frame_lines`), ``bone (S,)`` (:func:`point_parts`);
    ``-> PartDistances`` over ``n_bones`` bones.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(centres) and len(xy):
        d = np.minimum(centres.tree.query(xy, k=1, distance_upper_bound=cap_px)[0], cap_px)
    else:
        d = np.full(len(xy), float(cap_px))
    L = np.bincount(bone, length, minlength=n_bones)
    s = np.bincount(bone, length * d, minlength=n_bones)
    with np.errstate(invalid="ignore", divide="ignore"):
        return PartDistances(L, np.where(L > 0, s / np.where(L > 0, L, 1.0), np.nan))


def worse_parts(posed: PartDistances, stylized: PartDistances, has_pairs: np.ndarray,
                options: GuardOptions) -> np.ndarray:  # fmt: skip
    """Parts whose stylized lines end farther from the ink than their pose-edited lines. ``-> (B,) bool``.

    Only parts with traced pairs (``has_pairs (B,)``) and at least ``options.min_line_px`` of visible line in both
    frames are judged.
    """
    enough = (posed.length_px >= options.min_line_px) & (stylized.length_px >= options.min_line_px)
    with np.errstate(invalid="ignore"):
        worse = stylized.mean_px > posed.mean_px + options.tolerance_px
    return enough & worse & np.asarray(has_pairs, bool)


def pair_parts(corr: Correspondences, weights: np.ndarray) -> np.ndarray:
    """Dominant bone of each correspondence's mesh point (:func:`point_parts`). ``-> (N,) int64``."""
    return point_parts(corr.vertex, corr.bary, weights)


def drop_parts(corr: Correspondences, part: np.ndarray, drop: np.ndarray) -> Correspondences:
    """``corr`` without the traced pairs (not the anchors) whose part (``part (N,)``) is in ``drop (B,) bool``.

    Curves keep their fit statistics; their ``pairs`` count what is left.
    """
    keep = (corr.anchor >= 0) | (corr.curve < 0) | ~np.asarray(drop, bool)[part]
    out = _subset(corr, keep)
    n = np.bincount(out.curve[out.curve >= 0], minlength=len(corr.curves))
    return dataclasses.replace(out, curves=tuple(dataclasses.replace(c, pairs=int(n[c.id])) for c in corr.curves))


def mean_distance(d: PartDistances) -> float:
    """Length-weighted mean over every part with line, pixels."""
    ok = d.length_px > 0
    return float(np.sum(d.mean_px[ok] * d.length_px[ok]) / max(float(d.length_px[ok].sum()), 1e-12))


def guard_example(found: Correspondences, warp: Callable, posed_lines: tuple, centres: InkCentres,
                  weights: np.ndarray, names: list[str], options: GuardOptions = GuardOptions(),  # noqa: B008 - frozen
                  ) -> tuple[Correspondences, object, dict | None]:  # fmt: skip
    """Warp an example, and warp it once more without the traced pairs of the parts the first warp made worse.

    The pose-edited frame's visible line points are followed through each warp (each moves by its mesh point's
    disparity, interpolated from the vertices'), so that both frames are judged on the same points of the mesh:
    lines that the warp merely uncovers or hides do not count. The second warp is kept only where it leaves the
    lines as a whole (every part) no farther from the ink than the first.

    Parameters
    ----------
    found : Correspondences
        The example's correspondences (anchors and traced pairs).
    warp : callable ``Correspondences -> result``
        The example's warp; ``result.disp`` is the pixel disparity ``(V, 2)`` it gives the vertices at te.
    posed_lines : tuple
        :func:`frame_lines` of the pose-edited frame: ``xy (P, 2)``, ``length (P,)``, ``vertex (P, K)``,
        ``bary (P, K)``.
    centres : InkCentres
        Of the example's drawing.
    weights : (V, B) float
        Dense skin weights.
    names : list of str
        Name of each bone, for the report.
    options : GuardOptions

    Returns
    -------
    found : Correspondences
        As given, or without the dropped parts' traced pairs (and with a ``"pairs_dropped"`` warning).
    result
        The warp's result for it.
    report : dict or None
        report.json's ``guard`` entry (parts judged, traced pairs before and after, the mean distance to the ink of
        all the lines unwarped, warped and re-warped, and each part whose pairs were dropped with the same three
        for its lines; when the re-warp was no better, ``kept`` is false, nothing is dropped and those parts are
        listed as ``rejected``); None where nothing was judged.
    """
    result = warp(found)
    if not options.enabled or found.n_pairs == 0 or len(centres) == 0:
        return found, result, None
    B = weights.shape[1]
    xy, length, vertex, bary = posed_lines
    bone = point_parts(vertex, bary, weights)

    def dist(r) -> PartDistances:
        moved = xy if r is None else xy + np.einsum("pk,pkc->pc", bary, r.disp[vertex])
        return part_distances(moved, length, bone, centres, B, options.cap_px)

    part = pair_parts(found, weights)
    traced = found.curve >= 0
    n_before = np.bincount(part[traced], minlength=B)
    posed, styl = dist(None), dist(result)
    worse = worse_parts(posed, styl, n_before > 0, options)
    r3 = lambda v: round(float(v), 3)  # noqa: E731
    report = {"parts_checked": int(np.count_nonzero((posed.length_px >= options.min_line_px) & (n_before > 0))),
              "pairs_before": int(traced.sum()), "pairs_after": int(traced.sum()), "posed_px": r3(mean_distance(posed)),
              "stylized_px": r3(mean_distance(styl)), "dropped": []}  # fmt: skip
    if not worse.any():
        return found, result, report
    kept = drop_parts(found, part, worse)
    again = warp(kept)
    after = dist(again)
    report["rewarped_px"] = r3(mean_distance(after))
    report["dropped"] = [{"part": names[b], "pairs_before": int(n_before[b]), "pairs_after": 0,
                          "posed_px": r3(posed.mean_px[b]), "stylized_px": r3(styl.mean_px[b]),
                          "rewarped_px": r3(after.mean_px[b])} for b in np.flatnonzero(worse)]  # fmt: skip
    report["kept"] = bool(mean_distance(after) <= mean_distance(styl))
    if not report["kept"]:  # the re-warp was no better: nothing was dropped after all
        report["rejected"], report["dropped"] = report["dropped"], []
        return found, result, report
    report["pairs_after"] = int(kept.n_pairs)
    msg = "; ".join(f"{d['part']}: {d['pairs_before']} pairs, lines {d['stylized_px']:.2f} px from the ink against "
                    f"{d['posed_px']:.2f} px unwarped, {d['rewarped_px']:.2f} px without them"
                    for d in report["dropped"])  # fmt: skip
    warning = SnapWarning("pairs_dropped", (), f"the traced pairs of {len(report['dropped'])} part(s) moved their "
                          f"lines away from the drawing and were left out ({msg}); add an anchor there")  # fmt: skip
    return dataclasses.replace(kept, warnings=kept.warnings + (warning,)), again, report
