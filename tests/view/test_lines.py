"""Line extraction and strokes against analytic outlines: silhouettes where the surface is visible only."""

from __future__ import annotations

import numpy as np

from drawover.geometry.transforms import look_at
from drawover.view.camera import perspective
from drawover.view.lines import (
    BOUNDARY,
    CREASE,
    SILHOUETTE,
    auto_line_width,
    draw_lines,
    extract_lines,
    line_topology,
)
from drawover.view.raster import rasterize


def camera_on_z(W=320, H=240, dist=5.0, yfov=40.0):
    T = np.eye(4)
    T[2, 3] = dist
    return perspective(T, W, H, yfov)


def ray_distance_to_center(cam, xy, center):
    """Distance from ``center`` to the viewing ray through each pixel position ``(N, 2)``."""
    d = np.stack([(xy[:, 0] - cam.cx) / cam.fx, -(xy[:, 1] - cam.cy) / cam.fy, -np.ones(len(xy))], 1)
    d = d @ cam.T_world_camera[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    w = np.asarray(center) - cam.eye
    return np.linalg.norm(w - (d @ w)[:, None] * d, axis=1)


def sample_segments(segments, step=0.5):
    n = np.maximum(2, np.ceil(np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1) / step).astype(int) + 1)
    seg = np.repeat(np.arange(len(segments)), n)
    u = (np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n - 1, n)
    return segments[seg, 0] + u[:, None] * (segments[seg, 1] - segments[seg, 0])


def test_sphere_silhouette_is_the_analytic_circle(uv_sphere):
    cam = camera_on_z()
    v, f = uv_sphere(48, 96)
    rb = rasterize(cam, v, f)
    lines = extract_lines(cam, v, f, rb)
    assert len(lines) > 50
    assert np.all(lines.kind == SILHOUETTE)  # a smooth closed sphere has neither creases nor boundaries
    # on the axis at distance D a sphere of radius r projects to a circle of radius f r / sqrt(D^2 - r^2)
    rho = cam.fx * 1.0 / np.sqrt(5.0**2 - 1.0)
    p = sample_segments(lines.segments)
    r = np.linalg.norm(p - [cam.cx, cam.cy], axis=1)
    assert np.abs(r - rho).max() < 1.0, np.abs(r - rho).max()
    # the drawn stroke is continuous along the whole circle
    cov = draw_lines(lines, rb.shape, 2.0)
    ang = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    q = np.stack([cam.cx + rho * np.cos(ang), cam.cy + rho * np.sin(ang)], 1)
    assert cov[np.floor(q[:, 1]).astype(int), np.floor(q[:, 0]).astype(int)].min() > 0.5
    ink = cov > 0.5
    yy, xx = np.nonzero(ink)
    rr = np.hypot(xx + 0.5 - cam.cx, yy + 0.5 - cam.cy)
    assert np.abs(rr - rho).max() < 2.0  # half width 1 px + under a pixel of error


def test_occluded_silhouette_is_not_drawn(uv_sphere):
    cam = camera_on_z(dist=6.0)
    front_c, back_c = np.array([0.45, 0.1, 1.0]), np.array([-0.5, 0.0, -1.5])
    va, fa = uv_sphere(48, 96, radius=0.8, center=front_c)
    vb, fb = uv_sphere(48, 96, radius=1.4, center=back_c)
    v, f = np.concatenate([va, vb]), np.concatenate([fa, fb + len(va)])
    rb = rasterize(cam, v, f)
    lines = extract_lines(cam, v, f, rb)
    back = lines.edge[:, 0] >= len(va)
    assert back.any() and (~back).any()
    # every drawn point of the back sphere's outline sees past the front sphere (up to a pixel)
    p = sample_segments(lines.segments[back])
    foot = (6.0 - front_c[2]) / cam.fx  # one pixel at the front sphere's distance
    # the 3x3 visibility neighbourhood may reach past an occluder's outline by up to ~2 px
    assert ray_distance_to_center(cam, p, front_c).min() > 0.8 - 2.5 * foot
    # and the outline of the back sphere outside the front one is drawn: its total visible length
    # is close to the part of its analytic outline not hidden by the front sphere
    cov = draw_lines(lines, rb.shape, 2.0)
    ink = cov > 0.5
    yy, xx = np.nonzero(ink)
    q = np.stack([xx + 0.5, yy + 0.5], 1)
    deep_inside = ray_distance_to_center(cam, q, front_c) < 0.8 - 4 * foot
    assert not deep_inside.any(), deep_inside.sum()  # no ink drawn through the front sphere
    ang = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    # sample the back sphere's outline: points on the sphere whose normal is perpendicular to the view ray
    w = back_c - cam.eye
    dist = np.linalg.norm(w)
    k = w / dist
    e1 = np.cross(k, [0, 1, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(k, e1)
    rr = 1.4
    ring = (
        back_c
        - k * rr * rr / dist
        + np.sqrt(rr * rr - (rr * rr / dist) ** 2) * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
    )
    xy, _ = cam.project(ring)
    hidden = ray_distance_to_center(cam, xy, front_c) < 0.8 + foot
    xy = xy[~hidden]
    inimg = (xy[:, 0] > 2) & (xy[:, 0] < cam.width - 2) & (xy[:, 1] > 2) & (xy[:, 1] < cam.height - 2)
    xy = xy[inimg]
    assert len(xy) > 200
    assert (cov[np.floor(xy[:, 1]).astype(int), np.floor(xy[:, 0]).astype(int)] > 0.5).mean() > 0.98


def test_unwelded_mesh_has_no_boundaries_and_same_outline(uv_sphere, unweld):
    cam = camera_on_z()
    v, f = uv_sphere(24, 48)
    vu, fu = unweld(v, f)
    lw = extract_lines(cam, v, f, rasterize(cam, v, f))
    lu = extract_lines(cam, vu, fu, rasterize(cam, vu, fu))
    assert not np.any(lu.kind == BOUNDARY)
    assert abs(len(lu) - len(lw)) <= 2
    np.testing.assert_allclose(draw_lines(lu, (240, 320), 2.0), draw_lines(lw, (240, 320), 2.0), atol=1e-3)


def test_cube_creases_and_open_boundary():
    cam = perspective(look_at([3.0, 2.5, 4.0], [0, 0, 0], [0, 1, 0]), 200, 160, 40.0)
    c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    f = np.array([[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads])
    rb = rasterize(cam, c, f)
    lines = extract_lines(cam, c, f, rb)
    seg_len = np.linalg.norm(lines.segments[:, 1] - lines.segments[:, 0], axis=1)
    length: dict[tuple[int, int], float] = {}
    for e, n in zip(map(tuple, lines.edge), seg_len, strict=True):
        length[e] = length.get(e, 0.0) + n
    edges = {e for e, n in length.items() if n > 2.0}  # hidden edges may show a pixel at an outline corner
    assert len(edges) == 9, length  # a cube seen from a corner shows 9 of its 12 edges, no diagonals
    assert all(abs(int(np.sum(np.abs(c[a] - c[b]) > 0))) == 1 for a, b in edges)
    assert set(np.unique(lines.kind)) <= {SILHOUETTE, CREASE}
    # the segment ends lie on their 3D edges at the reported fractions
    pts = c[lines.edge[:, 0]][:, None] * (1 - lines.t[..., None]) + c[lines.edge[:, 1]][:, None] * lines.t[..., None]
    xy, _ = cam.project(pts.reshape(-1, 3))
    np.testing.assert_allclose(xy.reshape(-1, 2, 2), lines.segments, atol=1e-6)
    # remove the top face: its four edges become boundaries
    top = [i for i, tri in enumerate(f) if np.all(c[tri][:, 1] > 0)]
    f2 = np.delete(f, top, axis=0)
    l2 = extract_lines(cam, c, f2, rasterize(cam, c, f2))
    assert np.sum(l2.kind == BOUNDARY) >= 4


def test_topology_is_reusable_and_width_scales(uv_sphere):
    v, f = uv_sphere(8, 16)
    topo = line_topology(v, f)
    assert topo.edges.shape == (len(topo.faces_of_edge), 2) and np.all(topo.faces_of_edge >= 0)
    assert auto_line_width(640, 480) == 2.0 and auto_line_width(1280, 960) == 4.0


def test_strokes_have_round_caps_and_constant_width():
    cov = draw_lines(np.array([[[10.0, 20.0], [50.0, 20.0]]]), (40, 60), 4.0)
    # the segment runs along y = 20: pixel centres 19.5 and 18.5 are 0.5 and 1.5 px away, 17.5 is 2.5
    assert cov[19, 30] == 1.0 and cov[18, 30] == 1.0 and cov[17, 30] == 0.0 and cov[22, 30] == 0.0
    assert cov[20, 8] > 0.5 and cov[20, 5] == 0.0  # the cap reaches ~2 px beyond the end
    np.testing.assert_allclose(cov[:, 20], cov[:, 40])


def bumpy_sphere(amp: float, k: int, n_lon: int):
    """A unit sphere with its poles on the z axis and bumps ``amp sin(k theta) sin(k phi)`` in a band of
    latitudes around the outline seen from +z at distance 5 (rings are dense there, coarse elsewhere)."""
    theta = np.unique(
        np.concatenate([np.linspace(0, 1.0, 24), np.linspace(1.0, 1.75, 160), np.linspace(1.75, np.pi, 30)])
    )
    phi = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    window = np.exp(-(((th - 1.37) / 0.2) ** 2))
    r = 1.0 + amp * window * np.sin(k * th) * np.sin(k * ph)
    v = (r[..., None] * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)).reshape(-1, 3)
    n_lat = len(theta) - 1
    i, j = np.meshgrid(np.arange(n_lat), np.arange(n_lon), indexing="ij")
    a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
    c, d = (i + 1) * n_lon + (j + 1) % n_lon, (i + 1) * n_lon + j
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return v, f


def test_short_inner_silhouette_loops_are_dropped_outline_kept():
    cam = camera_on_z(640, 480)
    amp = 0.004  # the outline moves by at most amp * fx / sqrt(D^2 - 1): about half a pixel
    v, f = bumpy_sphere(amp, 160, 1280)
    rb = rasterize(cam, v, f)
    rho = cam.fx * 1.0 / np.sqrt(5.0**2 - 1.0)  # the analytic outline of the unit sphere
    all_lines = extract_lines(cam, v, f, rb)
    p_all = sample_segments(all_lines.segments[all_lines.kind == SILHOUETTE])
    depth_in = rho - np.linalg.norm(p_all - [cam.cx, cam.cy], axis=1)
    assert (depth_in > 2.2).sum() > 20  # the bumps make little silhouette loops inside the disc
    lines = extract_lines(cam, v, f, rb, min_silhouette_px=20.0)
    assert np.all(lines.kind == SILHOUETTE) and len(all_lines) - len(lines) > 1000
    p = sample_segments(lines.segments)
    r = np.linalg.norm(p - [cam.cx, cam.cy], axis=1)
    assert np.all(r > rho - 2.0) and np.all(r < rho + 1.0)  # no loop deeper inside is left
    # the outline is complete: every point of the analytic circle has a kept line within 1 px
    ang = np.linspace(0, 2 * np.pi, 3000, endpoint=False)
    q = np.stack([cam.cx + rho * np.cos(ang), cam.cy + rho * np.sin(ang)], 1)
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(p).query(q)
    assert dist.max() < 1.0, dist.max()
    # a long inner contour is not short: without bumps nothing is dropped
    vs, fs = bumpy_sphere(0.0, 120, 240)
    rs = rasterize(cam, vs, fs)
    assert len(extract_lines(cam, vs, fs, rs, min_silhouette_px=20.0)) == len(extract_lines(cam, vs, fs, rs))
