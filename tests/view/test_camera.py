"""Camera projection against the formulas of docs/conventions.md, computed by hand."""

import numpy as np
import pytest

from drawover.view.camera import auto_camera, look_at_camera, orthographic


def test_perspective_projection_formula():
    cam = look_at_camera([0, 1, 4], [0, 1, 0], [0, 1, 0], yfov_deg=35, width=640, height=480)
    f = 240 / np.tan(np.radians(17.5))
    pts = np.array([[0.0, 1.0, 0.0], [0.5, 1.3, 1.0], [-0.7, 0.2, -2.0]])
    xy, depth = cam.project(pts)
    # camera at z = 4 looking down -Z: camera X = world x, Y = world y - 1, -Z = 4 - z
    d = 4.0 - pts[:, 2]
    np.testing.assert_allclose(depth, d)
    np.testing.assert_allclose(xy[:, 0], 320 + f * pts[:, 0] / d)
    np.testing.assert_allclose(xy[:, 1], 240 - f * (pts[:, 1] - 1.0) / d)


def test_orthographic_projection_ignores_depth():
    from drawover.geometry.transforms import look_at

    cam = orthographic(look_at([0, 0, 10], [0, 0, 0], [0, 1, 0]), 200, 100, ymag=2.0)
    xy, depth = cam.project(np.array([[1.0, 1.0, 0.0], [1.0, 1.0, -5.0]]))
    np.testing.assert_allclose(xy[0], xy[1])
    np.testing.assert_allclose(xy[0], [100 + 25.0, 50 - 25.0])
    np.testing.assert_allclose(depth, [10.0, 15.0])


def test_auto_camera_keeps_every_point_in_view_and_is_tight():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(2000, 3)) * [0.3, 0.8, 0.2] + [1.0, 0.9, -2.0]
    cam = auto_camera(pts, 640, 480)
    xy, depth = cam.project(pts)
    assert np.all(depth > 0)
    assert np.all((xy[:, 0] >= 0) & (xy[:, 0] <= 640) & (xy[:, 1] >= 0) & (xy[:, 1] <= 480))
    # tight: the vertical extent fills most of the image (8% margin on each half)
    assert (xy[:, 1].max() - xy[:, 1].min()) > 0.75 * 480
    # three-quarter front: the camera sits in front (+Z) and to the +X side of the points
    centre = pts.mean(0)
    assert cam.eye[2] > centre[2] and cam.eye[0] > centre[0]


def test_bad_camera_values_are_named():
    with pytest.raises(ValueError, match="yfov"):
        look_at_camera([0, 0, 1], [0, 0, 0], yfov_deg=190)
    with pytest.raises(ValueError, match="up"):
        look_at_camera([0, 0, 1], [0, 0, 0], up=[0, 0, 1])
