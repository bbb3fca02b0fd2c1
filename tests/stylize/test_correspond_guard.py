"""Correspondences never worse than none (issue 12): bridge rejection and the per-part guard.

Synthetic controls (no assets): a drawing of known strokes with gaps of known length.

- A traced path that cuts across a filled region off the ink (a *bridge*) is one
  (:func:`~drawover.stylize.ink_gaps.bridge_stretches`), whether the cut is longer than the drawing's gaps or
  shorter but away from the line's course; a path along the ink across a gap of the drawing's own size is not.
- The tracer itself (``correspond._drawing_curve``), between two anchors on a line whose bump was left out of
  the drawing, takes the short cut across the bump's base; it is rejected now, and was used before (the old
  checks alone pass it), while the same line drawn with gaps of the drawing's own size is still used.
- The guard's pure functions: per-part distances, which parts are worse, dropping a part's traced pairs but never
  an anchor.

Ground-truth cases (CesiumMan, the Quaternius Knight and PlatformerCharacter with a leg bent back by 60°; the
true pose given, no image-plane change; messy drawings: 1–3 px wobble, 10–20 % gaps, hatching): the stylized
frame's visible lines at te, with 4 anchors (:func:`~drawover.demo.ground_truth.drawing_anchors`) and with
``anchors: "auto"``, lie within 1.5 px mean symmetric chamfer of the drawing's true stroke centre lines and never
more than 0.2 px farther than the pose-edited (unwarped) lines. A negative control of the guard: a part's traced
pairs moved 12 px off its line (what a bridge does) are found and dropped, and the frame is then no worse than the
unwarped lines.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial import cKDTree
from skimage.morphology import skeletonize

from drawover.io.drawing import Drawing, ink_from_rgba
from drawover.stylize.correspond import Correspondences, CorrespondOptions, CurveFit, InkCentres, _drawing_curve
from drawover.stylize.guard import GuardOptions, PartDistances, drop_parts, part_distances, worse_parts
from drawover.stylize.ink_gaps import bridge_stretches, gap_bound_px, off_ink_stretches, stroke_gaps
from drawover.view.lines import draw_lines

SHAPE = (240, 480)
WIDTH = 3.0
GAP = 8.0
CHAMFER_PX = 1.5
SLACK_PX = 0.2


def _polyline(*pts, step=0.5):
    """Points every ``step`` px along the polyline through ``pts``. ``-> (N, 2)``."""
    p = np.asarray(pts, dtype=np.float64)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
    u = np.linspace(0.0, s[-1], int(np.ceil(s[-1] / step)) + 1)
    return np.stack([np.interp(u, s, p[:, 0]), np.interp(u, s, p[:, 1])], axis=1)


def _drawing(strokes, gaps=()):
    """Ink of ``strokes`` (each an (N, 2) dense polyline) with no ink over the x ranges ``gaps`` (the round caps
    end there, as :func:`~drawover.demo.drawing.synthetic_drawing` draws its gaps); ``-> Drawing``."""
    segs = []
    pad = 0.5 * WIDTH + 0.5
    for xy in strokes:
        keep = np.ones(len(xy), bool)
        for x0, x1 in gaps:
            keep &= ~((xy[:, 0] > x0 - pad) & (xy[:, 0] < x1 + pad))
        run = np.flatnonzero(keep[:-1] & keep[1:])
        segs.append(np.stack([xy[run], xy[run + 1]], axis=1))
    cov = draw_lines(np.concatenate(segs), SHAPE, WIDTH)
    rgb = np.repeat(np.round((1.0 - 0.9 * cov[..., None]) * 255).astype(np.uint8), 3, axis=2)
    ink, th = ink_from_rgba(rgb)
    rgba = np.dstack([rgb, np.full(SHAPE, 255, np.uint8)])
    return Drawing(Path("synthetic.png"), rgba, ink, ink >= 0.5, skeletonize(ink >= 0.5), th, SHAPE[::-1])


def _stretches(drawing, path, guide):
    """Off-ink stretches of a path (samples every 0.5 px) judged against a guide polyline."""
    d_ink = ndimage.distance_transform_edt(~drawing.mask)
    r = np.clip((path[:, 1] - 0.5).round().astype(int), 0, SHAPE[0] - 1)
    c = np.clip((path[:, 0] - 0.5).round().astype(int), 0, SHAPE[1] - 1)
    return off_ink_stretches(path, d_ink[r, c] > 1.0, cKDTree(guide).query(path)[0])


# --------------------------------------------------------------------------------------------------
# bridges
# --------------------------------------------------------------------------------------------------

# two "feet": capsules 30 px (wide) and 18 px (narrow) high, outlines open at the left, gaps of FEET_GAP px
FEET_GAP = 12.0
WIDE = (40.0, 70.0)
NARROW = (150.0, 168.0)
GAPS = [(120.0, 120.0 + FEET_GAP), (200.0, 200.0 + FEET_GAP), (300.0, 300.0 + FEET_GAP)]


def _capsule(y0, y1):
    """Top side left to right, the round end, the bottom side back: ``-> (N, 2)``."""
    r, cy = 0.5 * (y1 - y0), 0.5 * (y0 + y1)
    a = np.linspace(-np.pi / 2, np.pi / 2, 60)
    cap = np.stack([400.0 + r * np.cos(a), cy + r * np.sin(a)], axis=1)
    return np.concatenate([_polyline((60.0, y0), (400.0, y0)), cap, _polyline((400.0, y1), (60.0, y1))])


@pytest.fixture(scope="module")
def feet():
    strokes = [_capsule(*WIDE), _capsule(*NARROW)]
    return _drawing(strokes, GAPS), strokes


def test_the_drawings_own_gaps_are_measured(feet):
    drawing, _ = feet
    _, g = stroke_gaps(drawing)
    # 3 gaps on each of the four sides; measured between the ink's ends (round caps: the gap itself)
    assert len(g) >= 8, g
    assert abs(np.median(g) - FEET_GAP) <= 1.0, g
    assert FEET_GAP <= gap_bound_px(g) <= 1.25 * FEET_GAP + 1.0


def test_a_cut_across_a_filled_region_is_a_bridge_and_a_gap_is_not(feet):
    drawing, (wide, narrow) = feet
    bound = gap_bound_px(stroke_gaps(drawing)[1])
    for (y0, y1), guide in ((WIDE, wide), (NARROW, narrow)):
        # along the top side through all three gaps: each stretch is a gap of the drawing's own size (off the ink
        # is more than 1 px from it: about a pixel less)
        along = _polyline((70.0, y0), (390.0, y0))
        L, e = _stretches(drawing, along, guide)
        assert len(L) == 3 and np.all(np.abs(L - (FEET_GAP - 1.0)) <= 1.5), L
        assert not bridge_stretches(L, e, bound).any()
        # along the top, straight down across the inside at x = 250, back along the bottom
        cut = _polyline((70.0, y0), (250.0, y0), (250.0, y1), (70.0, y1))
        L, e = _stretches(drawing, cut, guide)
        worst = int(np.argmax(L))
        assert abs(L[worst] - (y1 - y0 - WIDTH - 1.0)) <= 1.5 and e[worst] >= 0.3 * (y1 - y0), (L, e)
        assert bridge_stretches(L, e, bound)[worst]
        # the wide foot's cut is longer than any gap; the narrow one's is not, it is caught leaving the line
        assert (L[worst] > bound) == (guide is wide), (L[worst], bound)


# a line with a bump (a toe, a nose) between two anchors far apart: winding 1.06, nothing odd for the old checks
BUMP_C, BUMP_R = np.array([210.0, 120.0]), 10.0


def _bump_line():
    a = np.linspace(np.pi, 2 * np.pi, 40)  # over the top (y down)
    bump = BUMP_C + BUMP_R * np.stack([np.cos(a), np.sin(a)], axis=1)
    return np.concatenate([_polyline((60.0, 120.0), (200.0, 120.0)), bump, _polyline((220.0, 120.0), (400.0, 120.0))])


def _trace(drawing, mxy, options=CorrespondOptions()):  # noqa: B008 - frozen
    gap_px = gap_bound_px(stroke_gaps(drawing)[1], limits_px=options.max_off_ink_run_px)
    mv, mb = np.zeros((len(mxy), 3), np.int64), np.tile([1.0, 0.0, 0.0], (len(mxy), 1))
    fit, *_ = _drawing_curve(0, (0, 1), mv, mb, mxy, mxy[0], mxy[-1], drawing, options, gap_px)
    return fit


def test_the_tracer_rejects_a_cut_across_a_part_the_drawing_left_out():
    line = _bump_line()
    own_gaps = [(100.0, 100.0 + GAP), (300.0, 300.0 + GAP), (350.0, 350.0 + GAP)]
    # the bump's ink missing (and gaps elsewhere): the path cuts straight across its base
    no_bump = _drawing([line], own_gaps + [(BUMP_C[0] - BUMP_R - 1.0, BUMP_C[0] + BUMP_R + 1.0)])
    fit = _trace(no_bump, line)
    assert not fit.used and fit.off_ink_run_px >= 2 * BUMP_R - 2.0, fit
    old = CorrespondOptions(max_off_ink_run_px=(1e9, 1e9), cut_across_px=1e9)
    assert _trace(no_bump, line, old).used  # the old checks (coverage, shape, length, ink distance) pass it
    # the same line drawn, with gaps of the drawing's own size (one on the bump): traced and used
    drawn = _drawing([line], own_gaps + [(BUMP_C[0] - 3.0, BUMP_C[0] + 3.0)])
    fit = _trace(drawn, line)
    assert fit.used and fit.pairs > 50 and fit.off_ink_run_px <= GAP + 3.0, fit


# --------------------------------------------------------------------------------------------------
# the guard's pure functions
# --------------------------------------------------------------------------------------------------


def test_part_distances_are_length_weighted_and_capped():
    pts = np.stack([np.arange(0.0, 100.0, 0.5), np.zeros(200)], axis=1)  # ink along the x axis
    ink = InkCentres(pts, np.tile([1.0, 0.0], (200, 1)), np.ones(200), np.zeros(200, np.int64), 1)
    xy = np.array([[10.0, 1.0], [20.0, 3.0], [30.0, 50.0], [40.0, 2.0]])
    d = part_distances(xy, np.array([1.0, 3.0, 1.0, 1.0]), np.array([0, 0, 1, 1]), ink, 3, cap_px=12.0)
    assert np.allclose(d.length_px, [4.0, 2.0, 0.0])
    assert np.allclose(d.mean_px[:2], [(1 + 9) / 4, (12 + 2) / 2]) and np.isnan(d.mean_px[2])


def test_worse_parts_need_line_pairs_and_a_margin():
    o = GuardOptions(tolerance_px=0.1, min_line_px=20.0)
    posed = PartDistances(np.array([50.0, 50.0, 10.0, 50.0]), np.array([1.0, 1.0, 1.0, 1.0]))
    styl = PartDistances(np.array([50.0, 50.0, 10.0, 50.0]), np.array([1.05, 2.0, 3.0, 2.0]))
    assert worse_parts(posed, styl, np.array([True, True, True, False]), o).tolist() == [False, True, False, False]


def test_dropping_a_part_keeps_the_anchors_and_the_other_parts():
    n = 8
    corr = Correspondences(
        vertex=np.zeros((n, 3), np.int64), bary=np.tile([1.0, 0, 0], (n, 1)), xy=np.zeros((n, 2)),
        mesh_xy=np.zeros((n, 2)), curve=np.array([-1, -1, 0, 0, 0, 1, 1, 1]), anchor=np.array([0, 1] + [-1] * 6),
        curves=tuple(CurveFit(i, (0, 1), 3, True, 1.0, 1.0, 1.0, 0, 0, 0, 0, np.zeros((0, 2)), np.zeros((0, 2)))
                     for i in range(2)))  # fmt: skip
    part = np.array([2, 2, 2, 0, 2, 1, 2, 1])  # the anchors are on part 2 too
    out = drop_parts(corr, part, np.array([False, False, True]))
    assert out.anchor.tolist() == [0, 1, -1, -1, -1] and out.curve.tolist() == [-1, -1, 0, 1, 1]
    assert [c.pairs for c in out.curves] == [1, 2]


# --------------------------------------------------------------------------------------------------
# ground-truth cases
# --------------------------------------------------------------------------------------------------


def _deg(x, y, z):
    return tuple(float(np.radians(a)) for a in (x, y, z))


# name: (asset, clip, true pose offset (a leg bent back), drawing seed, style); seeds new with this test
CASES = {
    "CesiumMan": ("CesiumMan/CesiumMan.glb", 0, {"leg_joint_R_2": _deg(-60, 0, 0)}, 41,
                  dict(wobble_px=2.0, gap_fraction=0.15, extra_strokes=12)),
    "Knight": ("Quaternius_Knight/KnightCharacter.glb", "HumanArmature|Walking", {"LowerLeg.R": _deg(60, 0, 0)}, 42,
               dict(wobble_px=3.0, gap_fraction=0.2, extra_strokes=12)),
    "PlatformerCharacter": ("Quaternius_PlatformerCharacter/Character.glb", "CharacterArmature|Walk",
                            {"LowerLeg.L": _deg(60, 0, 0)}, 43,
                            dict(wobble_px=1.0, gap_fraction=0.1, extra_strokes=20)),
}  # fmt: skip


@dataclasses.dataclass
class Case:
    name: str
    character: object
    clip: object
    camera: object
    case: object
    drawing: object
    png: Path
    te: int
    weld: np.ndarray
    runs: dict = dataclasses.field(default_factory=dict)


@pytest.fixture(scope="module", params=list(CASES))
def gt(request, assets, tmp_path_factory) -> Case:
    from drawover.demo.drawing import DrawingStyle
    from drawover.demo.ground_truth import case_drawing, make_case
    from drawover.geometry.mesh import weld_by_position
    from drawover.io.load import load_character
    from drawover.view.sequence import clip_camera

    rel, clip_id, joints, seed, style = CASES[request.param]
    c = load_character(assets / rel)
    for j in joints:
        assert j in c.skeleton.names, f"{request.param}: no joint {j}"
    clip = c.clip(clip_id, 24)
    te = clip.n_frames // 2
    cam = clip_camera(c, clip, "auto", 640, 480)
    case = make_case(c, clip, cam, te, 8, 10, joints, field=lambda p: np.zeros_like(p))  # the true pose, no change
    d = case_drawing(c, case, seed=seed, style=DrawingStyle(**style))
    png = d.write(tmp_path_factory.mktemp(f"guard_{request.param}"), f"f{te:04d}")["png"]
    return Case(request.param, c, clip, cam, case, d, png, te, weld_by_position(c.mesh.positions))


def _chamfer(s: Case, V: np.ndarray) -> float:
    from drawover.stylize.chamfer import chamfer, segment_points, visible_line_segments

    lines = segment_points(visible_line_segments(s.camera, V, s.character.mesh.faces, weld=s.weld))
    return chamfer(lines, s.drawing.line_points()).symmetric


def _part_to_truth(s: Case, V: np.ndarray, weights: np.ndarray, bone: int) -> float:
    """Mean distance from the visible line points of one part (dominant skin bone) of the frame ``V`` to the
    drawing's true stroke centre lines, pixels."""
    from drawover.stylize.guard import frame_lines, point_parts
    from drawover.view.render import RenderStyle, render_buffers

    mesh = s.character.mesh
    fr = render_buffers(s.camera, V, mesh.faces, mesh.colors, RenderStyle(lines_only=True), weld=s.weld)
    xy, length, vertex, bary = frame_lines(fr)
    mine = point_parts(vertex, bary, weights) == bone
    d = cKDTree(s.drawing.line_points()).query(xy[mine])[0]
    return float(np.sum(d * length[mine]) / np.sum(length[mine]))


def _stylize(s: Case, anchors, guard: bool = True):
    from drawover.demo.ground_truth import anchored_shot
    from drawover.stylize.pipeline import StylizeOptions, stylize

    shot = anchored_shot(s.case, s.png, ())
    shot = dataclasses.replace(shot, examples=(dataclasses.replace(shot.examples[0], anchors=anchors),))
    return stylize(shot, s.character, s.clip, s.camera, StylizeOptions(guard=GuardOptions(enabled=guard)))


@pytest.mark.parametrize("mode", ["4 anchors", "auto"])
def test_the_stylized_lines_are_never_worse_than_the_unedited_ones(gt, mode):
    from drawover.demo.ground_truth import case_frames, drawing_anchors
    from drawover.stylize.pipeline import stylized_vertices

    s = gt
    anchors = tuple(drawing_anchors(s.character, s.case, s.drawing, 4)) if mode == "4 anchors" else "auto"
    assert anchors == "auto" or len(anchors) == 4
    res = _stylize(s, anchors)
    unedited = _chamfer(s, case_frames(s.character, s.case)[0])
    final = _chamfer(s, stylized_vertices(s.character, res, [s.te])[0])
    rep = res.reports[0]
    print(f"\n[{s.name} {mode}] chamfer unedited {unedited:.3f} px, stylized {final:.3f} px; {rep.traced_pairs} "
          f"pairs; guard {rep.guard}")  # fmt: skip
    assert rep.traced_pairs >= 200 and rep.guard is not None
    assert final <= CHAMFER_PX, f"{s.name} {mode}: stylized {final:.3f} px"
    assert final <= unedited + SLACK_PX, f"{s.name} {mode}: stylized {final:.3f} px, unedited {unedited:.3f} px"


def test_the_guard_drops_a_part_whose_pairs_moved_its_lines_off_the_drawing(gt):
    """Negative control: a part's traced pairs moved 12 px off (across the part, as a bridge pairs them)."""
    from drawover.demo.ground_truth import case_frames
    from drawover.io.drawing import load_drawing
    from drawover.stylize.example_warp import guarded_warp
    from drawover.stylize.guard import pair_parts
    from drawover.stylize.pipeline import StylizeOptions
    from drawover.view.lines import line_topology
    from drawover.view.render import RenderStyle, render_buffers

    s = gt
    c, cam = s.character, s.camera
    found = _stylize(s, "auto", guard=False).correspondences[0].correspondences
    weights = c.mesh.dense_weights()
    names = [c.skeleton.names[int(n)] for n in c.mesh.bone_node]
    part = pair_parts(found, weights)
    # the bent leg's lower part: of the bones at or below the bent joint, the one with the most traced pairs
    bent = c.skeleton.names.index(next(iter(CASES[s.name][2])))
    below = np.zeros(len(c.skeleton.names), bool)
    below[bent] = True
    for j in range(bent + 1, len(below)):  # parents come first
        below[j] |= below[c.skeleton.parents[j]] if c.skeleton.parents[j] >= 0 else False
    n = np.bincount(part[found.curve >= 0], minlength=len(names)) * below[c.mesh.bone_node]
    leg = int(np.argmax(n))
    mine = (part == leg) & (found.curve >= 0)
    assert mine.sum() >= 10, f"{s.name}: {mine.sum()} pairs on {names[leg]}"
    shift = np.array([[12.0, 0.0]]) * mine[:, None]
    bad = dataclasses.replace(found, xy=found.xy + shift)
    V_te = case_frames(c, s.case)[0]
    topo = line_topology(c.mesh.positions, c.mesh.faces, s.weld)
    fr = render_buffers(cam, V_te, c.mesh.faces, c.mesh.colors, RenderStyle(), weld=s.weld, topology=topo)
    drawing = load_drawing(s.png, (cam.width, cam.height))
    args = (cam, c, V_te, bad, (), drawing, weights, fr, s.weld, topo)
    _, unguarded, none = guarded_warp(*args, options=StylizeOptions(guard=GuardOptions(enabled=False)))
    kept, guarded, report = guarded_warp(*args)
    frames = [V_te + M for M in (0.0, unguarded.offsets, guarded.offsets)]
    unedited, worse, final = (_chamfer(s, V) for V in frames)
    leg_unedited, leg_worse, leg_final = (_part_to_truth(s, V, weights, leg) for V in frames)
    print(f"\n[{s.name} {names[leg]} pairs moved 12 px] chamfer unedited {unedited:.3f}, unguarded {worse:.3f}, "
          f"guarded {final:.3f} px; that part's lines to the truth {leg_unedited:.2f}, {leg_worse:.2f}, "
          f"{leg_final:.2f} px; {report}")  # fmt: skip
    assert none is None and report["kept"]
    d = next(d for d in report["dropped"] if d["part"] == names[leg])
    assert d["stylized_px"] > d["posed_px"] + 1.0  # the control bites: those pairs moved the part's lines off
    assert d["rewarped_px"] <= d["posed_px"] + SLACK_PX
    assert not ((pair_parts(kept, weights) == leg) & (kept.curve >= 0)).any()
    assert (kept.anchor >= 0).sum() == (found.anchor >= 0).sum()
    assert any(w.kind == "pairs_dropped" for w in kept.warnings)
    assert leg_worse > leg_final + 1.0 and leg_final <= leg_unedited + SLACK_PX, (leg_unedited, leg_worse, leg_final)
    assert final <= worse and final <= unedited + SLACK_PX, (unedited, worse, final)
