"""Multilevel B-spline FFD: BA pass, reproduction of known fields, injectivity (DESIGN §4 (3))."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drawover.stylize.mba import (
    INJECTIVE_FRACTION,
    FFDLevel,
    FFDWarp,
    ba_pass,
    fit_injective_ffd,
    fit_summed_mba,
)

# --- plain references, written from the formulas, with explicit loops -------------------------------------


def ref_basis(s: float) -> list[float]:
    """Uniform cubic B-spline basis (Lee, Wolberg, Shin 1997, eq. 2)."""
    return [(1 - s) ** 3 / 6, (3 * s**3 - 6 * s**2 + 4) / 6, (-3 * s**3 + 3 * s**2 + 3 * s + 1) / 6, s**3 / 6]


def ref_ba(points, disp, rho, origin, h, ny, nx):
    """BA pass by loops over points and over the 16 controls of each."""
    num = {}
    den = {}
    for (x, y), z, r in zip(points, disp, rho, strict=True):
        ux, uy = (x - origin[0]) / h, (y - origin[1]) / h
        i, j = math.floor(ux), math.floor(uy)
        bs, bt = ref_basis(ux - i), ref_basis(uy - j)
        sum_w2 = sum((bs[k] * bt[m]) ** 2 for k in range(4) for m in range(4))
        for k in range(4):
            for m in range(4):
                w = bs[k] * bt[m]
                phi = [w * z[0] / sum_w2, w * z[1] / sum_w2]
                key = (j + m, i + k)
                num.setdefault(key, [0.0, 0.0])
                num[key][0] += r * w * w * phi[0]
                num[key][1] += r * w * w * phi[1]
                den[key] = den.get(key, 0.0) + r * w * w
    out = np.zeros((ny + 3, nx + 3, 2))
    for a in range(ny + 3):
        for b in range(nx + 3):
            if den.get((a, b), 0.0) > 0:
                out[a, b] = [num[(a, b)][0] / den[(a, b)], num[(a, b)][1] / den[(a, b)]]
    return out


def ref_displacement(level: FFDLevel, x: float, y: float) -> np.ndarray:
    ny, nx = level.control.shape[0] - 3, level.control.shape[1] - 3
    ux, uy = (x - level.origin[0]) / level.spacing, (y - level.origin[1]) / level.spacing
    i, j = math.floor(ux), math.floor(uy)
    if not (0 <= i < nx and 0 <= j < ny):
        return np.zeros(2)
    bs, bt = ref_basis(ux - i), ref_basis(uy - j)
    return sum(bs[k] * bt[m] * level.control[j + m, i + k] for k in range(4) for m in range(4))


def grid(x0: float, x1: float, y0: float, y1: float, step: float) -> np.ndarray:
    xs, ys = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step))
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


# --- BA pass and level evaluation --------------------------------------------------------------------------


def test_ba_pass_matches_loop_reference():
    origin, h, ny, nx = np.array([10.0, -5.0]), 8.0, 4, 5
    # five points, two of them sharing controls, one right on a lattice line, with weights
    pts = np.array([[17.0, 3.0], [19.5, 4.0], [26.0, 11.0], [41.3, 20.7], [34.0, 3.0]])
    disp = np.array([[1.0, -2.0], [3.0, 0.5], [-4.0, 2.0], [0.7, 0.1], [2.0, 2.0]])
    rho = np.array([1.0, 0.25, 0.6, 1.0, 2.0])
    got = ba_pass(pts, disp, rho, origin, h, (ny, nx))
    want = ref_ba(pts, disp, rho, origin, h, ny, nx)
    assert got.shape == (ny + 3, nx + 3, 2)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    # untouched controls are exactly zero
    assert np.count_nonzero(np.abs(want).sum(-1) == 0) > 0


def test_single_point_ba_is_exact_at_the_point():
    # Lee et al.: with one point, the BA solution interpolates it exactly.
    pts, disp = np.array([[23.3, 17.9]]), np.array([[5.0, -3.0]])
    ctrl = ba_pass(pts, disp, None, np.zeros(2), 10.0, (5, 5))
    level = FFDLevel(np.zeros(2), 10.0, ctrl)
    np.testing.assert_allclose(level.displacement(pts), disp, atol=1e-12)


def test_level_displacement_matches_formula_and_is_identity_outside():
    rng = np.random.default_rng(3)
    level = FFDLevel(np.array([-12.0, 7.0]), 6.0, rng.normal(size=(7, 9, 2)))
    pts = np.concatenate([rng.uniform([-20, 0], [40, 40], (40, 2)), [[-12.0, 7.0], [17.999, 30.99], [100, 100]]])
    want = np.array([ref_displacement(level, x, y) for x, y in pts])
    np.testing.assert_allclose(level.displacement(pts), want, atol=1e-12)


def test_composed_warp_moves_each_point_through_every_level_in_turn():
    """``FFDWarp.apply`` (compiled) against the textbook composition of :func:`ref_displacement`."""
    rng = np.random.default_rng(8)
    levels = (
        FFDLevel(np.array([-30.0, -20.0]), 32.0, rng.normal(0, 5, (6, 8, 2))),
        FFDLevel(np.array([4.0, -6.0]), 8.0, rng.normal(0, 1.5, (12, 15, 2))),
        FFDLevel(np.array([10.0, 10.0]), 4.0, rng.normal(0, 0.8, (9, 11, 2))),
    )
    warp = FFDWarp(levels)
    pts = np.concatenate([rng.uniform(-40, 160, (80, 2)), [[10.0, 10.0], [500.0, -500.0]]])
    want = []
    for x, y in pts:
        q = np.array([x, y])
        for level in levels:
            q = q + ref_displacement(level, *q)
        want.append(q)
    np.testing.assert_allclose(warp.apply(pts), np.array(want), atol=1e-12)
    np.testing.assert_array_equal(FFDWarp(()).apply(pts), pts)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(4)
    p = rng.uniform(20, 180, (60, 2))
    warp = fit_injective_ffd(p, p + rng.normal(0, 6, p.shape), finest_spacing=8.0)
    summed = fit_summed_mba(p, p + rng.normal(0, 6, p.shape), finest_spacing=8.0)
    q = rng.uniform(0, 200, (50, 2))
    eps = 1e-4
    for w in (warp, summed):
        fd = np.stack(
            [(w.apply(q + [eps, 0]) - w.apply(q - [eps, 0])) / (2 * eps),
             (w.apply(q + [0, eps]) - w.apply(q - [0, eps])) / (2 * eps)], axis=2,
        )  # fmt: skip
        np.testing.assert_allclose(w.jacobian(q), fd, atol=1e-6)
        np.testing.assert_allclose(w.jacobian_det(q), np.linalg.det(fd), atol=1e-5)


# --- fitting -------------------------------------------------------------------------------------------------


def smooth_field(p: np.ndarray) -> np.ndarray:
    """A gentle rotation about the image centre plus a radial bulge (max about 15 px over 640x480)."""
    d = p - [320.0, 240.0]
    a = 0.04
    rot = np.stack([np.cos(a) * d[:, 0] - np.sin(a) * d[:, 1], np.sin(a) * d[:, 0] + np.cos(a) * d[:, 1]], 1) - d
    bulge = 10.0 * d / 150.0 * np.exp(-(d**2).sum(1) / (2 * 120.0**2))[:, None]
    return rot + bulge


def test_reproduces_a_known_smooth_deformation():
    rng = np.random.default_rng(0)
    p = rng.uniform([20, 20], [620, 460], (300, 2))
    assert 10 < np.abs(smooth_field(p)).max() < 20
    warp = fit_injective_ffd(p, p + smooth_field(p), finest_spacing=4.0)
    err_data = np.linalg.norm(warp.apply(p) - p - smooth_field(p), axis=1)
    assert err_data.max() <= 0.1
    q = rng.uniform([60, 60], [580, 420], (3000, 2))  # held out, inside the sampled region
    err = np.linalg.norm(warp.apply(q) - q - smooth_field(q), axis=1)
    assert err.mean() < 0.1
    assert err.max() < 0.5
    assert np.all(warp.jacobian_det(q) > 0)


def test_large_translation_is_reached_through_repeats():
    # 60 px, far beyond one level's clamp at the data's own scale: repeats and coarse levels carry it.
    rng = np.random.default_rng(1)
    p = rng.uniform(200, 260, (40, 2))
    warp = fit_injective_ffd(p, p + [60.0, -45.0])
    np.testing.assert_allclose(warp.apply(p), p + [60.0, -45.0], atol=0.1)
    for level in warp.levels:
        assert np.abs(level.control).max() <= INJECTIVE_FRACTION * level.spacing + 1e-12


def test_no_data_is_identity_and_far_points_do_not_move():
    p = np.array([[1.0, 2.0], [300.0, 400.0]])
    assert fit_injective_ffd(np.zeros((0, 2)), np.zeros((0, 2))).levels == ()
    np.testing.assert_array_equal(fit_injective_ffd(p, p, np.zeros(2)).apply(p), p)
    warp = fit_injective_ffd(np.array([[100.0, 100.0]]), np.array([[105.0, 98.0]]))
    far = np.array([[100.0, 100.0 + 10 * warp.levels[0].spacing], [-1e4, 5.0]])
    np.testing.assert_array_equal(warp.apply(far), far)
    np.testing.assert_array_equal(warp.jacobian(far), np.broadcast_to(np.eye(2), (2, 2, 2)))


def test_weights_decide_between_competing_points():
    # two points on the same controls pull opposite ways: the pair follows the heavier one
    p = np.array([[100.0, 100.0], [101.0, 100.0]])
    t = p + [[0.0, 6.0], [0.0, -6.0]]

    def mean_dy(w0: float, w1: float) -> float:
        return float((fit_injective_ffd(p, t, np.array([w0, w1]), finest_spacing=8.0).apply(p) - p)[:, 1].mean())

    assert mean_dy(4.0, 1.0) > 1.0
    assert mean_dy(1.0, 4.0) < -1.0
    assert abs(mean_dy(1.0, 1.0)) < 0.1  # not exactly 0: the two sit differently on the lattice


def test_rejects_bad_input():
    p = np.zeros((3, 2))
    with pytest.raises(ValueError, match="shape"):
        fit_injective_ffd(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="targets"):
        fit_injective_ffd(p, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="non-negative"):
        fit_injective_ffd(p, p, np.array([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="finite"):
        fit_injective_ffd(p, np.full((3, 2), np.nan))
    with pytest.raises(ValueError, match="finest_spacing"):
        fit_injective_ffd(p, p, finest_spacing=0.0)


# --- injectivity ---------------------------------------------------------------------------------------------

SIZE = 200.0
DENSE = grid(-40, SIZE + 40, -40, SIZE + 40, 1.5)  # the image and a margin, every 1.5 px


@st.composite
def correspondence_sets(draw):
    """Random points with large random displacements, plus close pairs pulled across each other."""
    seed = draw(st.integers(0, 2**32 - 1))
    n = draw(st.integers(1, 40))
    n_pairs = draw(st.integers(0, 6))
    amp = draw(st.sampled_from([5.0, 30.0, 80.0]))
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, SIZE, (n, 2))
    z = rng.uniform(-amp, amp, (n, 2))
    c = rng.uniform(10, SIZE - 10, (n_pairs, 2))
    gap = rng.uniform(0.5, 4.0, (n_pairs, 1)) * rng.normal(size=(n_pairs, 2))
    pull = rng.uniform(-amp, amp, (n_pairs, 2))
    p = np.concatenate([p, c, c + gap])
    z = np.concatenate([z, pull, -pull])
    w = rng.uniform(0.05, 1.0, len(p))
    return p, p + z, w


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=correspondence_sets(), finest=st.sampled_from([4.0, 8.0]))
def test_injective_ffd_never_folds(data, finest):
    p, t, w = data
    warp = fit_injective_ffd(p, t, w, finest_spacing=finest)
    for level in warp.levels:
        assert np.abs(level.control).max() <= INJECTIVE_FRACTION * level.spacing + 1e-12
    det = warp.jacobian_det(DENSE)
    assert det.min() > 0.0, f"fold: det {det.min():.3g} at {DENSE[det.argmin()]}"


def folding_example() -> tuple[np.ndarray, np.ndarray]:
    """A seeded case: a row of points whose neighbours are pulled 30 px across each other."""
    rng = np.random.default_rng(7)
    x = np.arange(40.0, 160.0, 6.0)
    p = np.stack([x, np.full_like(x, 100.0) + rng.uniform(-2, 2, len(x))], axis=1)
    z = np.stack([np.where(np.arange(len(x)) % 2 == 0, 30.0, -30.0), rng.uniform(-10, 10, len(x))], axis=1)
    return p, p + z


def test_summed_mba_folds_where_the_injective_ffd_does_not():
    p, t = folding_example()
    summed = fit_summed_mba(p, t)
    composed = fit_injective_ffd(p, t)
    assert summed.jacobian_det(DENSE).min() < 0.0  # plain MBA folds: the test above can fail
    assert composed.jacobian_det(DENSE).min() > 0.0
    # and the summed one does fit the (impossible without folding) data much more closely
    assert np.abs(summed.apply(p) - t).max() < np.abs(composed.apply(p) - t).max()


def test_warped_grid_keeps_its_orientation():
    # independent of the Jacobian code: a 60 px shove of a cluster, the warped triangles of a 2 px grid
    # reaching past the warp's support all keep their orientation (a fold would flip some)
    rng = np.random.default_rng(1)
    p = rng.uniform(80, 120, (30, 2))
    warp = fit_injective_ffd(p, p + [60.0, -45.0])
    assert np.abs(warp.apply(p) - p - [60.0, -45.0]).max() < 0.1
    xs = np.arange(-200.0, 400.0 + 1e-9, 2.0)
    g = grid(-200, 400, -200, 400, 2.0)
    wg = warp.apply(g).reshape(len(xs), len(xs), 2)
    edge = (np.abs(g - 100.0) > 299.0).any(axis=1)
    np.testing.assert_array_equal(wg.reshape(-1, 2)[edge], g[edge])  # the warp is the identity out there
    a, b, c, d = wg[:-1, :-1], wg[:-1, 1:], wg[1:, :-1], wg[1:, 1:]

    def cross(o, u, v):
        return (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) - (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0])

    assert cross(a, b, c).min() > 0 and cross(d, c, b).min() > 0


def test_one_pass_over_two_groups_is_two_passes_over_one():
    """The batched BA scatter (each group on its own lattice) against :func:`ba_pass` run per group."""
    from drawover.stylize.mba import _ba_controls

    rng = np.random.default_rng(12)
    pa, pb = rng.uniform(0, 50, (40, 2)), rng.uniform(100, 170, (55, 2))
    da, db = rng.normal(0, 2, pa.shape), rng.normal(0, 2, pb.shape)
    wa, wb = rng.uniform(0.1, 1, 40), rng.uniform(0.1, 1, 55)
    origin = np.array([[-10.0, -8.0], [95.0, 96.0]])
    cells = np.array([[8, 9], [11, 10]])  # (ny, nx)
    sizes = (cells[:, 0] + 3) * (cells[:, 1] + 3)
    base = np.array([0, sizes[0]])
    got = _ba_controls(np.concatenate([pa, pb]), np.concatenate([da, db]), np.concatenate([wa, wb]),
                       np.repeat([0, 1], [40, 55]), origin, cells, base, 8.0, int(sizes.sum()))  # fmt: skip
    want_a = ba_pass(pa, da, wa, origin[0], 8.0, tuple(cells[0]))
    want_b = ba_pass(pb, db, wb, origin[1], 8.0, tuple(cells[1]))
    np.testing.assert_allclose(got[: sizes[0]], want_a.reshape(-1, 2), atol=1e-12)
    np.testing.assert_allclose(got[sizes[0] :], want_b.reshape(-1, 2), atol=1e-12)
    with pytest.raises(ValueError, match="same length"):
        ba_pass(pa, da, wa[:3], origin[0], 8.0, tuple(cells[0]))


def test_a_nan_point_is_outside_every_lattice():
    """NaN data do not touch the controls the other points fit, and a NaN coordinate is left as it is."""
    rng = np.random.default_rng(13)
    p = rng.uniform(0, 60, (50, 2))
    d = rng.normal(0, 2, p.shape)
    clean = ba_pass(p, d, None, np.array([-8.0, -8.0]), 8.0, (9, 9))
    dirty = ba_pass(np.concatenate([p, [[np.nan, np.nan], [1.0, np.nan]]]), np.concatenate([d, [[5.0, 5.0]] * 2]),
                    None, np.array([-8.0, -8.0]), 8.0, (9, 9))  # fmt: skip
    np.testing.assert_array_equal(dirty, clean)
    warp = fit_injective_ffd(p, p + d)
    out = warp.apply(np.array([[1.0, np.nan], [30.0, 30.0]]))
    assert out[0, 0] == 1.0 and np.isnan(out[0, 1]) and np.all(np.isfinite(out[1]))
