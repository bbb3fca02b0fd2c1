"""Rasteriser against independent truths: a numpy point-in-triangle mask, analytic plane depths, exact
tiling counts and near-plane clipping."""

from __future__ import annotations

import numpy as np
import pytest

from drawover.geometry.transforms import look_at
from drawover.view.camera import Camera, look_at_camera, orthographic, perspective
from drawover.view.raster import rasterize


# ---------------------------------------------------------------- independent reference (plain numpy)
def pinhole(T_world_camera: np.ndarray, fx, fy, cx, cy, points: np.ndarray, ortho: bool = False):
    """Own projection: world -> camera by the inverse rigid transform, then x = cx + fx X / -Z ..."""
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    pc = (points - t) @ R  # R^T (p - t)
    depth = -pc[:, 2]
    if ortho:
        return np.stack([cx + fx * pc[:, 0], cy - fy * pc[:, 1]], 1), depth
    return np.stack([cx + fx * pc[:, 0] / depth, cy - fy * pc[:, 1] / depth], 1), depth


def reference_mask(xy: np.ndarray, faces: np.ndarray, H: int, W: int) -> np.ndarray:
    """Union over triangles of the pixel centres inside them (either winding, edges included)."""
    mask = np.zeros((H, W), bool)
    tri = xy[faces]
    lo = np.floor(tri.min(1) - 0.5).astype(int)
    hi = np.ceil(tri.max(1) - 0.5).astype(int)
    for (a, b, c), (x0, y0), (x1, y1) in zip(tri, lo, hi, strict=True):
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W - 1), min(y1, H - 1)
        if x0 > x1 or y0 > y1:
            continue
        px, py = np.meshgrid(np.arange(x0, x1 + 1) + 0.5, np.arange(y0, y1 + 1) + 0.5)

        def side(p, q, px=px, py=py):
            return (q[0] - p[0]) * (py - p[1]) - (q[1] - p[1]) * (px - p[0])

        e0, e1, e2 = side(b, c), side(c, a), side(a, b)
        inside = ((e0 >= 0) & (e1 >= 0) & (e2 >= 0)) | ((e0 <= 0) & (e1 <= 0) & (e2 <= 0))
        mask[y0 : y1 + 1, x0 : x1 + 1] |= inside
    return mask


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


# ---------------------------------------------------------------- (1) coverage vs independent mask
def _check_mask(cam: Camera, v: np.ndarray, f: np.ndarray, min_iou: float = 0.995) -> None:
    rb = rasterize(cam, v, f)
    xy, depth = pinhole(cam.T_world_camera, cam.fx, cam.fy, cam.cx, cam.cy, v, cam.orthographic)
    assert depth.min() > cam.znear
    ref = reference_mask(xy, f, cam.height, cam.width)
    assert ref.sum() > 0.05 * ref.size
    score = iou(rb.coverage, ref)
    assert score >= min_iou, score
    # only pixels on triangle edges may disagree (snapping to 1/256 px): at most a sliver
    assert (rb.coverage ^ ref).sum() <= 0.002 * ref.sum() + 5


def test_cesium_man_mask_matches_point_in_triangle(cesium_man):
    v, f = cesium_man
    c = 0.5 * (v.min(0) + v.max(0))
    _check_mask(look_at_camera(c + [2.4, 0.3, 1.0], c, width=320, height=240), v, f)
    cam = orthographic(look_at(c + [0.0, 0.2, 3.0], c, [0, 1, 0]), 200, 240, ymag=0.85)
    _check_mask(cam, v, f)


@pytest.mark.parametrize("shape", ["sphere", "torus"])
def test_procedural_mask_matches_point_in_triangle(shape, uv_sphere, torus):
    v, f = uv_sphere() if shape == "sphere" else torus()
    _check_mask(look_at_camera([0.7, 1.2, 3.5], [0, 0, 0], width=320, height=240), v, f)


def test_backfaces_are_drawn_and_nearest_wins():
    cam = look_at_camera([0, 0, 5], [0, 0, 0], width=64, height=64)
    v = np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0], [-1, -1, 1], [1, -1, 1], [0, 1, 1]], float)
    cw = np.array([[0, 2, 1]])  # clockwise seen from the camera: a back face
    assert rasterize(cam, v, cw).coverage.sum() > 100
    both = np.array([[0, 2, 1], [3, 4, 5]])  # the second is nearer (z = 1)
    rb = rasterize(cam, v, both)
    assert set(np.unique(rb.face_id[rb.coverage])) == {1}
    np.testing.assert_allclose(rb.depth[rb.coverage], 4.0, rtol=1e-5)


# ---------------------------------------------------------------- (2) analytic depth of planes
def _plane(n: int, size: float, z_of_xy) -> tuple[np.ndarray, np.ndarray]:
    g = np.linspace(-size, size, n + 1)
    X, Y = np.meshgrid(g, g)
    v = np.stack([X.ravel(), Y.ravel(), z_of_xy(X.ravel(), Y.ravel())], 1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


@pytest.mark.parametrize("ortho", [False, True])
def test_depth_of_tilted_plane_is_analytic(ortho):
    W, H = 160, 120
    T = np.eye(4)
    T[2, 3] = 4.0  # camera at z = 4 looking down -Z
    cam = orthographic(T, W, H, ymag=1.5) if ortho else perspective(T, W, H, yfov_deg=50.0)
    slope = 0.35
    v, f = _plane(7, 3.0, lambda x, y: slope * x + 0.2 * y)  # the plane z = 0.35 x + 0.2 y
    rb = rasterize(cam, v, f)
    px, py = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    if ortho:
        X, Y = (px - cam.cx) / cam.fx, -(py - cam.cy) / cam.fy
        truth = 4.0 - (slope * X + 0.2 * Y)
    else:  # ray (dx, dy, -1) t from (0, 0, 4) meets z = s x + 0.2 y
        dx, dy = (px - cam.cx) / cam.fx, -(py - cam.cy) / cam.fy
        truth = 4.0 / (1.0 + slope * dx + 0.2 * dy)
    m = rb.coverage
    assert m.mean() > 0.9
    np.testing.assert_allclose(rb.depth[m], truth[m], rtol=2e-5)
    assert np.all(np.isinf(rb.depth[~m]))
    np.testing.assert_allclose(rb.bary[m].sum(-1), 1.0, atol=1e-5)
    # depth and face id alone (what visibility tests use): the same analytic depth, the same faces
    lean = rasterize(cam, v, f, barycentrics=False)
    assert lean.bary is None
    np.testing.assert_array_equal(lean.face_id, rb.face_id)
    np.testing.assert_allclose(lean.depth[m], truth[m], rtol=2e-5)
    assert np.all(np.isinf(lean.depth[~m]))


def test_barycentrics_are_perspective_correct():
    cam = look_at_camera([0.4, 0.3, 3.0], [0, 0, 0], width=120, height=90)
    v = np.array([[-2.0, -1.5, -1.0], [2.0, -1.0, 0.5], [0.0, 1.8, -0.3]])
    rb = rasterize(cam, v, np.array([[0, 1, 2]]))
    m = rb.coverage
    p = np.einsum("nk,kd->nd", rb.bary[m].astype(np.float64), v)  # the 3D point the barycentrics name
    xy, depth = pinhole(cam.T_world_camera, cam.fx, cam.fy, cam.cx, cam.cy, p)
    py, px = np.nonzero(m)
    np.testing.assert_allclose(xy, np.stack([px + 0.5, py + 0.5], 1), atol=2e-3)
    np.testing.assert_allclose(depth, rb.depth[m], rtol=1e-5)


# ---------------------------------------------------------------- (3) no cracks, no double coverage
@pytest.mark.parametrize("jitter", [0.0, 0.3])
def test_tiling_covers_each_pixel_centre_exactly_once(jitter):
    W = H = 48
    T = np.eye(4)
    T[2, 3] = 5.0
    cam = orthographic(T, W, H, ymag=H / 2.0)  # one world unit = one pixel, x = X + 24, y = 24 - Y
    n = 8
    g = np.linspace(-16.0, 16.0, n + 1)  # grid lines fall on pixel boundaries and centres alike
    X, Y = np.meshgrid(g, g)
    rng = np.random.default_rng(3)
    inner = np.zeros_like(X, bool)
    inner[1:-1, 1:-1] = True
    X = X + jitter * 4.0 * rng.uniform(-1, 1, X.shape) * inner
    Y = Y + jitter * 4.0 * rng.uniform(-1, 1, X.shape) * inner
    Y[2, 3] = Y[2, 2] + 0.5  # pixel centres exactly on edges and vertices too
    v = np.stack([X.ravel(), Y.ravel(), rng.uniform(-0.1, 0.1, X.size)], 1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    count = np.zeros((H, W), int)
    for i in range(len(f)):  # each triangle alone: 128 tiny renders
        count += rasterize(cam, v, f[i : i + 1]).coverage
    px = np.arange(W) + 0.5
    inside_x = (px > 24 - 16) & (px < 24 + 16)
    inside = inside_x[None, :] & inside_x[:, None]
    assert np.all(count[inside] == 1), np.unique(count[inside], return_counts=True)
    assert count.max() == 1
    full = rasterize(cam, v, f)
    assert np.all(full.coverage[inside])


# ---------------------------------------------------------------- near plane
def test_ground_plane_through_the_camera_is_clipped_not_garbage():
    W, H = 160, 120
    cam = perspective(look_at([0, 0, 0], [0, -0.3, -1], [0, 1, 0]), W, H, yfov_deg=60.0, znear=0.05)
    # a quad y = -1 from z = -40 (in front) to z = +40 (behind the camera)
    v = np.array([[-40, -1, -40], [40, -1, -40], [40, -1, 40], [-40, -1, 40]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    rb = rasterize(cam, v, f)
    px, py = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    d_cam = np.stack([(px - cam.cx) / cam.fx, -(py - cam.cy) / cam.fy, -np.ones_like(px)], -1)
    d_world = d_cam @ cam.T_world_camera[:3, :3].T
    with np.errstate(divide="ignore"):
        t = -1.0 / d_world[..., 1]  # eye at the origin, plane y = -1
    hit = (t > 0) & (d_world[..., 1] < 0)
    pw = t[..., None] * d_world
    hit &= (np.abs(pw[..., 0]) <= 40) & (np.abs(pw[..., 2]) <= 40)
    assert iou(rb.coverage, hit) > 0.995
    m = rb.coverage & hit
    np.testing.assert_allclose(rb.depth[m], t[m], rtol=1e-4)  # depth along the axis = t for d_cam z = -1
    assert np.all(rb.depth[rb.coverage] >= cam.znear * 0.999)


def test_triangle_fully_behind_camera_is_skipped():
    cam = look_at_camera([0, 0, 0], [0, 0, -1], width=32, height=32)
    v = np.array([[-1, -1, 1], [1, -1, 1], [0, 1, 1]], float)
    assert not rasterize(cam, v, np.array([[0, 1, 2]])).coverage.any()


def test_bad_input_raises():
    cam = look_at_camera([0, 0, 3], [0, 0, 0], width=8, height=8)
    with pytest.raises(ValueError, match="faces"):
        rasterize(cam, np.zeros((3, 3)), np.array([[0, 1, 5]]))
    with pytest.raises(ValueError, match="vertices"):
        rasterize(cam, np.zeros((3, 2)), np.array([[0, 1, 2]]))
    empty = rasterize(cam, np.zeros((0, 3)), np.zeros((0, 3), int))
    assert not empty.coverage.any() and empty.bary.shape == (8, 8, 3)
