"""Anchors snapped to lines and ink, and dense pairs traced between them (stage 2).

The rendering side uses a stand-in chain set built from the renderer's face-pair lines
(:func:`~drawover.stylize.correspond.chains_from_lines`); the drawing is the rendering's own lines moved
by a known smooth 2D warp, so the true partner of every mesh point is the warp of its projection.
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from skimage.morphology import skeletonize

from drawover.demo.creature import build_creature
from drawover.demo.dance import dance_animation
from drawover.errors import BadShotError
from drawover.geometry.mesh import weld_by_position
from drawover.io.drawing import Drawing, ink_from_rgba
from drawover.rig.skinning import pose_clip
from drawover.shot import Anchor
from drawover.stylize.correspond import (
    CorrespondOptions,
    chains_from_lines,
    correspond,
    correspondence_image,
    ink_centres,
    interpolate_mesh_points,
)
from drawover.view.lines import draw_lines, line_topology
from drawover.view.render import RenderStyle, render_buffers
from drawover.view.sequence import clip_camera

FRAME = 30


def warp(p):
    """A smooth warp: a 10 px bulge over the upper body plus a gentle wave."""
    c = np.array([320.0, 200.0])
    d = p - c
    g = np.exp(-np.sum(d * d, axis=1) / (2 * 120.0**2))
    return p + 10.0 * g[:, None] * d / 120.0 + np.stack([6 * np.sin(p[:, 1] / 90), 4 * np.cos(p[:, 0] / 110)], 1)


def _drawing_of(segments, shape, width=3.0, path="synthetic.png"):
    seg = np.asarray(segments)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1) / 2.0).astype(int))
    sid = np.repeat(np.arange(len(seg)), n)
    u0 = (np.arange(n.sum()) - (np.cumsum(n) - n)[sid]) / n[sid]
    a = seg[sid, 0] + u0[:, None] * (seg[sid, 1] - seg[sid, 0])
    b = seg[sid, 0] + (u0 + 1.0 / n[sid])[:, None] * (seg[sid, 1] - seg[sid, 0])
    cov = draw_lines(np.stack([warp(a), warp(b)], axis=1), shape, width)
    rgb = np.repeat(np.round((1.0 - 0.9 * cov[..., None]) * 255).astype(np.uint8), 3, axis=2)
    ink, th = ink_from_rgba(rgb)
    rgba = np.dstack([rgb, np.full(shape, 255, np.uint8)])
    return Drawing(Path(path), rgba, ink, ink >= 0.5, skeletonize(ink >= 0.5), th, (shape[1], shape[0]))


@pytest.fixture(scope="module")
def scene():
    c = build_creature()
    c = dataclasses.replace(c, animations=(dance_animation(c.skeleton),))
    clip = c.clip(0, 24)
    cam = clip_camera(c, clip, "auto", 640, 480)
    V = pose_clip(c, clip, [FRAME])[0]
    weld = weld_by_position(c.mesh.positions)
    topo = line_topology(c.mesh.positions, c.mesh.faces, weld)
    fr = render_buffers(cam, V, c.mesh.faces, c.mesh.colors, RenderStyle(), weld=weld, topology=topo)
    chains = chains_from_lines(fr.lines, cam, V)
    drawing = _drawing_of(fr.lines.segments, (480, 640))
    return dict(c=c, clip=clip, cam=cam, V=V, weld=weld, topo=topo, fr=fr, chains=chains, drawing=drawing)


def _spread_anchors(s, n=10, seed_point=0):
    """``n`` chain points that are mesh vertices, far apart, each anchored at the warp of its projection."""
    ch = s["chains"]
    cand = np.flatnonzero(ch.bary[:, 0] > 1 - 1e-9)
    chosen = [cand[seed_point]]
    d = np.linalg.norm(ch.xy[cand] - ch.xy[cand[seed_point]], axis=1)
    while len(chosen) < n:
        k = int(np.argmax(d))
        chosen.append(cand[k])
        d = np.minimum(d, np.linalg.norm(ch.xy[cand] - ch.xy[cand[k]], axis=1))
    return [Anchor(int(ch.vertex[p, 0]), None, 0.0, tuple(map(float, warp(ch.xy[p : p + 1])[0]))) for p in chosen]


def _run(s, anchors, **kw):
    return correspond(anchors, s["chains"], s["drawing"], s["cam"], s["V"], s["fr"].buffers, topology=s["topo"],
                      weld=s["weld"], where="shot.json: examples[0].anchors", **kw)  # fmt: skip


def test_chains_from_lines_cover_the_lines(scene):
    ch = scene["chains"]
    assert ch.n_chains > 5 and ch.start[-1] == len(ch.xy) and len(ch.closed) == ch.n_chains
    # every point is its mesh point's projection
    xy = scene["cam"].project(ch.world(scene["V"]))[0]
    assert np.max(np.linalg.norm(xy - ch.xy, axis=1)) < 0.05
    # consecutive points of a chain are a segment of the lines
    seg = scene["fr"].lines.segments
    assert abs(sum(np.linalg.norm(np.diff(ch.xy[ch.chain(c)], axis=0), axis=1).sum() for c in range(ch.n_chains))
               + sum(np.linalg.norm(ch.xy[ch.start[c + 1] - 1] - ch.xy[ch.start[c]]) for c in np.flatnonzero(ch.closed))
               - np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1).sum()) < 1e-6 * len(seg) + 1e-3  # fmt: skip


def test_anchor_snaps_to_its_chain_point_and_the_ink_centre(scene):
    ch = scene["chains"]
    anchors = _spread_anchors(scene, 4)
    # move the drawing positions 3 px off the stroke, across it
    shifted = [dataclasses.replace(a, xy=(a.xy[0] + 3.0, a.xy[1])) for a in anchors]
    corr = _run(scene, shifted)
    seg = scene["fr"].lines.segments
    u = np.linspace(0.0, 1.0, 21)
    line = warp((seg[:, None, 0] + u[None, :, None] * (seg[:, None, 1] - seg[:, None, 0])).reshape(-1, 2))
    for a, snap in zip(anchors, corr.anchors, strict=True):
        p = np.flatnonzero((ch.vertex[:, 0] == a.vertex) & (ch.bary[:, 0] > 1 - 1e-9))
        assert snap.on_line and np.min(np.linalg.norm(ch.xy[p] - snap.mesh_xy, axis=1)) < 1e-9
        # snapped back onto the stroke's centre line (the warped line)
        assert np.min(np.linalg.norm(line - snap.xy, axis=1)) < 0.6
        assert np.linalg.norm(snap.xy - np.asarray(a.xy)) < 3.5 and snap.ink_snap_px <= 3.5


def test_dense_pairs_follow_the_known_warp(scene, out_dir):
    anchors = _spread_anchors(scene, 10)
    corr = _run(scene, anchors)
    true = warp(corr.mesh_xy)
    err = np.linalg.norm(corr.xy - true, axis=1)
    dense = corr.curve >= 0
    assert corr.n_pairs > 150 and sum(c.used for c in corr.curves) >= 4
    assert err[dense].mean() <= 1.5, f"mean {err[dense].mean():.2f} px"
    # pairs every 2-4 px along the mesh curve, and the mesh points are where their pixels say
    assert np.allclose(scene["cam"].project(interpolate_mesh_points(corr.vertex, corr.bary, scene["V"]))[0],
                       corr.mesh_xy, atol=0.5)  # fmt: skip
    for c in corr.curves:
        if c.used and c.pairs >= 8:
            # snapped pairs: one every 2-4 px of line (here a face-pair chain, whose points are a mesh edge
            # apart, so the spacing is at least the edge's), none in gaps of the ink
            gaps = np.linalg.norm(np.diff(corr.mesh_xy[corr.curve == c.id], axis=0), axis=1)
            assert 2.0 <= np.median(gaps) <= 8.0, (c.id, np.median(gaps))
            if c.anchors[0] >= 0:
                assert c.ink_distance_px_mean < 0.5 and 0.85 <= c.length_ratio <= 1.18
            assert c.snap_distance_px < 1.0 and c.snap_coverage > 0.5
    rep = corr.report()
    assert rep["traced_pairs"] == corr.n_pairs and json.dumps(rep)
    img = correspondence_image(scene["fr"].image, scene["drawing"], corr, "frame 30")
    assert img.shape[2] == 3 and img.dtype == np.uint8
    from drawover.io.images import write_png

    write_png(out_dir / "correspondence.png", img)


def test_correspondence_image_shows_placed_anchors_and_given_pairs():
    """Anchors used as placed (no snapping) and pairs given by another program appear in the picture."""
    from drawover.stylize.correspond import Correspondences

    H, W = 120, 160
    rgb = np.full((H, W, 3), 255, np.uint8)
    rgb[60, 20:140] = 0  # one stroke
    ink, th = ink_from_rgba(rgb)
    drawing = Drawing(Path("d.png"), np.dstack([rgb, np.full((H, W), 255, np.uint8)]), ink, ink >= 0.5,
                      skeletonize(ink >= 0.5), th, (W, H))  # fmt: skip
    n = 2
    corr = Correspondences(np.zeros((n, 3), np.int64), np.tile([1.0, 0, 0], (n, 1)),
                           np.array([[30.0, 75.0], [130.0, 75.0]]), np.array([[30.0, 105.0], [130.0, 105.0]]),
                           np.full(n, -1, np.int64), np.arange(n, dtype=np.int64))  # fmt: skip
    plain = correspondence_image(np.full((H, W, 3), 255, np.uint8), drawing, corr, "t")
    given = (np.array([[80.0, 110.0]]), np.array([[80.0, 70.0]]))  # below the legend
    img = correspondence_image(np.full((H, W, 3), 255, np.uint8), drawing, corr, "t", given=given)
    s = 2  # drawn at twice the size

    def near(im, xy, rgb, tol=40):
        x, y = int(xy[0] * s), int(xy[1] * s)
        patch = im[y - 3 : y + 4, x - 3 : x + 4].reshape(-1, 3).astype(int)
        return np.any(np.abs(patch - np.asarray(rgb)).max(axis=1) < tol)

    orange, green = (237, 115, 13), (13, 166, 64)
    for m_xy, d_xy in zip(corr.mesh_xy, corr.xy, strict=True):
        assert near(plain, m_xy, orange) and near(plain, d_xy, green)  # both ends of each placed anchor
    def purplish(im, xy):  # the tick is drawn half-transparent: judge the hue
        x, y = int(xy[0] * s), int(xy[1] * s)
        p = im[y - 3 : y + 4, x - 3 : x + 4].reshape(-1, 3).astype(int)
        return np.any((p[:, 0] - p[:, 1] > 40) & (p[:, 2] - p[:, 1] > 60))

    assert purplish(img, (80.0, 90.0)) and not purplish(plain, (80.0, 90.0))  # the given pair's tick


def test_anchor_on_a_hidden_point_is_an_error(scene):
    cam, V = scene["cam"], scene["V"]
    depth = cam.project(V)[1]
    hidden = int(np.argmax(depth))  # the far side of the character
    anchors = _spread_anchors(scene, 3) + [Anchor(hidden, None, 0.0, (300.0, 200.0))]
    with pytest.raises(BadShotError, match=r"examples\[0\]\.anchors\[3\]: .*hidden"):
        _run(scene, anchors)


def test_two_anchors_at_the_same_place_is_an_error(scene):
    a = _spread_anchors(scene, 3)
    twin = dataclasses.replace(a[1], vertex=None, edge=(a[1].vertex, int(scene["c"].mesh.faces[0, 0])), t=0.0)
    with pytest.raises(BadShotError, match=r"anchors\[1\] and .*anchors\[3\].*same place"):
        _run(scene, a + [twin])


def test_no_ink_near_an_anchor_is_an_error(scene):
    a = _spread_anchors(scene, 3)
    far = dataclasses.replace(a[2], xy=(5.0, 470.0))  # an empty corner of the drawing
    with pytest.raises(BadShotError, match=r"anchors\[2\]: no ink within 10 px"):
        _run(scene, [a[0], a[1], far])


def test_anchor_away_from_every_line_is_reported_not_moved(scene):
    ch, cam, V = scene["chains"], scene["cam"], scene["V"]
    xy, depth = cam.project(V)
    from scipy.spatial import cKDTree

    from drawover.view.lines import _visible

    d_line = cKDTree(ch.xy).query(xy)[0]
    n = len(V)
    vis = _visible(xy, depth, 3.0 * depth / cam.fx, np.full(n, -2), np.full(n, -2), np.ones(n, bool),
                   scene["fr"].buffers.depth, scene["fr"].buffers.face_id)  # fmt: skip
    inner = int(np.flatnonzero(vis & (d_line > 25.0))[0])  # a visible point in the middle of the body
    ink_xy = scene["drawing"].skeleton_xy
    target = ink_xy[np.argmin(np.linalg.norm(ink_xy - warp(xy[inner : inner + 1]), axis=1))]
    anchors = _spread_anchors(scene, 3) + [Anchor(inner, None, 0.0, tuple(map(float, target)))]
    corr = _run(scene, anchors)
    assert [w.kind for w in corr.warnings] == ["no_line_near"] and corr.warnings[0].anchors == (3,)
    assert "anchors[3]" in corr.warnings[0].message
    snap = corr.anchors[3]
    assert not snap.on_line and np.allclose(snap.mesh_xy, xy[inner])  # kept where it was placed
    assert all(3 not in c.anchors for c in corr.curves)


def test_no_anchors_gives_nothing(scene):
    corr = _run(scene, [])
    assert len(corr) == 0 and corr.n_pairs == 0 and corr.report()["curves"] == []


def test_options_pair_spacing(scene):
    anchors = _spread_anchors(scene, 6)
    a = _run(scene, anchors, options=CorrespondOptions(spacing_px=2.0, refine_radius_px=()))
    b = _run(scene, anchors, options=CorrespondOptions(spacing_px=4.0, refine_radius_px=()))
    assert a.n_pairs > 1.6 * b.n_pairs
    # snapped pairs are line points, so on this stand-in chain set (a point per mesh edge crossed, often
    # more than 2 px apart) a finer spacing gives more pairs, though not proportionally
    a = _run(scene, anchors, options=CorrespondOptions(spacing_px=2.0))
    b = _run(scene, anchors, options=CorrespondOptions(spacing_px=4.0))
    assert a.n_pairs > 1.1 * b.n_pairs


def test_refinement_removes_the_slide_of_arc_length_pairing(scene):
    """Warp-and-snap refinement against the traced (arc-length) pairs alone, on the same anchors."""
    anchors = _spread_anchors(scene, 10)
    traced = _run(scene, anchors, options=CorrespondOptions(refine_radius_px=()))
    refined = _run(scene, anchors)

    def err(c):
        return np.linalg.norm(c.xy - warp(c.mesh_xy), axis=1)[c.curve >= 0]

    assert refined.n_pairs > traced.n_pairs  # lines beyond the anchors' curves are snapped too
    assert err(refined).mean() <= 0.6 and err(refined).mean() < 0.7 * err(traced).mean()
    assert np.percentile(err(refined), 95) <= 1.5
    # the anchors are kept exactly and come first
    n = len(anchors)
    np.testing.assert_array_equal(refined.anchor[:n], np.arange(n))
    np.testing.assert_allclose(refined.xy[:n], traced.xy[:n])
    assert json.dumps(refined.report())


def test_ink_centres_lie_in_the_middle_of_thick_strokes():
    H, W = 120, 160
    t = np.linspace(0.0, 1.0, 200)
    line = np.stack([20 + 120 * t, 60 + 25 * np.sin(3.0 * t)], axis=1)  # a gentle curve
    seg = np.stack([line[:-1], line[1:]], axis=1)
    for width in (1.5, 3.0, 6.0):
        cov = draw_lines(seg, (H, W), width)
        rgb = np.repeat(np.round((1.0 - 0.9 * cov[..., None]) * 255).astype(np.uint8), 3, axis=2)
        ink, th = ink_from_rgba(rgb)
        d = Drawing(Path("c.png"), np.dstack([rgb, np.full((H, W), 255, np.uint8)]), ink, ink >= 0.5,
                    skeletonize(ink >= 0.5), th, (W, H))  # fmt: skip
        c = ink_centres(d)
        from scipy.spatial import cKDTree

        dense = np.stack([np.interp(np.linspace(0, 1, 4000), t, line[:, 0]),
                          np.interp(np.linspace(0, 1, 4000), t, line[:, 1])], axis=1)  # fmt: skip
        dist, k = cKDTree(dense).query(c.xy)
        inner = (c.xy[:, 0] > 30) & (c.xy[:, 0] < 130)  # away from the round caps
        assert dist[inner].mean() < 0.25, (width, dist[inner].mean())
        tang = np.gradient(dense, axis=0)[k]
        tang /= np.linalg.norm(tang, axis=1, keepdims=True)
        assert np.median(np.abs(np.einsum("pc,pc->p", tang, c.tangent))[inner]) > 0.98
        assert np.all(c.component == 0)  # one stroke, one blob


def test_snapping_skips_gaps_and_interior_strokes(scene):
    """Erase a piece of a stroke and draw a hatch inside the body: no pair lands in the gap or on the hatch."""
    d0 = scene["drawing"]
    anchors = _spread_anchors(scene, 10)
    corr0 = _run(scene, anchors)
    # a gap: erase the ink around one snapped pair in the middle of a long line
    rgb = d0.rgba[..., :3].copy()
    far = corr0.xy[corr0.curve >= 0]
    g = far[len(far) // 2]
    yy, xx = np.mgrid[0:480, 0:640]
    rgb[(xx + 0.5 - g[0]) ** 2 + (yy + 0.5 - g[1]) ** 2 < 6.0**2] = 255
    # an interior hatch: a short stroke inside the body, at least 12 px from every line
    inside = scene["fr"].buffers.face_id >= 0
    from scipy.ndimage import distance_transform_edt

    line_px = np.zeros((480, 640), bool)
    q = np.clip(np.floor(warp(scene["chains"].xy)).astype(int), 0, [639, 479])
    line_px[q[:, 1], q[:, 0]] = True
    ok = np.argwhere(inside & (distance_transform_edt(~line_px) > 16) & (distance_transform_edt(inside) > 16))
    r0, c0 = ok[len(ok) // 2]
    rgb[r0 - 1 : r0 + 2, c0 - 6 : c0 + 7] = 20
    ink, th = ink_from_rgba(rgb)
    d = Drawing(Path("gap.png"), np.dstack([rgb, np.full((480, 640), 255, np.uint8)]), ink, ink >= 0.5,
                skeletonize(ink >= 0.5), th, (640, 480))  # fmt: skip
    corr = correspond(anchors, scene["chains"], d, scene["cam"], scene["V"], scene["fr"].buffers,
                      topology=scene["topo"], weld=scene["weld"])  # fmt: skip
    xy = corr.xy[corr.curve >= 0]
    assert np.min(np.linalg.norm(xy - g, axis=1)) > 4.0  # nothing in the erased gap
    assert np.min(np.linalg.norm(xy - [c0 + 0.5, r0 + 0.5], axis=1)) > 8.0  # nothing on the hatch
    err = np.linalg.norm(corr.xy - warp(corr.mesh_xy), axis=1)[corr.curve >= 0]
    assert err.mean() <= 0.6


@pytest.mark.parametrize("extent", [(97.0, 61.0), (61.0, 97.0)], ids=["wide", "tall"])
def test_smooth_field_fit_is_the_regularised_least_squares_solution(extent):
    """``_SmoothField.fit`` (banded normal equations summed in compiled code) against the same problem built
    densely here from the B-spline and bending formulas and solved with numpy; wide and tall lattices (the
    unknowns are ordered along the shorter side)."""
    from drawover.stylize.correspond import _SmoothField

    rng = np.random.default_rng(5)
    pts = rng.uniform([3.0, 5.0], extent, (60, 2))
    h, bending = 16.0, 3.0
    field = _SmoothField(pts, h, bending)
    a_xy, a_d = pts[:4], rng.normal(0, 4, (4, 2))
    l_xy = pts[4:]
    th = rng.uniform(0, np.pi, len(l_xy))
    l_n = np.stack([np.cos(th), np.sin(th)], 1)
    l_b, l_w = rng.normal(0, 2, len(l_xy)), rng.uniform(0.3, 1.0, len(l_xy))
    field.fit(a_xy, a_d, 20.0, l_xy, l_n, l_b, l_w)

    nx, ny, lo = field.nx, field.ny, field.lo
    n = nx * ny

    def row(p):  # the 16 lattice weights of a point, cubic uniform B-spline
        u = (p - lo) / h
        i0 = np.floor(u).astype(int)
        t = u - i0
        B = lambda s: np.array([(1 - s) ** 3, 3 * s**3 - 6 * s**2 + 4, -3 * s**3 + 3 * s**2 + 3 * s + 1, s**3]) / 6  # noqa: E731
        r = np.zeros(n)
        for a, by in enumerate(B(t[1])):
            for b, bx in enumerate(B(t[0])):
                r[(i0[1] + a) * nx + i0[0] + b] += by * bx
        return r

    A, b, w = [], [], []
    for p, d in zip(a_xy, a_d, strict=True):
        for c in range(2):
            r = np.zeros(2 * n)
            r[c * n : (c + 1) * n] = row(p)
            A.append(r), b.append(d[c]), w.append(20.0)
    for p, nrm, bb, ww in zip(l_xy, l_n, l_b, l_w, strict=True):
        A.append(np.concatenate([nrm[0] * row(p), nrm[1] * row(p)])), b.append(bb), w.append(ww)
    A, b, w = np.array(A), np.array(b), np.array(w)
    # bending: squared second differences along x and y and sqrt(2) x the mixed first differences
    ops = []
    for iy in range(ny):
        for ix in range(nx - 2):
            r = np.zeros(n)
            r[iy * nx + ix], r[iy * nx + ix + 1], r[iy * nx + ix + 2] = 1, -2, 1
            ops.append(r)
    for iy in range(ny - 2):
        for ix in range(nx):
            r = np.zeros(n)
            r[iy * nx + ix], r[(iy + 1) * nx + ix], r[(iy + 2) * nx + ix] = 1, -2, 1
            ops.append(r)
    for iy in range(ny - 1):
        for ix in range(nx - 1):
            r = np.zeros(n)
            r[iy * nx + ix], r[iy * nx + ix + 1], r[(iy + 1) * nx + ix], r[(iy + 1) * nx + ix + 1] = 1, -1, -1, 1
            ops.append(np.sqrt(2.0) * r)
    Rop = np.array(ops)
    R = Rop.T @ Rop
    scale = w.sum() / n
    M = A.T @ (w[:, None] * A) + bending * scale * np.kron(np.eye(2), R) + 1e-6 * scale * np.eye(2 * n)
    want = np.linalg.solve(M, A.T @ (w * b)).reshape(2, n)
    np.testing.assert_allclose(field.coef, want, rtol=1e-7, atol=1e-9)
