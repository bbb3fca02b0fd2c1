"""Synthetic drawings obey their spec: widths, wobble, gaps, interior strokes, the four file variants, truth.

The drawing is made from the demo creature's ground-truth case (its true stylized frame), as the
correspondence tests use it. Measurements are taken on the rendered images (distance transforms of the
ink mask, coverage at centreline points, the SVG's XML), not only on the generator's own arrays.
"""

from __future__ import annotations

import dataclasses
import io
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image
from scipy.ndimage import distance_transform_edt, maximum_filter, uniform_filter
from scipy.spatial import cKDTree

from drawover.demo.creature import build_creature
from drawover.demo.dance import dance_animation
from drawover.demo.drawing import SAMPLE_PX, DrawingStyle, bounded_wobble, ink_drawing, synthetic_drawing, wobble
from drawover.demo.ground_truth import case_drawing, case_frames, make_case
from drawover.geometry.mesh import weld_by_position
from drawover.stylize.chamfer import coverage_mask
from drawover.view.sequence import clip_camera

SVG_NS = "{http://www.w3.org/2000/svg}"


@pytest.fixture(scope="module")
def made():
    c = build_creature()
    c = dataclasses.replace(c, animations=(dance_animation(c.skeleton),))
    clip = c.clip(0, 24)
    cam = clip_camera(c, clip, "auto", 640, 480)
    joints = {"antenna1_L": (0.0, 0.0, 0.5), "antenna2_R": (0.0, 0.0, -0.4), "thigh_L": (0.6, 0.0, 0.2)}
    case = make_case(c, clip, cam, 30, 8, 10, joints)
    d = case_drawing(c, case, seed=1)
    return c, case, d


def _length(d) -> np.ndarray:
    L = np.zeros(d.n_strokes)
    np.maximum.at(L, d.stroke, d.arclength)
    return L


def _cov_at(d, xy: np.ndarray) -> np.ndarray:
    q = np.floor(xy).astype(np.int64)
    return d.coverage[q[:, 1], q[:, 0]]


def test_strokes_follow_the_true_frames_lines_and_carry_their_mesh_points(made):
    c, case, d = made
    assert d.n_strokes >= 20 and len(d.xy) > 3000
    _, V_true = case_frames(c, case)
    assert d.vertex.shape == d.bary.shape == (len(d.xy), 6)
    np.testing.assert_allclose(d.bary.sum(axis=1), 1.0)
    assert d.bary.min() >= 0.0
    err = np.linalg.norm(case.camera.project(d.mesh_points(V_true))[0] - d.true_xy, axis=1)
    assert err.max() <= 0.1, f"truth mesh point vs true line point: max {err.max():.3f} px"
    # strokes are continuous polylines, sampled every half pixel
    same = d.stroke[1:] == d.stroke[:-1]
    step = np.linalg.norm(np.diff(d.true_xy, axis=0), axis=1)[same]
    assert step.max() <= 1.0 + SAMPLE_PX + 0.05 and np.median(step) <= SAMPLE_PX + 1e-9
    assert np.all(np.diff(d.stroke) >= 0)


def test_stroke_widths_measured_on_the_ink_are_1_to_6_px(made):
    _, _, d = made
    assert d.width.min() >= 1.0 and d.width.max() <= 6.0
    assert np.ptp(d.width) >= 3.0, "widths should use the range"
    L = _length(d)
    long = np.flatnonzero(L > 60)
    assert any(np.ptp(d.width[d.stroke == s]) > 0.5 for s in long), "width should vary along strokes"
    # measure on the image: 2 * (distance transform of the ink mask, max around the centreline) - 1
    mask = d.coverage >= 0.5
    local = maximum_filter(distance_transform_edt(mask), size=3)
    pts = np.concatenate([d.xy, d.extra_xy])
    sid = np.concatenate([d.stroke, -1 - d.extra_stroke])
    ok = d.inked & (d.arclength > 4) & (L[d.stroke] - d.arclength > 4)
    near = cKDTree(pts).query_ball_point(d.xy[ok], 8.0)  # isolated: no other stroke within 8 px
    iso = np.array([np.all(sid[n] == s) for n, s in zip(near, d.stroke[ok], strict=True)])
    idx = np.flatnonzero(ok)[iso]
    assert len(idx) > 1000
    q = np.floor(d.xy[idx]).astype(np.int64)
    measured = 2.0 * local[q[:, 1], q[:, 0]] - 1.0
    assert measured.min() >= 0.5 and measured.max() <= 6.5, (measured.min(), measured.max())
    err = np.abs(measured - d.width[idx])
    assert np.percentile(err, 95) <= 1.25 and np.percentile(err, 99) <= 1.75, np.percentile(err, [95, 99])


def test_wobble_stays_within_1_5_px_of_the_true_line_and_is_smooth(made):
    _, _, d = made
    w = np.linalg.norm(d.xy - d.true_xy, axis=1)
    assert w.max() <= 1.5 and w.mean() >= 0.7, (w.mean(), w.max())
    dist, _ = cKDTree(d.true_xy).query(d.xy)  # the drawn centreline's distance to the true lines
    assert dist.max() <= 1.5
    same = d.stroke[1:] == d.stroke[:-1]
    dw = np.linalg.norm(np.diff(d.xy - d.true_xy, axis=0), axis=1)[same]
    step = np.linalg.norm(np.diff(d.true_xy, axis=0), axis=1)[same]
    assert np.max(dw / np.maximum(step, 1e-9)) <= 0.6, "the wobble is smooth: it changes slowly along a stroke"
    # the field itself is bounded everywhere
    p = np.random.default_rng(0).uniform(0, 640, (20000, 2))
    assert np.linalg.norm(bounded_wobble(p, 1.5, 50.0, 3), axis=1).max() <= 1.5
    np.testing.assert_allclose(d.drawn_xy(d.true_xy), d.xy)


def test_ten_percent_of_every_stroke_is_erased_in_gaps_and_the_ink_stops_there(made):
    _, _, d = made
    L = _length(d)
    frac = np.bincount(d.stroke, d.erased.astype(float), d.n_strokes) / np.bincount(d.stroke, minlength=d.n_strokes)
    long = L > 20
    assert long.sum() >= 10
    assert np.all(np.abs(frac[long] - 0.10) <= 0.03), np.sort(frac[long])  # +-1 sample on short strokes
    assert abs(float(d.erased.mean()) - 0.10) <= 0.01
    # in the image: ink along every drawn sample, none inside the gaps away from their ends
    assert (_cov_at(d, d.xy[d.inked]) >= 0.5).mean() >= 0.99
    gap_id = np.cumsum(np.r_[True, (d.erased[1:] != d.erased[:-1]) | (d.stroke[1:] != d.stroke[:-1])])
    starts = np.flatnonzero(np.r_[True, gap_id[1:] != gap_id[:-1]])
    pos = np.arange(len(d.xy)) - starts[gap_id - 1]
    run_len = np.bincount(gap_id)[gap_id]
    inner = d.erased & (pos >= 3) & (run_len - pos > 3)  # >= 1.5 px inside the gap
    # only where no other ink is near: no other stroke, nor the same stroke coming back (it may retrace
    # itself where a thin part's two sides meet)
    others = cKDTree(np.concatenate([d.xy[d.inked], d.extra_xy]))
    ids = np.concatenate([d.stroke[d.inked], -1 - d.extra_stroke])
    arc = np.concatenate([d.arclength[d.inked], np.full(len(d.extra_xy), np.inf)])
    near = others.query_ball_point(d.xy[inner], 7.0)
    alone = np.array([np.all(ids[n] == s) and np.all(np.abs(arc[n] - a) <= 10.5)
                      for n, s, a in zip(near, d.stroke[inner], d.arclength[inner], strict=True)])  # fmt: skip
    assert alone.sum() >= 30
    cov = _cov_at(d, d.xy[inner][alone])
    assert (cov < 0.1).mean() >= 0.9, (cov < 0.1).mean()


def test_extra_interior_strokes_are_inside_the_body_and_away_from_every_line(made):
    c, case, d = made
    n_extra = len(np.unique(d.extra_stroke))
    assert n_extra >= 8, n_extra
    dist, _ = cKDTree(d.true_xy).query(d.extra_xy)
    assert (dist - 0.5 * d.extra_width).min() >= 8.0
    _, V_true = case_frames(c, case)
    inside = coverage_mask(case.camera, V_true, c.mesh.faces)
    q = np.floor(d.extra_xy).astype(np.int64)
    assert inside[q[:, 1], q[:, 0]].all()
    # and they are in the image: ink far from the outline strokes
    ink = np.argwhere(d.coverage >= 0.5)[:, ::-1] + 0.5
    far, _ = cKDTree(d.xy).query(ink)
    assert (far > 7.0).sum() >= 100


def test_ink_on_white_and_transparent_layer(made):
    _, _, d = made
    H, W = d.shape
    assert d.rgb.shape == (H, W, 3) and d.rgb.dtype == np.uint8
    off = d.coverage == 0
    assert np.all(d.rgb[off] == 255)
    assert d.rgb[d.coverage > 0.99].max() <= 60
    assert d.rgba.shape == (H, W, 4) and d.rgba.dtype == np.uint8
    alpha = d.rgba[..., 3]
    assert np.all(alpha[off] == 0) and np.all(d.rgba[off] == 0)
    np.testing.assert_array_equal(alpha, np.round(d.coverage * 255).astype(np.uint8))
    on = alpha > 0
    colour = np.round(np.asarray(DrawingStyle().layer_rgb) * 255)
    assert np.all(d.rgba[on][:, :3] == colour)


def test_grey_paper_scan_is_grey_unevenly_lit_grainy_jpeg(made):
    _, _, d = made
    assert d.scan_jpeg[:2] == b"\xff\xd8"
    with Image.open(io.BytesIO(d.scan_jpeg)) as im:
        assert im.format == "JPEG" and im.size == (d.shape[1], d.shape[0])
    grey = d.scan.astype(np.float64).mean(axis=2)
    paper = maximum_filter(d.coverage, size=9) == 0
    p = grey[paper]
    assert 120 <= np.median(p) <= 225, "grey or off-white paper, not white"
    smooth = uniform_filter(np.where(paper, grey, np.median(p)), 61)
    assert np.ptp(smooth[40:-40, 40:-40]) >= 15, "uneven light"
    fine = grey - uniform_filter(grey, 5)
    assert fine[paper].std() >= 1.5, "paper grain"
    ink = d.coverage >= 0.95
    assert np.median(smooth[ink] - grey[ink]) >= 60, "strokes stay dark"
    # soft strokes: no hard 0/1 edges
    assert 0.4 * ink.sum() <= ((grey < smooth - 20) & ~ink).sum()


def test_svg_is_xml_with_one_path_per_piece_and_the_strokes_widths(made, tmp_path):
    _, _, d = made
    root = ET.fromstring(d.svg.encode())
    assert root.tag == SVG_NS + "svg"
    assert (root.get("width"), root.get("height")) == (str(d.shape[1]), str(d.shape[0]))
    paths = root.findall(f".//{SVG_NS}path")
    assert len(paths) == d.svg_paths
    groups = {g.get("class"): g for g in root.findall(f"{SVG_NS}g")}
    assert set(groups) == {"outline", "extra"}
    assert len(groups["extra"].findall(f"{SVG_NS}path")) >= len(np.unique(d.extra_stroke))
    widths = np.array([float(q.get("stroke-width")) for q in paths])
    assert widths.min() >= 1.0 and widths.max() <= 6.0
    pts = np.array(
        [[float(v) for v in tok.split(",")] for q in paths for tok in q.get("d")[1:].replace("L", "").split()]
    )
    dist, _ = cKDTree(np.concatenate([d.xy, d.extra_xy])).query(pts)
    assert dist.max() <= 0.01, "path points are the strokes' centreline"
    # rasterised by a pip-only SVG library, it draws the same ink
    resvg = pytest.importorskip("resvg_py")
    f = tmp_path / "d.svg"
    f.write_text(d.svg)
    with Image.open(io.BytesIO(bytes(resvg.svg_to_bytes(svg_path=str(f))))) as im:
        a = np.asarray(im.convert("RGBA"))[..., 3] >= 128
    b = d.coverage >= 0.5
    assert a.shape == b.shape
    assert (a & b).sum() / (a | b).sum() >= 0.75


def test_files_are_written_and_read_back(made, tmp_path):
    _, _, d = made
    files = d.write(tmp_path, "f0030")
    assert sorted(files) == ["png", "rgba", "scan", "svg"]
    with Image.open(files["png"]) as im:
        np.testing.assert_array_equal(np.asarray(im), d.rgb)
    with Image.open(files["rgba"]) as im:
        assert im.mode == "RGBA"
        np.testing.assert_array_equal(np.asarray(im), d.rgba)
    assert files["scan"].read_bytes() == d.scan_jpeg
    assert files["svg"].read_text() == d.svg


def test_same_seed_same_drawing_other_seed_other_drawing(made):
    c, case, d = made
    again = case_drawing(c, case, seed=1)
    np.testing.assert_array_equal(again.coverage, d.coverage)
    assert again.svg == d.svg and again.scan_jpeg == d.scan_jpeg
    other = case_drawing(c, case, seed=2)
    assert not np.array_equal(other.coverage, d.coverage)
    np.testing.assert_allclose(other.true_xy, d.true_xy)  # same lines, drawn differently


def test_style_knobs_and_an_empty_frame(made):
    c, case, _ = made
    _, V_true = case_frames(c, case)
    mesh = c.mesh
    plain = DrawingStyle(width_px=(2.0, 2.0), wobble_px=0.0, gap_fraction=0.0, extra_strokes=0)
    d = synthetic_drawing(case.camera, V_true, mesh.faces, mesh.colors, weld=weld_by_position(mesh.positions),
                          style=plain)  # fmt: skip
    assert np.all(d.width == 2.0) and not d.erased.any() and d.inked.all() and len(d.extra_xy) == 0
    np.testing.assert_allclose(d.xy, d.true_xy)
    away = V_true + np.array([0.0, 0.0, 1e4])  # behind the camera's far side: nothing visible
    e = synthetic_drawing(case.camera, away, mesh.faces, mesh.colors)
    assert e.n_strokes == 0 and not e.coverage.any() and e.svg_paths == 0
    assert np.all(e.rgb == 255) and np.all(e.rgba == 0)


def test_demo_helpers_still_work(made):
    c, case, _ = made
    p = np.random.default_rng(0).uniform(0, 100, (50, 2))
    assert wobble(p, 1.2, 60.0, 0).shape == (50, 2)
    _, V_true = case_frames(c, case)
    img = ink_drawing(case.camera, V_true, c.mesh.faces, c.mesh.colors, seed=3)
    assert img.shape == (480, 640, 3) and img.min() < 60 and img.max() == 255
