"""The whole pipeline on cases with a known answer (a known pose offset + a known image-plane change).

The truth is built in :mod:`drawover.demo.ground_truth` from the definitions (a bind-space offset whose
image at the example frame is a given smooth field), not from the pipeline; the pipeline only sees the
pose edit and the true correspondences.
"""

import dataclasses

import numpy as np
import pytest

from drawover.demo.creature import build_creature
from drawover.demo.dance import dance_animation
from drawover.demo.ground_truth import make_case, truth_vertices
from drawover.io.load import load_character
from drawover.stylize.pipeline import stylize, stylized_vertices
from drawover.view.sequence import clip_camera


def _creature():
    c = build_creature()
    c = dataclasses.replace(c, animations=(dance_animation(c.skeleton),))
    joints = {"antenna1_L": (0.0, 0.0, 0.5), "antenna2_R": (0.0, 0.0, -0.4), "thigh_L": (0.6, 0.0, 0.2)}
    return c, joints, 30


def _asset(assets, rel, joint_names, rotvec):
    c = load_character(assets / rel)
    return c, {n: rotvec for n in joint_names}, None


CASES = {
    "creature": lambda assets: _creature(),
    "CesiumMan": lambda assets: _asset(
        assets, "CesiumMan/CesiumMan.glb", ["Skeleton_arm_joint_L__4_"], (0.0, 0.3, 0.4)
    ),
    "Fox": lambda assets: _asset(assets, "Fox/Fox.glb", ["b_Tail02_013", "b_Neck_04"], (0.0, 0.25, 0.2)),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def solved(request):
    name = request.param
    if name == "creature":
        c, joints, te = CASES[name](None)
    else:
        assets = request.getfixturevalue("assets")
        c, joints, te = CASES[name](assets)
    clip = c.clip(0, 24)
    te = clip.n_frames // 2 if te is None else te
    for n in joints:
        assert n in c.skeleton.names, f"{name}: no joint {n}"
    cam = clip_camera(c, clip, "auto", 640, 480)
    case = make_case(c, clip, cam, te, 8, 10, joints)
    res = stylize(case.shot, c, clip, cam)
    return name, c, clip, cam, case, res, te


def test_every_anchored_vertex_lands_on_its_drawing_position(solved):
    name, c, clip, cam, case, res, te = solved
    ex = case.shot.examples[0]
    pairs = ex.pairs
    assert len(pairs) > 100 and len(ex.anchors) == 16, name
    V = stylized_vertices(c, res, [te])[0]
    v = np.array([q.vertex for q in ex.anchors])
    err_a = np.linalg.norm(cam.project(V[v])[0] - np.array([q.xy for q in ex.anchors]), axis=1)
    assert err_a.max() <= 0.5, f"{name}: anchors max {err_a.max():.3f} px"
    a = np.array([p.edge[0] for p in pairs])
    b = np.array([p.edge[1] for p in pairs])
    t = np.array([p.t for p in pairs])[:, None]
    xy = cam.project((1 - t) * V[a] + t * V[b])[0]
    err = np.linalg.norm(xy - case.pairs_xy_true, axis=1)  # the dense pairs along every visible line
    assert err.mean() <= 0.1 and err.max() <= 1.0, f"{name}: pairs mean {err.mean():.3f}, max {err.max():.3f} px"
    # and the drawing really differs from the unstylized frame
    assert res.reports[0].residual_before_px_mean > 2.0


def test_stylized_frames_follow_the_truth_inside_the_range(solved):
    name, c, clip, cam, case, res, te = solved
    frames = np.arange(max(0, te - 8), min(clip.n_frames, te + 11))
    err = np.linalg.norm(stylized_vertices(c, res, frames) - truth_vertices(c, case, frames), axis=-1)
    worst = err.max() / case.height
    assert worst <= 0.01, f"{name}: worst vertex error {worst:.4f} of the height"
    # outside the range nothing changes: the stylized clip is the edited clip
    outside = [f for f in (te - 9, te + 11) if 0 <= f < clip.n_frames]
    if outside:
        np.testing.assert_allclose(stylized_vertices(c, res, outside), truth_vertices(c, case, outside), atol=1e-9)


def test_pose_edit_alone_leaves_a_residual_the_warp_removes(solved):
    name, c, clip, cam, case, res, te = solved
    rep = res.reports[0]
    assert rep.residual_px_mean < 0.05 * rep.residual_before_px_mean, name
    assert rep.foldovers <= 2, f"{name}: {rep.foldovers} fold-overs"
