"""Automatic correspondence (``anchors: "auto"``, :func:`drawover.stylize.correspond.correspond_auto`).

Ground-truth cases for the demo creature, CesiumMan, the Fox and the Quaternius Knight and PlatformerCharacter
(:func:`drawover.demo.ground_truth.make_case`: a known pose offset plus the default 12 px bulge and 6 px shear
over the upper part of the character), drawn as the end-to-end tests draw them
(:func:`~drawover.demo.ground_truth.case_drawing`: 1–6 px strokes, ±1.5 px wobble,
gaps, interior strokes) and written as a PNG. The pipeline gets the true pose and no anchors (``"auto"``), or
4 anchors (:func:`~drawover.demo.ground_truth.drawing_anchors`). Measured: the mean symmetric chamfer
(:mod:`drawover.stylize.chamfer`) between the stylized frame's visible lines and the drawing's true stroke
centrelines: ≤ 2.0 px with ``"auto"``, ≤ 1.5 px with 4 anchors. A drawing with one leg erased must get an
``"unsure"`` warning over that leg, and the leg must stay where the rendering has it (no distorted limb).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from drawover.demo.ground_truth import anchored_shot, case_frames, drawing_anchors
from drawover.geometry.mesh import weld_by_position
from drawover.io.images import write_png
from drawover.stylize.chamfer import chamfer, segment_points, visible_line_segments
from drawover.stylize.correspond import SnapWarning, correspondence_image
from drawover.stylize.pipeline import stylize, stylized_vertices
from tests.stylize._gt_cases import CREATURE_JOINTS, CaseSetup, asset, dancing_creature, draw_case

AUTO_PX = 2.0
ANCHORED_PX = 1.5
LEG = ("thigh_R", "shin_R", "foot_R")


# name: (loader, clip, example frame (None: the middle), true pose offset)
CASES = {
    "creature": (dancing_creature, 0, 30, CREATURE_JOINTS),
    "CesiumMan": (asset("CesiumMan/CesiumMan.glb"), 0, None, {"Skeleton_arm_joint_L__4_": (0.0, 0.3, 0.4)}),
    "Fox": (asset("Fox/Fox.glb"), 0, None,
            {"b_LeftUpperArm_09": (0.4, 0.0, -0.2), "b_Tail02_013": (0.0, 0.3, 0.3)}),
    "Knight": (asset("Quaternius_Knight/KnightCharacter.glb"), "HumanArmature|Walking", None,
               {"UpperArm.L": (0.0, 0.3, 0.4)}),
    "PlatformerCharacter": (asset("Quaternius_PlatformerCharacter/Character.glb"), "CharacterArmature|Walk",
                            None, {"UpperArm.L": (0.0, 0.3, 0.4)}),
}  # fmt: skip


@dataclasses.dataclass
class Setup(CaseSetup):
    folder: object


def _build(name, assets, folder) -> Setup:
    load, clip_id, te, joints = CASES[name]
    return draw_case(Setup, name, load(assets), clip_id, te, joints, folder, folder=folder)


@pytest.fixture(scope="module", params=sorted(CASES))
def setup(request, tmp_path_factory) -> Setup:
    name = request.param
    assets = None if name == "creature" else request.getfixturevalue("assets")
    return _build(name, assets, tmp_path_factory.mktemp(f"auto_{name}"))


def _shot(s: Setup, drawing_path, anchors):
    shot = anchored_shot(s.case, drawing_path, ())
    return dataclasses.replace(shot, examples=(dataclasses.replace(shot.examples[0], anchors=anchors),))


def _chamfer(s: Setup, res) -> float:
    c = s.character
    V = stylized_vertices(c, res, [s.te])[0]
    lines = segment_points(visible_line_segments(s.camera, V, c.mesh.faces, weld=weld_by_position(c.mesh.positions)))
    return chamfer(lines, s.drawing.line_points()).symmetric


def test_auto_correspondence_brings_the_frame_within_2_px_of_the_drawing(setup):
    s = setup
    res = stylize(_shot(s, s.png, "auto"), s.character, s.clip, s.camera)
    rep = res.reports[0]
    ch = _chamfer(s, res)
    unsure = [w for w in rep.warnings if w["kind"] == "unsure"]
    print(f"\n[{s.name} auto] {rep.traced_pairs} pairs, chamfer {ch:.3f} px, {len(unsure)} unsure region(s), "
          f"correspond {res.timings['correspond']:.2f} s")  # fmt: skip
    assert rep.anchors == 0 and rep.traced_pairs >= 200
    assert ch <= AUTO_PX, f"{s.name}: auto chamfer {ch:.3f} px"
    json.dumps(rep.as_dict())  # report.json-ready
    found = res.correspondences[0].correspondences
    assert np.all(found.anchor < 0) and np.all(found.curve >= 0)
    img = correspondence_image(res.correspondences[0].rendering, res.correspondences[0].drawing, found, "auto")
    assert img.shape == (480 * 2, 640 * 2, 3)


def test_four_anchors_bring_it_within_1_5_px(setup):
    s = setup
    anchors = drawing_anchors(s.character, s.case, s.drawing, 4)
    assert len(anchors) == 4
    res = stylize(_shot(s, s.png, tuple(anchors)), s.character, s.clip, s.camera)
    ch = _chamfer(s, res)
    print(f"\n[{s.name} 4 anchors] {res.reports[0].traced_pairs} pairs, chamfer {ch:.3f} px")
    assert res.reports[0].anchors == 4  # given anchors win: the anchor-based path
    assert ch <= ANCHORED_PX, f"{s.name}: 4-anchor chamfer {ch:.3f} px"


def _leg_vertices(c) -> np.ndarray:
    names = list(c.skeleton.names)
    nodes = [names.index(n) for n in LEG]
    bones = np.flatnonzero(np.isin(c.mesh.bone_node, nodes))
    return np.flatnonzero(c.mesh.dense_weights()[:, bones].sum(axis=1) > 0.5)


def test_a_missing_leg_is_reported_unsure_and_not_distorted(tmp_path):
    s = _build("creature", None, tmp_path)
    c, cam, d = s.character, s.camera, s.drawing
    leg = _leg_vertices(c)
    V_te, V_true = case_frames(c, s.case)
    # erase the ink of every stroke sample whose true mesh point is on the leg
    on_leg = np.isin(d.vertex, leg).mean(axis=1) > 0.5
    from scipy.spatial import cKDTree

    H, W = d.shape
    yy, xx = np.mgrid[0:H, 0:W]
    px = np.stack([xx.ravel() + 0.5, yy.ravel() + 0.5], axis=1)
    dl, _ = cKDTree(d.xy[on_leg]).query(px, distance_upper_bound=6.0)
    do, _ = cKDTree(d.xy[~on_leg]).query(px, distance_upper_bound=6.0)
    erase = (np.isfinite(dl) & (dl < do)).reshape(H, W)
    rgb = d.rgb.copy()
    rgb[erase] = 255
    path = tmp_path / "no_leg.png"
    write_png(path, rgb)
    res = stylize(_shot(s, path, "auto"), c, s.clip, cam)
    found = res.correspondences[0].correspondences
    unsure = [w for w in found.warnings if w.kind == "unsure"]
    leg_xy = cam.project(V_te[leg])[0]
    lo, hi = leg_xy.min(axis=0), leg_xy.max(axis=0)

    def overlaps(w: SnapWarning) -> bool:
        x0, y0, x1, y1 = w.bbox
        return x0 <= hi[0] and lo[0] <= x1 and y0 <= hi[1] and lo[1] <= y1

    print(f"\n[missing leg] {len(unsure)} unsure: " + "; ".join(w.message.split(": ", 2)[-1][:90] for w in unsure))
    assert any(overlaps(w) and w.distance_px >= 40 for w in unsure), "no unsure region over the erased leg"
    assert any(w["kind"] == "unsure" and "bbox" in w for w in res.reports[0].warnings)
    # no pair pulls the leg's lines onto other ink
    V = stylized_vertices(c, res, [s.te])[0]
    moved = np.linalg.norm(cam.project(V[leg])[0] - leg_xy, axis=1)
    print(f"[missing leg] leg vertices moved: mean {moved.mean():.2f}, p95 {np.percentile(moved, 95):.2f}, "
          f"max {moved.max():.2f} px")  # fmt: skip
    assert np.percentile(moved, 95) <= 3.0 and moved.mean() <= 1.5


def _line_drawing(segments, shape=(200, 300)):
    from pathlib import Path

    from skimage.morphology import skeletonize

    from drawover.io.drawing import Drawing, ink_from_rgba
    from drawover.view.lines import draw_lines

    H, W = shape
    cov = draw_lines(np.asarray(segments, float), (H, W), 2.0)
    rgb = np.repeat(np.round((1.0 - 0.9 * cov[..., None]) * 255).astype(np.uint8), 3, axis=2)
    ink, th = ink_from_rgba(rgb)
    mask = ink >= 0.5
    return Drawing(Path("t.png"), np.dstack([rgb, np.full((H, W), 255, np.uint8)]), ink, mask, skeletonize(mask), th,
                   (W, H))  # fmt: skip


def test_two_strokes_competing_for_one_line_are_reported_unsure():
    from drawover.stylize.correspond import LineChains, correspond_auto

    x = np.arange(40.0, 260.0, 0.5)
    P = len(x)
    xy, bary = np.stack([x, np.full(P, 100.0)], 1), np.tile([1.0, 0.0, 0.0], (P, 1))
    chains = LineChains(xy, np.ones(P), np.zeros((P, 3), np.int64), bary, np.array([0, P]), np.array([False]),
                        np.zeros(1, np.int8))  # fmt: skip
    single = correspond_auto(chains, _line_drawing([[[40, 101], [260, 101]]]))
    assert single.n_pairs >= 60 and not single.warnings
    assert np.abs(single.xy[:, 1] - 101.0).max() < 0.6
    double = correspond_auto(chains, _line_drawing([[[40, 97.5], [260, 97.5]], [[40, 102.5], [260, 102.5]]]))
    unsure = [w for w in double.warnings if w.kind == "unsure"]
    assert unsure and "compete" in unsure[0].message and unsure[0].chains == (0,)
    x0, y0, x1, y1 = unsure[0].bbox
    assert 40 <= x0 < x1 <= 260 and y0 == pytest.approx(100.0) and y1 == pytest.approx(100.0)
