"""Smooth silhouette chains against analytic truths: the sphere's projected circle, a torus's numerically solved
contour, occlusion by another sphere; bary/world consistency, resampling, welding; coarse meshes (a 160-face
sphere, the Fox) refined onto smooth patches: on the true circle, and no zigzag."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from drawover.geometry.transforms import look_at
from drawover.view.camera import auto_camera, orthographic, perspective
from drawover.view.lines import BOUNDARY, CREASE, SILHOUETTE, line_topology
from drawover.view.raster import rasterize
from drawover.view.render import RenderStyle, render_buffers
from drawover.view.silhouettes import auto_refine, extract_chains


def cam_on_z(W=320, H=240, dist=5.0, ortho=False):
    T = np.eye(4)
    T[2, 3] = dist
    return orthographic(T, W, H, 1.6) if ortho else perspective(T, W, H, 40.0)


def dense_polyline_points(xy: np.ndarray, closed: bool, step: float = 0.02) -> np.ndarray:
    """Points every ``step`` px along a polyline ``(N, 2)``."""
    p = np.concatenate([xy, xy[:1]]) if closed else xy
    d = np.linalg.norm(np.diff(p, axis=0), axis=1)
    n = np.maximum(1, np.ceil(d / step).astype(int))
    seg = np.repeat(np.arange(len(d)), n)
    u = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    return p[seg] + u[:, None] * (p[seg + 1] - p[seg])


@pytest.mark.parametrize("ortho", [False, True])
def test_sphere_outline_is_one_closed_chain_on_the_analytic_circle(uv_sphere, ortho):
    cam = cam_on_z(ortho=ortho)
    v, f = uv_sphere(64, 128)
    ch = extract_chains(cam, v, f, rasterize(cam, v, f))
    assert ch.n_chains == 1 and ch.closed[0] and ch.kind[0] == SILHOUETTE
    # perspective: the tangent cone from distance D meets the image in a circle of radius f r / sqrt(D^2 - r^2)
    rho = cam.fx * 1.0 if ortho else cam.fx / np.sqrt(5.0**2 - 1.0)
    err = np.abs(np.linalg.norm(ch.xy - [cam.cx, cam.cy], axis=1) - rho)
    assert err.max() < 0.5, err.max()
    # it goes all the way round, evenly
    ang = np.sort(np.arctan2(ch.xy[:, 1] - cam.cy, ch.xy[:, 0] - cam.cx))
    assert np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi])).max() * rho < 1.5


def torus_contour(cam, R, r, n_u=4000, n_w=4000):
    """True contour of the torus of :func:`make_torus` (around +Y) projected to pixels: per u, the roots in w of
    n(u, w) · (c − p(u, w)) = 0 (perspective) or n · forward = 0 (orthographic), by sign changes then bisection."""
    u = np.linspace(0, 2 * np.pi, n_u, endpoint=False)[:, None]

    def p_n(w):
        n = np.stack(np.broadcast_arrays(np.cos(w) * np.cos(u), np.sin(w), np.cos(w) * np.sin(u)), -1)
        ring = np.stack(np.broadcast_arrays(R * np.cos(u), 0 * u, R * np.sin(u)), -1)
        return ring + r * n, n

    def g(w):
        p, n = p_n(w)
        view = -cam.forward if cam.orthographic else cam.eye - p
        return np.sum(n * view, -1)

    w = np.linspace(0, 2 * np.pi, n_w + 1)[None, :]
    gw = g(w)
    iu, iw = np.nonzero(np.sign(gw[:, :-1]) != np.sign(gw[:, 1:]))
    lo, hi = w[0, iw].copy(), w[0, iw + 1].copy()
    u = u[iu]
    glo = g(lo[:, None])[:, 0]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        gm = g(mid[:, None])[:, 0]
        left = np.sign(gm) == np.sign(glo)
        lo, glo = np.where(left, mid, lo), np.where(left, gm, glo)
        hi = np.where(left, hi, mid)
    p, _ = p_n(0.5 * (lo + hi)[:, None])
    return cam.project(p[:, 0])[0]


@pytest.mark.parametrize("ortho", [False, True])
def test_torus_silhouette_matches_the_numerical_contour(torus, ortho):
    R, r = 1.0, 0.4
    v, f = torus(R, r, 360, 180)
    T = look_at([0.0, 2.2, 3.4], [0, 0, 0], [0, 1, 0])
    cam = orthographic(T, 400, 300, 1.3) if ortho else perspective(T, 400, 300, 40.0)
    ch = extract_chains(cam, v, f, rasterize(cam, v, f))
    assert np.all(ch.kind == SILHOUETTE)
    truth = torus_contour(cam, R, r)
    dist, _ = cKDTree(truth).query(ch.xy)
    assert dist.max() < 0.5, dist.max()
    # the outer outline is one closed loop; the near tube hides part of the hole's rim, which is open there
    L = ch.lengths()
    assert ch.closed[np.argmax(L)] and np.sum(ch.closed) == 1 and np.sum(L > 50) >= 2
    # seen from straight above, the outer outline and the hole's rim are both whole, closed loops
    top = orthographic(look_at([0, 4, 0], [0, 0, 0], [0, 0, -1]), 300, 300, 1.6) if ortho else None
    top = top or perspective(look_at([0, 4, 0], [0, 0, 0], [0, 0, -1]), 300, 300, 45.0)
    ct = extract_chains(top, v, f, rasterize(top, v, f))
    assert ct.n_chains == 2 and np.all(ct.closed)
    dist, _ = cKDTree(torus_contour(top, R, r)).query(ct.xy)
    assert dist.max() < 0.5, dist.max()


def test_hidden_silhouettes_are_not_reported(uv_sphere):
    cam = cam_on_z(dist=6.0)
    front_c, back_c = np.array([0.45, 0.1, 1.0]), np.array([-0.5, 0.0, -1.5])
    va, fa = uv_sphere(48, 96, radius=0.8, center=front_c)
    vb, fb = uv_sphere(48, 96, radius=1.4, center=back_c)
    v, f = np.concatenate([va, vb]), np.concatenate([fa, fb + len(va)])
    ch = extract_chains(cam, v, f, rasterize(cam, v, f))
    back = np.all(ch.vertex >= len(va), axis=1)
    assert back.any() and (~back).any()
    # the front sphere's image disc: every back point inside it would be seen through the front sphere
    xy_c, d_c = cam.project(front_c[None])
    rho = cam.fx * 0.8 / np.sqrt(d_c[0] ** 2 - 0.8**2)
    r_back = np.linalg.norm(ch.xy[back] - xy_c, axis=1)
    assert np.all((r_back > rho - 2.0) | (ch.depth[back] < d_c[0] - 0.8)), (r_back.min(), rho)
    # the visible back outline is split into open chains where the front sphere covers it
    kb = np.unique(ch.chain_of_point[back])
    assert not np.any(ch.closed[kb]) and ch.lengths()[kb].sum() > 200


def test_points_are_mesh_points_consistent_with_xy_and_evenly_spaced(torus):
    v, f = torus(1.0, 0.4, 120, 60)
    cam = perspective(look_at([0.5, 1.8, 3.0], [0, 0, 0], [0, 1, 0]), 320, 240, 45.0)
    for spacing in (1.0, 3.0):
        ch = extract_chains(cam, v, f, rasterize(cam, v, f), spacing_px=spacing)
        assert ch.n_chains > 0 and ch.start[0] == 0 and ch.start[-1] == ch.n_points
        assert np.all(ch.bary >= 0) and np.allclose(ch.bary.sum(1), 1.0)
        np.testing.assert_array_equal(ch.vertex, f[ch.face])
        xy, depth = cam.project(ch.world(v))
        np.testing.assert_allclose(xy, ch.xy, atol=1e-6)
        np.testing.assert_allclose(depth, ch.depth, rtol=1e-9)
        np.testing.assert_allclose(ch.weights(v), ch.world(v))
        step = np.linalg.norm(ch.segments()[:, 1] - ch.segments()[:, 0], axis=1)
        # arc-length steps of about `spacing` (a chord across a bend is a little shorter)
        assert np.median(step) == pytest.approx(spacing, rel=0.05) and step.max() < 1.5 * spacing


def test_unwelded_mesh_gives_the_same_chains(uv_sphere, unweld):
    cam = perspective(look_at([1.5, 1.0, 4.0], [0, 0, 0], [0, 1, 0]), 320, 240, 40.0)
    v, f = uv_sphere(24, 48)
    vu, fu = unweld(v, f)
    a = extract_chains(cam, v, f, rasterize(cam, v, f))
    b = extract_chains(cam, vu, fu, rasterize(cam, vu, fu))
    assert a.n_chains == b.n_chains == 1 and np.all(b.kind == SILHOUETTE)
    assert abs(a.n_points - b.n_points) <= 1
    d, _ = cKDTree(dense_polyline_points(a.xy, a.closed[0])).query(b.xy)
    assert d.max() < 0.05
    np.testing.assert_allclose(cam.project(b.world(vu))[0], b.xy, atol=1e-6)


def test_cube_gives_creases_not_smooth_silhouettes_and_open_box_boundaries():
    cam = perspective(look_at([3.0, 2.5, 4.0], [0, 0, 0], [0, 1, 0]), 200, 160, 40.0)
    c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    f = np.array([[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads])
    ch = extract_chains(cam, c, f, rasterize(cam, c, f))
    assert set(np.unique(ch.kind)) == {CREASE}  # no line cuts across a face
    # the visible points all lie on the 9 visible cube edges (two barycentrics 0 or one)
    assert np.all(np.sum(ch.bary > 1e-9, axis=1) <= 2)
    top = [i for i, tri in enumerate(f) if np.all(c[tri][:, 1] > 0)]
    f2 = np.delete(f, top, axis=0)
    ch2 = extract_chains(cam, c, f2, rasterize(cam, c, f2))
    assert np.any(ch2.kind == BOUNDARY)


def fox_bind(assets):
    """The Fox's bind positions and faces (unwelded: 576 triangles of their own three vertices each)."""
    from drawover.io.load import load_character

    mesh = load_character(assets / "Fox" / "Fox.glb").mesh
    return mesh.positions, mesh.faces


def test_fox_refined_outline_stays_on_the_mesh(assets):
    v, f = fox_bind(assets)
    cam = auto_camera(v, 640, 480)
    rb = rasterize(cam, v, f)
    topo = line_topology(v, f)
    coarse = extract_chains(cam, v, f, rb, topology=topo, refine=1, kinds=(SILHOUETTE,), spacing_px=1.0)
    fine = extract_chains(cam, v, f, rb, topology=topo, kinds=(SILHOUETTE,), spacing_px=3.0)  # auto refine
    assert auto_refine(cam, v, topo) > 1 and fine.lift is not None and coarse.lift is None
    assert fine.n_points > 50
    # every point keeps its original face and barycentrics (skin weights interpolate as before) ...
    np.testing.assert_array_equal(fine.vertex, f[fine.face])
    assert np.all(fine.bary >= 0) and np.allclose(fine.bary.sum(1), 1.0)
    # ... and `world` (support + lift) is what is drawn, while the support on the flat face is close by
    xy, depth = cam.project(fine.world(v))
    np.testing.assert_allclose(xy, fine.xy, atol=1e-6)
    np.testing.assert_allclose(depth, fine.depth, rtol=1e-9)
    off = np.linalg.norm(cam.project(fine.weights(v))[0] - fine.xy, axis=1)
    assert np.median(off) < 1.5 and off.max() < 8.0, (np.median(off), off.max())  # the ears bulge most
    # the smooth silhouette follows the unrefined one (within a couple of pixels)
    d, _ = cKDTree(coarse.xy).query(fine.xy)
    assert np.median(d) < 1.5 and np.percentile(d, 90) < 4.0, (np.median(d), np.percentile(d, 90))


def corner_turning(ch, lo_deg: float = 20.0, hi_deg: float = 100.0, skip: int = 3) -> float:
    """Zigzag: degrees of turning at corners (steps turning by ``lo_deg`` to ``hi_deg``) per 100 px of chain.

    A polygonal outline turns at its corners; a smooth one turns a little at every step. Turns beyond
    ``hi_deg`` are cusps (a smooth surface's contour folds back where it goes behind itself) and the last
    ``skip`` steps at both ends of an open chain (which ends at a cusp or where it goes behind something)
    are left out: neither is a zigzag.
    """
    total, length = 0.0, 0.0
    for k in range(ch.n_chains):
        p = ch.xy[ch.chain(k)]
        length += np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        if ch.closed[k]:
            p = np.concatenate([p[-1:], p, p[:1]])
        if len(p) < 3:
            continue
        d = np.diff(p, axis=0)
        a = np.degrees(np.abs((np.diff(np.arctan2(d[:, 1], d[:, 0])) + np.pi) % (2 * np.pi) - np.pi))
        if not ch.closed[k]:
            a = a[skip : len(a) - skip]
        total += a[(a > lo_deg) & (a < hi_deg)].sum()
    return 100.0 * total / length


FOX_POSES = [(0, 0), (1, 0), (1, 8), (2, 13)]  # (clip, frame at 24 fps): Survey, Walk twice, Run


def test_fox_refine_removes_the_zigzag(assets):
    """On four posed frames of the Fox (576 triangles), the smooth-patch silhouette turns at corners less than
    half as much as the one on the flat faces (measured 0.41, 0.33, 0.56, 0.41), and it is as long."""
    from drawover.io.load import load_character
    from drawover.rig.skinning import pose_clip

    c = load_character(assets / "Fox" / "Fox.glb")
    f = c.mesh.faces
    topo = line_topology(c.mesh.positions, f)
    ratios = []
    for clip, frame in FOX_POSES:
        v = pose_clip(c, c.clip(clip, 24), np.array([frame]))[0]
        cam = auto_camera(v, 640, 480)
        rb = rasterize(cam, v, f)
        kw = dict(topology=topo, kinds=(SILHOUETTE,), spacing_px=2.0, min_length_px=10.0)
        flat = extract_chains(cam, v, f, rb, refine=1, **kw)
        smooth = extract_chains(cam, v, f, rb, **kw)  # auto refine
        assert auto_refine(cam, v, topo) > 1
        assert smooth.lengths().sum() == pytest.approx(flat.lengths().sum(), rel=0.05)
        ratios.append(corner_turning(smooth) / corner_turning(flat))
    assert max(ratios) < 0.65 and np.mean(ratios) < 0.5, np.round(ratios, 2)


def fibonacci_polyhedron(n: int):
    """A coarse polyhedral unit sphere: the convex hull of ``n`` Fibonacci points (``2n − 4`` faces, outward)."""
    from scipy.spatial import ConvexHull

    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    v = np.stack([np.sqrt(1.0 - z * z) * np.cos(phi), np.sqrt(1.0 - z * z) * np.sin(phi), z], axis=1)
    f = ConvexHull(v).simplices.astype(np.int64)
    inward = np.einsum("ij,ij->i", np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), v[f].sum(1)) < 0
    f[inward] = f[inward][:, ::-1]
    return v, f


@pytest.mark.parametrize("ortho", [False, True])
def test_coarse_sphere_silhouette_lies_on_the_true_circle(ortho):
    """160 flat faces seen ~360 px across: the facets' outline is up to 6–7 px inside the sphere's circle (4–5 px
    on average), the smooth-patch silhouette 1.25 px at most (0.5–0.6 px on average), and it is round."""
    v, f = fibonacci_polyhedron(82)
    assert len(f) == 160
    T = look_at([0.3, 0.5, 5.0], [0, 0, 0], [0, 1, 0])
    cam = orthographic(T, 480, 480, 1.4) if ortho else perspective(T, 480, 480, 30.0)
    rb = rasterize(cam, v, f)
    centre = cam.project(np.zeros((1, 3)))[0][0]
    rho = cam.fx if ortho else cam.fx / np.sqrt(np.sum(cam.eye**2) - 1.0)
    flat = extract_chains(cam, v, f, rb, refine=1)
    smooth = extract_chains(cam, v, f, rb)  # auto refine
    assert auto_refine(cam, v, line_topology(v, f)) > 1
    for ch in (flat, smooth):
        assert ch.n_chains == 1 and ch.closed[0] and ch.kind[0] == SILHOUETTE
    e_flat = np.abs(np.linalg.norm(flat.xy - centre, axis=1) - rho)
    e = np.abs(np.linalg.norm(smooth.xy - centre, axis=1) - rho)
    assert e_flat.max() > 5.0 and e.max() < 1.5 and e.mean() < 0.75, (e_flat.max(), e.max(), e.mean())
    assert e.max() < 0.25 * e_flat.max()
    # round: the facets' outline turns at its corners, the smooth one never by more than 10 degrees a pixel
    assert corner_turning(flat, lo_deg=10.0) > 10.0 and corner_turning(smooth, lo_deg=10.0) == 0.0
    # its points are on the smooth patch, near the sphere, and map back onto the flat faces
    np.testing.assert_allclose(cam.project(smooth.world(v))[0], smooth.xy, atol=1e-6)
    assert np.abs(np.linalg.norm(smooth.world(v), axis=1) - 1.0).max() < 0.01
    assert np.all(np.linalg.norm(smooth.weights(v), axis=1) < 1.0 + 1e-9)


def test_renderer_draws_chains_by_default_and_keeps_face_pairs(uv_sphere):
    cam = cam_on_z(200, 150)
    v, f = uv_sphere(32, 64)
    a = render_buffers(cam, v, f, (0.9, 0.6, 0.4, 1.0), RenderStyle(lines_only=True))
    b = render_buffers(cam, v, f, (0.9, 0.6, 0.4, 1.0), RenderStyle(lines_only=True, line_method="face-pair"))
    assert a.chains is not None and a.chains.n_chains == 1 and b.chains is None
    assert len(a.lines) > 0 and len(b.lines) > 0  # face-pair segments stay available
    assert np.mean(np.abs(a.line_coverage - b.line_coverage)) < 0.01
    with pytest.raises(ValueError, match="line_method"):
        render_buffers(cam, v, f, (1, 1, 1, 1), RenderStyle(line_method="magic"))


def test_bad_input_is_reported(uv_sphere):
    cam = cam_on_z()
    v, f = uv_sphere(8, 16)
    rb = rasterize(cam, v, f)
    with pytest.raises(ValueError, match="spacing_px"):
        extract_chains(cam, v, f, rb, spacing_px=0.0)
    with pytest.raises(ValueError, match="buffers"):
        extract_chains(cam_on_z(100, 100), v, f, rb)
    with pytest.raises(ValueError, match="refine"):
        extract_chains(cam, v, f, rb, refine=0)
