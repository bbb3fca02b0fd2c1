"""Semi-automatic correspondence end to end: a synthetic drawing with a known answer, a few anchors, no pairs.

For the demo creature, CesiumMan and the Fox, a ground-truth case (:mod:`drawover.demo.ground_truth`: a
known pose offset and a known image-plane displacement) is drawn as an animator would
(:func:`drawover.demo.drawing.synthetic_drawing`: 1–6 px strokes, ±1.5 px wobble, 10 % of every stroke
erased in gaps, hatching and short curves inside the body) and written as four files: ink on white, a
transparent layer in another colour, a grey paper scan (JPEG) and an SVG. The pipeline gets the true pose
edit, the drawing file and 6 or 10 anchors (vertices on the visible lines at te, at their true drawing
positions; the 6 are the first of the 10) and **no dense pairs**: it has to trace the ink between anchors.

Measured (definitions in :mod:`drawover.stylize.chamfer`):

- **pair error**: for every traced pair (not the anchors themselves), the distance between its drawing
  position and where the drawing truly has its mesh point (the point on the true frame, projected, moved
  by the drawing's wobble) — mean over the pairs <= 1.5 px;
- **chamfer**: mean symmetric chamfer distance between the stylized frame's visible lines at te (the
  renderer's) and the drawing's true stroke centrelines (wobble in, gaps filled, interior strokes out)
  <= 1.5 px;
- 10 anchors are never worse than their first 6 by more than 0.2 px on either measure.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

correspond_mod = pytest.importorskip("drawover.stylize.correspond")

from drawover.demo.ground_truth import anchored_shot, case_frames, drawing_anchors, write_case  # noqa: E402
from drawover.geometry.mesh import weld_by_position  # noqa: E402
from drawover.stylize.chamfer import (  # noqa: E402
    chamfer,
    coverage_mask,
    iou,
    pair_errors,
    segment_points,
    visible_line_segments,
)
from drawover.stylize.pipeline import stylize, stylized_vertices  # noqa: E402
from tests.stylize._gt_cases import CREATURE_JOINTS, CaseSetup, asset, dancing_creature, draw_case  # noqa: E402

VARIANTS = ("png", "rgba", "scan", "svg")
PAIR_MEAN_PX = 1.5
CHAMFER_PX = 1.5
MORE_ANCHORS_SLACK_PX = 0.2


# name: (loader, example frame (None: the middle), true pose offset); clip 0
CASES = {
    "creature": (dancing_creature, 30, CREATURE_JOINTS),
    "CesiumMan": (asset("CesiumMan/CesiumMan.glb"), None, {"Skeleton_arm_joint_L__4_": (0.0, 0.3, 0.4)}),
    "Fox": (asset("Fox/Fox.glb"), None, {"b_Tail02_013": (0.0, 0.25, 0.2), "b_Neck_04": (0.0, 0.25, 0.2)}),
}


@dataclasses.dataclass
class Setup(CaseSetup):
    anchors: tuple = ()
    runs: dict = dataclasses.field(default_factory=dict)


@pytest.fixture(scope="module", params=sorted(CASES))
def setup(request, tmp_path_factory):
    name = request.param
    assets = None if name == "creature" else request.getfixturevalue("assets")
    load, te, joints = CASES[name]
    s = draw_case(Setup, name, load(assets), 0, te, joints, tmp_path_factory.mktemp(f"drawing_{name}"))
    s.anchors = drawing_anchors(s.character, s.case, s.drawing, 10)
    assert len(s.anchors) == 10, f"{name}: only {len(s.anchors)} anchor candidates on the lines and the ink"
    return s


def _run(s: Setup, variant: str, n: int) -> dict:
    """Stylize with the first ``n`` anchors and the ``variant`` drawing file; measure (cached per setup)."""
    if (variant, n) in s.runs:
        return s.runs[(variant, n)]
    c, cam, d = s.character, s.camera, s.drawing
    shot = anchored_shot(s.case, s.files[variant], s.anchors[:n])
    res = stylize(shot, c, s.clip, cam)
    rep = res.reports[0]
    found = res.correspondences[0].correspondences if res.correspondences else None
    V_te, V_true = case_frames(c, s.case)
    out = {"traced": int(getattr(rep, "traced_pairs", 0)), "warnings": list(getattr(rep, "warnings", ()))}
    if found is not None and found.n_pairs:
        dense = found.curve >= 0
        mesh_pts = np.einsum("nk,nkc->nc", found.bary[dense], V_true[found.vertex[dense]])
        # a point of a refined (smooth-patch) silhouette is drawn off its support on the flat face: carry that
        # image offset at te along (0 on fine meshes)
        lift = found.mesh_xy[dense] - cam.project(np.einsum("nk,nkc->nc", found.bary[dense],
                                                            V_te[found.vertex[dense]]))[0]  # fmt: skip
        truth = d.drawn_xy(cam.project(mesh_pts)[0] + lift)
        out["pairs"] = pair_errors(found.xy[dense], truth)
        # diagnostics: how far the traced positions are from the drawn line at all (across the line)
        out["off_line"] = chamfer(found.xy[dense], d.line_points()).a_to_b
    V = stylized_vertices(c, res, [s.te])[0]
    weld = weld_by_position(c.mesh.positions)
    lines = segment_points(visible_line_segments(cam, V, c.mesh.faces, weld=weld))
    out["chamfer"] = chamfer(lines, d.line_points())
    out["iou"] = iou(coverage_mask(cam, V, c.mesh.faces), coverage_mask(cam, V_true, c.mesh.faces))
    pe = out.get("pairs")
    print(f"\n[{s.name} {variant} {n} anchors] traced {out['traced']} pairs, "
          f"pair error mean {pe.mean if pe else float('nan'):.3f} px (p95 {pe.p95 if pe else float('nan'):.2f}; "
          f"off the drawn line {out.get('off_line', float('nan')):.3f}), "
          f"chamfer {out['chamfer'].symmetric:.3f} px, IoU {out['iou']:.4f}")  # fmt: skip
    s.runs[(variant, n)] = out
    return out


@pytest.mark.parametrize("n", [6, 10])
@pytest.mark.parametrize("variant", VARIANTS)
def test_traced_pairs_lie_within_1_5_px_of_the_true_correspondence(setup, variant, n):
    out = _run(setup, variant, n)
    assert out["traced"] >= 50 and "pairs" in out, f"{setup.name} {variant}: {out['traced']} traced pairs"
    pe = out["pairs"]
    assert pe.mean <= PAIR_MEAN_PX, f"{setup.name} {variant} {n} anchors: pair error mean {pe.mean:.3f} px"


@pytest.mark.parametrize("n", [6, 10])
@pytest.mark.parametrize("variant", VARIANTS)
def test_stylized_silhouette_lies_within_1_5_px_chamfer_of_the_drawing(setup, variant, n):
    out = _run(setup, variant, n)
    ch = out["chamfer"]
    assert ch.symmetric <= CHAMFER_PX, (
        f"{setup.name} {variant} {n} anchors: chamfer {ch.symmetric:.3f} px "
        f"(stylized->drawing {ch.a_to_b:.3f}, drawing->stylized {ch.b_to_a:.3f})"
    )


@pytest.mark.parametrize("variant", VARIANTS)
def test_more_anchors_never_make_it_worse_by_more_than_0_2_px(setup, variant):
    few, more = _run(setup, variant, 6), _run(setup, variant, 10)
    c6, c10 = few["chamfer"].symmetric, more["chamfer"].symmetric
    assert c10 <= c6 + MORE_ANCHORS_SLACK_PX, f"{setup.name} {variant}: chamfer {c6:.3f} (6) -> {c10:.3f} (10)"
    if "pairs" in few and "pairs" in more:
        p6, p10 = few["pairs"].mean, more["pairs"].mean
        assert p10 <= p6 + MORE_ANCHORS_SLACK_PX, f"{setup.name} {variant}: pairs {p6:.3f} (6) -> {p10:.3f} (10)"


def test_the_anchors_are_on_the_lines_and_the_ink_and_nest(setup):
    s = setup
    V_te, V_true = case_frames(s.character, s.case)
    v = np.array([a.vertex for a in s.anchors])
    assert len(set(v.tolist())) == 10
    xy = np.array([a.xy for a in s.anchors])
    np.testing.assert_allclose(xy, s.drawing.drawn_xy(s.camera.project(V_true[v])[0]))
    ink = s.drawing.coverage
    q = np.floor(xy).astype(np.int64)
    assert np.all(ink[q[:, 1], q[:, 0]] > 0.2), "every anchor is clicked on ink"
    assert drawing_anchors(s.character, s.case, s.drawing, 6) == s.anchors[:6]


def test_the_truth_of_the_lines_at_te_lies_on_the_drawn_lines(setup):
    """The yardstick itself: every visible line point at te, carried by the true deformation and the
    drawing's wobble, lands on the drawing's lines (an image-plane change keeps the lines on the same
    surface points, up to the slide of smooth silhouettes), so a tracer can reach zero pair error."""
    from drawover.view.render import RenderStyle, render_buffers

    s = setup
    c, cam, d = s.character, s.camera, s.drawing
    V_te, V_true = case_frames(c, s.case)
    fr = render_buffers(cam, V_te, c.mesh.faces, c.mesh.colors, RenderStyle(lines_only=True),
                        weld=weld_by_position(c.mesh.positions))  # fmt: skip
    chains = getattr(fr, "chains", None)
    if chains is not None:
        pts = chains.world(V_true)
    else:
        t = fr.lines.t.reshape(-1)[:, None]
        e = np.repeat(fr.lines.edge, 2, axis=0)
        pts = (1 - t) * V_true[e[:, 0]] + t * V_true[e[:, 1]]
    truth = d.drawn_xy(cam.project(pts)[0])
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(d.line_points()).query(truth)
    print(f"\n[{s.name}] truth of the te lines to the drawn lines: mean {dist.mean():.3f}, "
          f"median {np.median(dist):.3f}, p90 {np.percentile(dist, 90):.3f} px")  # fmt: skip
    assert np.median(dist) <= 0.2 and dist.mean() <= 0.5


def test_a_written_case_opens_as_a_shot(setup, tmp_path):
    from drawover.shot import open_shot, resolve_camera

    s = setup
    path = write_case(s.character, s.case, s.drawing, tmp_path, s.anchors[:6], variant="scan")
    shot, character, clip = open_shot(path)
    ex = shot.examples[0]
    assert ex.drawing.suffix == ".jpg" and ex.drawing.is_file() and ex.pairs == () and len(ex.anchors) == 6
    assert character.mesh.n_vertices == s.character.mesh.n_vertices
    cam = resolve_camera(shot, character, clip)
    np.testing.assert_allclose(cam.T_world_camera, s.camera.T_world_camera, atol=1e-9)
    assert (cam.fx, cam.width, cam.height) == pytest.approx((s.camera.fx, 640, 480))
