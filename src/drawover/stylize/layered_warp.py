"""Stage 3, the multi-layer warp (paper §3.4, DESIGN §4 (3)): one injective 2D warp per bone.

Two points close together in the image may lie on different parts of the character (an arm in front of the
chest), so one smooth warp of the whole image would drag them together. Instead every bone ``i`` gets its
own warp ``W_i``, fitted to the correspondences whose mesh point bone ``i`` influences, each weighted by that
skin weight; a vertex ``j`` then moves by the skin-weighted blend of the layers,

    delta_j = sum_i w_ji W_i(p_j) - p_j,

``p_j`` its projection at the example frame — for every vertex, hidden ones included, because the layers
are defined over the whole plane. Each layer is a composed, clamped multilevel B-spline FFD
(:mod:`drawover.stylize.mba`), hence one-to-one with a positive Jacobian determinant everywhere.

A correspondence that nothing competes with is fitted exactly whatever its weight, so a layer needs
*zero-disparity support* where its bone has lines but no drawing says how they move (points of the bone's
visible lines that no anchor covers): those points stay put and the layer pulls only where the drawing does.

Skin weights are **dense** ``(N, B)`` arrays here (B bones, rows need not be sparse); build them from packed
``(N, K)`` indices + weights with :func:`dense_weights`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from drawover.errors import BadShotError
from drawover.stylize.mba import (
    FFDWarp,
    PackedLevels,
    _coarsest_for,
    _fit_composed_batched,
    _spacing_ladder,
    _stacks_to_warp,
)

__all__ = ["LayeredWarp", "dense_weights", "fit_layers"]


def dense_weights(bone_index: np.ndarray, bone_weight: np.ndarray, n_bones: int) -> np.ndarray:
    """Dense ``(N, n_bones)`` skin weights from packed ``bone_index`` / ``bone_weight`` ``(N, K)``.

    Repeated indices in a row add up. Rows are not renormalised.
    """
    idx = np.asarray(bone_index, dtype=np.int64)
    wt = np.asarray(bone_weight, dtype=np.float64)
    if idx.shape != wt.shape or idx.ndim != 2:
        raise ValueError(f"bone_index and bone_weight must both be (N, K), got {idx.shape} and {wt.shape}")
    if idx.size and (idx.min() < 0 or idx.max() >= n_bones):
        raise ValueError(f"bone indices must lie in [0, {n_bones}), got [{idx.min()}, {idx.max()}]")
    out = np.zeros((idx.shape[0], n_bones))
    np.add.at(out, (np.repeat(np.arange(idx.shape[0]), idx.shape[1]), idx.ravel()), wt.ravel())
    return out


@dataclass(frozen=True)
class LayeredWarp:
    """The fitted layers of one example.

    Attributes
    ----------
    layers : tuple of (FFDWarp or None)
        ``mode="layered"``: one entry per bone, None for a bone no correspondence reaches (the identity).
        ``mode="single"``: one warp shared by every bone.
    mode : {"layered", "single"}
    base : LayeredWarp or None
        A coarse single warp applied before the layers (``fit_layers(base_spacing=...)``).
    """

    layers: tuple[FFDWarp | None, ...]
    mode: Literal["layered", "single"]
    _packed: PackedLevels = field(repr=False)  # the same levels, packed over bones, for fast evaluation
    base: LayeredWarp | None = None  # a coarse single warp applied before the layers (see fit_layers)

    @property
    def n_bones(self) -> int | None:
        """Number of bones of the skin weights this warp takes (None in single mode: any)."""
        return len(self.layers) if self.mode == "layered" else None

    def disparity(self, points: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """Image disparity of each vertex: ``delta_j = sum_i w_ji W_i(p_j) - p_j``.

        Parameters
        ----------
        points : (V, 2) float
            Projections ``p_j`` of the vertices at the example frame, pixels (x right, y down); every vertex,
            visible or not, anywhere in the plane.
        weights : (V, B) float or None
            Dense skin weights of the vertices (B = number of bones). Each row is normalised to sum 1; a row
            of zeros gets no disparity. Ignored (may be None) in single mode.

        Returns
        -------
        (V, 2) float64
            Disparities in pixels.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"points must have shape (V, 2), got {p.shape}")
        if self.base is not None:
            q = self.base.apply(p)
            return (q - p) + LayeredWarp(self.layers, self.mode, self._packed).disparity(q, weights)
        if self.mode == "single":
            return self._packed.apply(p, np.zeros(len(p), np.int64)) - p
        if weights is None:
            raise ValueError("layered disparity needs the vertices' skin weights (V, B)")
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (len(p), len(self.layers)):
            raise ValueError(f"weights must have shape ({len(p)}, {len(self.layers)}), got {w.shape}")
        total = w.sum(axis=1)
        live = np.array([layer is not None for layer in self.layers])
        j, b = np.nonzero((w != 0.0) & live[None, :])
        out = np.zeros_like(p)
        if len(j) == 0:
            return out
        frac = w[j, b] / np.where(total[j] != 0.0, total[j], 1.0)
        moved = self._packed.apply(p[j], b) - p[j]
        _scatter_add(out, j, frac[:, None] * moved)
        return out

    def apply(self, points: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """Warped vertex positions ``points + disparity(points, weights)``, (V, 2) pixels."""
        return np.asarray(points, dtype=np.float64) + self.disparity(points, weights)


def _scatter_add(out: np.ndarray, rows: np.ndarray, values: np.ndarray) -> None:
    """``out[rows] += values`` with repeated rows accumulated (bincount, faster than ``np.add.at``)."""
    n = out.shape[0]
    for c in range(out.shape[1]):
        out[:, c] += np.bincount(rows, values[:, c], minlength=n)


def _points(a: object, name: str, n: int | None = None) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 2)" if n is not None else "(N, 2)"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _weights(a: object, name: str, n: int, n_bones: int | None) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] != n or (n_bones is not None and arr.shape[1] != n_bones):
        want = f"({n}, {n_bones if n_bones is not None else 'B'})"
        raise ValueError(f"{name} must be dense skin weights of shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name} must be finite and non-negative")
    return arr


def _inside_image(pts: np.ndarray, size: tuple[int, int], what: str) -> None:
    width, height = size
    bad = (pts[:, 0] < -1.0) | (pts[:, 0] > width + 1.0) | (pts[:, 1] < -1.0) | (pts[:, 1] > height + 1.0)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise BadShotError(
            f"{what} {k}: point ({pts[k, 0]:.1f}, {pts[k, 1]:.1f}) px lies outside the {width}x{height} image "
            f"({int(bad.sum())} such points); correspondences are image positions, x right and y down, in pixels"
        )


def _group_coarsest(pts: np.ndarray, disp: np.ndarray, group: np.ndarray, n_groups: int, finest: float) -> np.ndarray:
    """:func:`drawover.stylize.mba.default_coarsest_spacing` for every group at once: ``(n_groups,)``."""
    lo = np.full((n_groups, 2), np.inf)
    hi = np.full((n_groups, 2), -np.inf)
    np.minimum.at(lo, group, pts)
    np.maximum.at(hi, group, pts)
    big = np.zeros(n_groups)
    np.maximum.at(big, group, np.abs(disp).max(axis=1))
    extent = np.where(np.isfinite(lo[:, 0]), (hi - lo).max(axis=1), 0.0)
    return _coarsest_for(extent, big, finest)


def fit_layers(
    r: np.ndarray,
    x: np.ndarray,
    weights: np.ndarray,
    size: tuple[int, int],
    support: np.ndarray | None = None,
    support_weights: np.ndarray | None = None,
    *,
    mode: Literal["layered", "single"] = "layered",
    min_weight: float = 0.01,
    finest_spacing: float = 4.0,
    coarsest_spacing: float | None = None,
    max_repeats: int = 4,
    finest_repeats: int = 6,
    tolerance: float = 0.01,
    base_spacing: float | None = None,
) -> LayeredWarp:
    """Fit the multi-layer warp of one example from its correspondences.

    Parameters
    ----------
    r : (N, 2) float
        Mesh side: image positions of the correspondences' mesh points at the example frame, pixels.
    x : (N, 2) float
        Drawing side: where the drawing puts them, pixels.
    weights : (N, B) float
        Dense skin weights of each correspondence's mesh point (B = number of bones).
    size : (int, int)
        Image ``(width, height)`` in pixels; every correspondence and support point must lie in it (±1 px).
    support : (S, 2) float or None
        Zero-disparity support points (e.g. points of visible lines no anchor covers), pixels.
    support_weights : (S, B) float or None
        Their dense skin weights; required with ``support``.
    mode : {"layered", "single"}
        ``"layered"``: one warp per bone ``i``, fitted to the correspondences and support points with
        ``w_ci > min_weight``, each with data weight ``w_ci`` (paper §3.4). ``"single"``: one warp fitted to
        everything with weight 1 (the ablation of the paper's Figure 6).
    min_weight : float
        Skin weights at or below this do not tie a point to a layer.
    finest_spacing, coarsest_spacing, max_repeats, finest_repeats, tolerance
        Passed on to the per-layer fit, see :func:`drawover.stylize.mba.fit_injective_ffd`. With
        ``coarsest_spacing=None`` each layer starts from its own default.
    base_spacing : float or None
        Layered mode only: first fit one coarse single warp ``B`` (finest spacing ``base_spacing``) to all
        the data, then fit each layer to what ``B`` leaves, so ``W_i' = W_i o B``. A layer's own data often
        lie on one side of its bone (the other side hidden); without a base its warp fades back to the
        identity across the bone's interior and over hidden parts, where the base carries the smooth part
        of the drawing's change. Each ``W_i'`` is still one-to-one (a composition of one-to-one maps), and
        the layers still meet their own correspondences. None: no base (the paper's layers).

    Returns
    -------
    LayeredWarp
        A bone that no correspondence reaches gets ``None`` (the identity) in ``layers``.

    Raises
    ------
    BadShotError
        A correspondence or support point lies outside the image.
    """
    r = _points(r, "r")
    x = _points(x, "x", len(r))
    w = _weights(weights, "weights", len(r), None)
    n_bones = w.shape[1]
    if support is None:
        if support_weights is not None:
            raise ValueError("support_weights given without support points")
        s = np.zeros((0, 2))
        sw = np.zeros((0, n_bones))
    else:
        s = _points(support, "support")
        if support_weights is None:
            raise ValueError("support points need their skin weights (S, B)")
        sw = _weights(support_weights, "support_weights", len(s), n_bones)
    width, height = int(size[0]), int(size[1])
    _inside_image(r, (width, height), "correspondence (mesh side)")
    _inside_image(x, (width, height), "correspondence (drawing side)")
    _inside_image(s, (width, height), "support point")
    if mode not in ("layered", "single"):
        raise ValueError(f"mode must be 'layered' or 'single', got {mode!r}")
    base = None
    if base_spacing is not None and mode == "layered" and len(r):
        base = fit_layers(r, x, w, size, s if len(s) else None, sw if len(s) else None, mode="single",
                          finest_spacing=max(float(base_spacing), float(finest_spacing)),
                          coarsest_spacing=coarsest_spacing, max_repeats=max_repeats, finest_repeats=finest_repeats,
                          tolerance=tolerance)  # fmt: skip
        box = np.array([width, height], dtype=np.float64)
        r = np.clip(base.apply(r), 0.0, box)
        s = np.clip(base.apply(s), 0.0, box) if len(s) else s
    if not (np.isfinite(finest_spacing) and finest_spacing > 0):
        raise ValueError(f"finest_spacing must be a positive number of pixels, got {finest_spacing}")

    if mode == "single":
        pts = np.concatenate([r, s])
        tgt = np.concatenate([x, s])
        rho = np.ones(len(pts))
        group = np.zeros(len(pts), np.int64)
        n_groups = 1
        has_data = np.array([len(r) > 0])
    else:
        ci, cb = np.nonzero(w > min_weight)
        si, sb = np.nonzero(sw > min_weight)
        has_data = np.zeros(n_bones, bool)
        has_data[cb] = True
        keep = has_data[sb]  # support alone gives the identity: skip bones with no correspondence
        si, sb = si[keep], sb[keep]
        pts = np.concatenate([r[ci], s[si]])
        tgt = np.concatenate([x[ci], s[si]])
        rho = np.concatenate([w[ci, cb], sw[si, sb]])
        group = np.concatenate([cb, sb]).astype(np.int64)
        n_groups = n_bones

    if coarsest_spacing is None:
        coarsest = _group_coarsest(pts, tgt - pts, group, n_groups, float(finest_spacing))
    else:
        coarsest = np.full(n_groups, _spacing_ladder(float(finest_spacing), float(coarsest_spacing))[0])
    stacks = _fit_composed_batched(
        pts, tgt, rho, group, n_groups, float(finest_spacing), coarsest,
        max(1, int(max_repeats)), max(1, int(finest_repeats)), float(tolerance),
    )  # fmt: skip
    layers = tuple(_stacks_to_warp(stacks, g) if has_data[g] else None for g in range(n_groups))
    return LayeredWarp(layers, mode, PackedLevels.from_stacks(stacks, n_groups), base)
