"""The metrics: chamfer of known shapes, IoU, pair errors, line samples of a rendered mesh."""

from __future__ import annotations

import numpy as np
import pytest

from drawover.stylize.chamfer import (
    chamfer,
    coverage_mask,
    iou,
    mask_chamfer,
    pair_errors,
    segment_points,
    visible_line_segments,
)
from drawover.view.camera import look_at_camera


def _line(p0, p1) -> np.ndarray:
    return segment_points(np.array([[p0, p1]], dtype=np.float64))


@pytest.mark.parametrize("shift", [0.0, 0.37, 1.0, 2.5, 7.0])
def test_chamfer_of_a_line_and_its_translate_across_it_is_the_translation(shift):
    a = _line((10.0, 20.0), (200.0, 20.0))
    c = chamfer(a, a + [0.0, shift])
    assert c.symmetric == pytest.approx(shift, abs=1e-9)
    assert c.a_to_b == pytest.approx(shift, abs=1e-9) and c.b_to_a == pytest.approx(shift, abs=1e-9)
    assert c.max == pytest.approx(shift, abs=1e-9)
    # a slanted line moved along its normal
    d = np.array([3.0, 4.0]) / 5.0
    n = np.array([-d[1], d[0]])
    b = _line((50.0, 50.0), (50.0, 50.0) + 150 * d)
    assert chamfer(b, b + shift * n).symmetric == pytest.approx(shift, abs=1e-9)


def test_chamfer_of_concentric_circles_is_the_radius_difference():
    th = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    ring = np.stack([np.cos(th), np.sin(th)], axis=1)
    c = chamfer(100 + 50 * ring, 100 + 53 * ring)
    assert c.symmetric == pytest.approx(3.0, abs=1e-3)


def test_chamfer_counts_a_missing_piece_one_way():
    full = _line((0.0, 0.0), (100.0, 0.0))
    half = _line((0.0, 0.0), (50.0, 0.0))
    c = chamfer(half, full)
    assert c.a_to_b == pytest.approx(0.0, abs=1e-12)
    assert c.b_to_a == pytest.approx(12.5, abs=0.05)  # mean over the missing half's distances 0..50, halved
    assert c.symmetric == pytest.approx(0.5 * c.b_to_a)
    assert c.max == pytest.approx(50.0)


def test_chamfer_empty_sets():
    a = _line((0.0, 0.0), (10.0, 0.0))
    assert chamfer(np.zeros((0, 2)), np.zeros((0, 2))).symmetric == 0.0
    assert chamfer(a, np.zeros((0, 2))).symmetric == np.inf
    assert chamfer(np.zeros((0, 2)), a).symmetric == np.inf


def test_segment_points_are_dense_and_keep_the_ends():
    seg = np.array([[[0.0, 0.0], [10.0, 0.0]], [[5.0, 5.0], [5.0, 5.3]], [[1.0, 1.0], [1.0, 1.0]]])
    p = segment_points(seg, 0.25)
    assert len(p) == (40 + 1) + (2 + 1) + (1 + 1)
    assert np.all(np.isin([[0.0, 0.0], [10.0, 0.0]], p))
    step = np.linalg.norm(np.diff(p[:41], axis=0), axis=1)
    np.testing.assert_allclose(step, 0.25)
    assert segment_points(np.zeros((0, 2, 2))).shape == (0, 2)
    with pytest.raises(ValueError, match="shape"):
        segment_points(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="spacing"):
        segment_points(seg, 0.0)


def test_mask_chamfer_of_shifted_rasterised_lines():
    a = np.zeros((50, 80), bool)
    a[10, 5:70] = True
    b = np.roll(a, 3, axis=0)
    c = mask_chamfer(a, b)
    assert c.symmetric == pytest.approx(3.0)
    assert mask_chamfer(a, a).symmetric == 0.0
    assert mask_chamfer(a, np.zeros_like(a)).symmetric == np.inf
    with pytest.raises(ValueError, match="shape"):
        mask_chamfer(a, a[:-1])


def test_iou():
    rng = np.random.default_rng(0)
    m = rng.uniform(size=(40, 60)) > 0.5
    assert iou(m, m) == 1.0
    assert iou(m, ~m) == 0.0
    a = np.zeros((10, 10), bool)
    b = np.zeros((10, 10), bool)
    a[:, :6] = True
    b[:, 3:9] = True
    assert iou(a, b) == pytest.approx(30 / 90)
    assert iou(np.zeros((4, 4), bool), np.zeros((4, 4), bool)) == 1.0
    with pytest.raises(ValueError, match="shape"):
        iou(a, a[:5])


def test_pair_errors():
    t = np.array([[0.0, 0.0], [10.0, 10.0], [5.0, 5.0], [1.0, 1.0]])
    f = t + np.array([[3.0, 4.0], [0.0, 0.0], [0.0, 1.0], [0.0, 2.0]])
    e = pair_errors(f, t)
    assert (e.mean, e.max, e.median, e.n) == (pytest.approx(2.0), 5.0, 1.5, 4)
    assert np.isnan(pair_errors(np.zeros((0, 2)), np.zeros((0, 2))).mean)
    with pytest.raises(ValueError, match="found"):
        pair_errors(f[:2], t)


def test_lines_and_coverage_of_a_rendered_square():
    # a 2x2 square facing the camera: its visible lines are its boundary, its coverage its inside
    cam = look_at_camera(eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), yfov_deg=40.0,
                         width=320, height=240)  # fmt: skip
    v = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    corners = cam.project(v)[0]
    seg = visible_line_segments(cam, v, f)
    truth = segment_points(np.stack([corners, np.roll(corners, -1, axis=0)], axis=1))
    assert chamfer(segment_points(seg), truth).symmetric <= 0.05
    mask = coverage_mask(cam, v, f)
    (x0, y0), (x1, y1) = corners.min(0), corners.max(0)
    ys, xs = np.mgrid[0:240, 0:320] + 0.5
    box = (xs > x0) & (xs < x1) & (ys > y0) & (ys < y1)
    assert iou(mask, box) >= 0.98
