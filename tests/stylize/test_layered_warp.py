"""Multi-layer warp: one injective FFD per bone, blended per vertex by skin weights (paper §3.4)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drawover.errors import BadShotError
from drawover.stylize.layered_warp import dense_weights, fit_layers
from drawover.stylize.mba import INJECTIVE_FRACTION, fit_injective_ffd

SIZE = (320, 240)


def line(x0, y0, x1, y1, n):
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) * np.array([x0, y0]) + t * np.array([x1, y1])


def one_hot(n, bone, n_bones=3):
    w = np.zeros((n, n_bones))
    w[:, bone] = 1.0
    return w


def crossing_arms():
    """Bone 0's line and bone 1's line run side by side 3 px apart and are pulled 8 px across each other
    (bone 0 in front, say, passing over bone 1 in the drawing)."""
    a = line(100, 100, 220, 100, 41)
    b = line(100, 103, 220, 103, 41)
    r = np.concatenate([a, b])
    x = np.concatenate([a + [0, 8.0], b + [0, -8.0]])
    w = np.concatenate([one_hot(41, 0), one_hot(41, 1)])
    return r, x, w


def test_each_bone_follows_its_own_correspondences():
    r, x, w = crossing_arms()
    warp = fit_layers(r, x, w, SIZE)
    assert warp.layers[0] is not None and warp.layers[1] is not None and warp.layers[2] is None
    # a vertex on bone 0 at bone 0's line moves with bone 0, one on bone 1 three pixels away the other way
    p = np.array([[160.0, 100.0], [160.0, 103.0], [130.0, 101.5]])
    d0 = warp.disparity(p, one_hot(3, 0))
    d1 = warp.disparity(p, one_hot(3, 1))
    np.testing.assert_allclose(d0[0], [0, 8.0], atol=0.1)
    np.testing.assert_allclose(d1[1], [0, -8.0], atol=0.1)
    # weight 1 on a bone: exactly that layer's warp
    np.testing.assert_allclose(d0, warp.layers[0].apply(p) - p, atol=1e-9)
    np.testing.assert_allclose(d1, warp.layers[1].apply(p) - p, atol=1e-9)
    # 0.5 / 0.5: the average of the two layers
    half = np.tile([0.5, 0.5, 0.0], (3, 1))
    np.testing.assert_allclose(warp.disparity(p, half), 0.5 * (d0 + d1), atol=1e-9)
    # rows need not be normalised
    np.testing.assert_allclose(warp.disparity(p, 3.0 * half), 0.5 * (d0 + d1), atol=1e-9)


def test_bone_without_correspondences_leaves_its_vertices_in_place():
    r, x, w = crossing_arms()
    warp = fit_layers(r, x, w, SIZE)
    p = np.array([[160.0, 100.0], [10.0, 10.0], [-500.0, 900.0]])  # anywhere, hidden or off-image
    np.testing.assert_array_equal(warp.disparity(p, one_hot(3, 2)), np.zeros((3, 2)))
    np.testing.assert_array_equal(warp.disparity(p, np.zeros((3, 3))), np.zeros((3, 2)))
    # and a vertex 0.25 on it gets three quarters of the other layer's pull
    mix = np.tile([0.75, 0.0, 0.25], (3, 1))
    np.testing.assert_allclose(warp.disparity(p, mix), 0.75 * warp.disparity(p, one_hot(3, 0)), atol=1e-12)


def test_single_mode_blends_in_the_warp_not_in_the_vertices():
    # Figure 6: one warp for everything has to compromise between the two arms; the layers do not
    r, x, w = crossing_arms()
    layered = fit_layers(r, x, w, SIZE)
    single = fit_layers(r, x, w, SIZE, mode="single")
    assert single.mode == "single" and len(single.layers) == 1
    p = np.array([[160.0, 100.0], [160.0, 103.0]])
    dl = np.stack([layered.disparity(p[:1], one_hot(1, 0))[0], layered.disparity(p[1:], one_hot(1, 1))[0]])
    ds = single.disparity(p, np.stack([one_hot(1, 0)[0], one_hot(1, 1)[0]]))
    np.testing.assert_allclose(dl, [[0, 8.0], [0, -8.0]], atol=0.1)
    # one injective warp cannot pass two lines 3 px apart across each other: it compromises
    assert np.abs(ds - dl).max() > 4.0
    assert ds[0, 1] < ds[1, 1] + 3.0
    # the single warp ignores skin weights: a vertex's disparity depends on its position only
    np.testing.assert_array_equal(single.disparity(p, one_hot(2, 2)), single.disparity(p))
    np.testing.assert_allclose(single.disparity(p), single.layers[0].apply(p) - p, atol=1e-9)


def test_zero_disparity_support_stays_put():
    # bone 0 is drawn differently at its left end only; its right-end lines carry no anchor
    drawn = line(60, 120, 120, 120, 25)
    sup = line(140, 120, 230, 120, 31)
    r, x = drawn, drawn + [0.0, -12.0]
    w = one_hot(len(r), 0, 2)
    free = fit_layers(r, x, w, SIZE)
    held = fit_layers(r, x, w, SIZE, support=sup, support_weights=one_hot(len(sup), 0, 2))
    # without support the layer drags the whole bone (a lone pull is met everywhere near it) ...
    assert np.abs(free.disparity(sup, one_hot(len(sup), 0, 2))).max() > 2.0
    # ... with it, the right end stays within 0.5 px and the left end still meets the drawing
    assert np.abs(held.disparity(sup, one_hot(len(sup), 0, 2))).max() <= 0.5
    np.testing.assert_allclose(held.apply(r, w), x, atol=0.1)
    # support on a bone no correspondence reaches changes nothing
    other = fit_layers(r, x, w, SIZE, support=sup, support_weights=one_hot(len(sup), 1, 2))
    assert other.layers[1] is None


def test_correspondence_weights_are_data_weights():
    # a point shared 0.5/0.5 by two bones is fitted by both layers (nothing competes), so it lands exactly
    r = np.array([[100.0, 100.0], [200.0, 100.0], [150.0, 150.0]])
    x = r + [[5.0, 0.0], [-5.0, 3.0], [2.0, -4.0]]
    w = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    warp = fit_layers(r, x, w, SIZE)
    np.testing.assert_allclose(warp.apply(r, w), x, atol=0.05)
    # min_weight: a weight at or below it does not tie a point to a layer
    w2 = np.array([[1.0, 0.0], [0.0, 1.0], [0.995, 0.005]])
    warp2 = fit_layers(r, x, w2, SIZE)
    layer1 = warp2.layers[1]
    np.testing.assert_allclose(layer1.apply(r[2:]) - r[2:], fit_injective_ffd(r[1:2], x[1:2]).apply(r[2:]) - r[2:])


def test_packed_evaluation_matches_each_layer():
    rng = np.random.default_rng(5)
    n, nb = 200, 5
    r = rng.uniform(20, [300, 220], (n, 2))
    x = np.clip(r + rng.normal(0, 6, r.shape), 0, [320, 240])
    w = rng.dirichlet(np.ones(nb) * 0.3, n) * (rng.uniform(0, 1, (n, 1)) < 0.9)
    warp = fit_layers(r, x, w, SIZE, finest_spacing=6.0)
    p = rng.uniform(-50, 370, (500, 2))
    pw = rng.dirichlet(np.ones(nb) * 0.3, 500)
    want = sum(pw[:, [i]] * (layer.apply(p) - p) for i, layer in enumerate(warp.layers) if layer is not None)
    np.testing.assert_allclose(warp.disparity(p, pw), want, atol=1e-9)


def test_dense_weights_from_packed():
    idx = np.array([[0, 2], [1, 1], [3, 0]])
    wt = np.array([[0.75, 0.25], [0.5, 0.5], [1.0, 0.0]])
    np.testing.assert_array_equal(dense_weights(idx, wt, 4), [[0.75, 0, 0.25, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])
    with pytest.raises(ValueError, match="bone indices"):
        dense_weights(idx, wt, 3)


def test_rejects_bad_input():
    r, x, w = crossing_arms()
    with pytest.raises(BadShotError, match="outside the 320x240 image"):
        fit_layers(r, x + [0, 200.0], w, SIZE)
    with pytest.raises(ValueError, match="shape"):
        fit_layers(r, x[:-1], w, SIZE)
    with pytest.raises(ValueError, match="skin weights"):
        fit_layers(r, x, w[:-1], SIZE)
    with pytest.raises(ValueError, match="support"):
        fit_layers(r, x, w, SIZE, support=r[:3])
    with pytest.raises(ValueError, match="mode"):
        fit_layers(r, x, w, SIZE, mode="both")
    warp = fit_layers(r, x, w, SIZE)
    with pytest.raises(ValueError, match="weights"):
        warp.disparity(r)
    with pytest.raises(ValueError, match="weights"):
        warp.disparity(r, w[:, :2])


GRID = np.stack(np.meshgrid(np.arange(-20.0, 341.0, 2.0), np.arange(-20.0, 261.0, 2.0)), -1).reshape(-1, 2)


@st.composite
def skinned_correspondences(draw):
    """Random correspondences with large displacements and conflicting close pairs, on 1–3 of 4 bones."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(2, 60))
    amp = draw(st.sampled_from([4.0, 25.0, 70.0]))
    r = rng.uniform(0, SIZE, (n, 2))
    x = np.clip(r + rng.uniform(-amp, amp, (n, 2)), 0, SIZE)
    k = draw(st.integers(0, n // 2))
    r[n - k :] = np.clip(r[:k] + rng.normal(0, 1.5, (k, 2)), 0, SIZE)  # close pairs ...
    x[n - k :] = np.clip(2 * r[n - k :] - x[:k], 0, SIZE)  # ... pulled opposite ways
    w = rng.dirichlet(np.ones(4) * 0.4, n) * (rng.uniform(0, 1, (n, 4)) < 0.6)
    w[w.sum(1) == 0, 0] = 1.0
    return r, x, w


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=skinned_correspondences(), mode=st.sampled_from(["layered", "single"]))
def test_every_layer_is_injective(data, mode):
    r, x, w = data
    warp = fit_layers(r, x, w, SIZE, mode=mode)
    for layer in warp.layers:
        if layer is None:
            continue
        for level in layer.levels:
            assert np.abs(level.control).max() <= INJECTIVE_FRACTION * level.spacing + 1e-12
        assert layer.jacobian_det(GRID).min() > 0.0
