"""Injective multilevel cubic B-spline free-form deformation (stage 3's building block, DESIGN §4 (3)).

A *level* is a uniform cubic B-spline lattice of spacing ``h``. A point ``p = (x, y)`` (pixels, x right,
y down) has lattice coordinates ``u = (p - origin) / h``; with ``i = floor(u_x)``, ``j = floor(u_y)``,
``s = u_x - i``, ``t = u_y - j`` its displacement is

    D(p) = sum_{k,l=0..3} B_k(s) B_l(t) phi[j + l, i + k]

where ``B_0..B_3`` are the uniform cubic B-spline basis functions and ``phi`` is the ``(ny + 3, nx + 3, 2)``
array of control displacements; control ``phi[a, b]`` sits at ``origin + h (b - 1, a - 1)``. Outside the
lattice's ``nx x ny`` cells the level is the identity; the lattice always reaches at least ``3 h`` past every
point it was fitted to, so its controls near the border are zero and the level joins the identity with C²
continuity.

Fitting follows the multilevel B-spline approximation of Lee, Wolberg and Shin (1997): one *BA pass* lets
each data point ``c`` (displacement ``z_c``, data weight ``rho_c``) propose
``phi_c = w_kl z_c / sum_ab w_ab²`` to each of its 16 controls, and every control takes the weighted mean
``sum_c rho_c w_c² phi_c / sum_c rho_c w_c²`` (0 where no point reaches it). Levels run coarse to fine,
halving ``h``, each fitting what the previous ones left.

Summing the levels (plain MBA, :func:`fit_summed_mba`) folds over when the data ask for large or conflicting
displacements. :func:`fit_injective_ffd` instead follows Lee, Chwa, Shin and Wolberg, "Image metamorphosis
using snakes and free-form deformations" (SIGGRAPH 1995): every control displacement of a level is clamped
to ``±0.48 h`` per component, and the levels are **composed**, ``W = W_L ∘ … ∘ W_1`` (the data are moved
through level k before level k + 1 is fitted to the remaining residual); a level is repeated while the clamp
leaves residual. A 2D uniform cubic B-spline FFD is one-to-one when every component of every control
displacement is below ``h / K_2`` with ``K_2 ≈ 2.046`` (Choi and Lee, "Injectivity conditions of 2D and 3D
uniform cubic B-spline functions", Graphical Models 62, 2000; the bound Lee et al. 1995 used as ``h / 2.48``
is looser), so each level has a positive Jacobian determinant everywhere, is the identity outside a bounded
set and is therefore a bijection of the plane; so is their composition.

Everything is float64, in pixels. The per-point work is compiled (one scatter of each point's 16 stencil
weights into flat lattice sums per pass; one pass through every level per point to evaluate); the only
Python loops run over levels and repeats.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np

#: Clamp on each component of a control displacement, as a fraction of the level's spacing (< 1 / 2.046).
INJECTIVE_FRACTION = 0.48

# Flattened (l, k) order of the 4 x 4 stencil: row offset l (y), column offset k (x).
_L_OFF, _K_OFF = (a.ravel() for a in np.meshgrid(np.arange(4), np.arange(4), indexing="ij"))


def _basis(s: np.ndarray) -> np.ndarray:
    """Uniform cubic B-spline basis ``B_0..B_3`` at ``s`` in [0, 1): ``(M,)`` → ``(M, 4)``."""
    s2 = s * s
    s3 = s2 * s
    t = 1.0 - s
    return np.stack([t * t * t, 3.0 * s3 - 6.0 * s2 + 4.0, -3.0 * s3 + 3.0 * s2 + 3.0 * s + 1.0, s3], axis=1) / 6.0


def _dbasis(s: np.ndarray) -> np.ndarray:
    """Derivatives ``dB_k/ds`` at ``s``: ``(M,)`` → ``(M, 4)``."""
    s2 = s * s
    t = 1.0 - s
    return np.stack([-0.5 * t * t, 1.5 * s2 - 2.0 * s, -1.5 * s2 + s + 0.5, 0.5 * s2], axis=1)


@dataclass(frozen=True)
class _Stencil:
    """Where a batch of points falls on a lattice: flat index of each 4 x 4 stencil and its basis values."""

    index: np.ndarray  # (M, 16) int64 flat index into a (ny + 3) * (nx + 3) control grid
    bx: np.ndarray  # (M, 4) B_k(s); zero rows for points outside the lattice
    by: np.ndarray  # (M, 4) B_l(t)
    sx: np.ndarray  # (M,) fractional coordinates (for derivatives)
    sy: np.ndarray
    inside: np.ndarray  # (M,) bool

    def weights(self) -> np.ndarray:
        """Tensor-product weights ``w_kl = B_k(s) B_l(t)`` flattened in stencil order: ``(M, 16)``."""
        return (self.by[:, :, None] * self.bx[:, None, :]).reshape(-1, 16)

    def dweights(self, spacing: float) -> tuple[np.ndarray, np.ndarray]:
        """``(dw/dx, dw/dy)`` in 1/pixel, each ``(M, 16)``; zero outside the lattice."""
        inside = self.inside[:, None]
        dbx = np.where(inside, _dbasis(self.sx), 0.0) / spacing
        dby = np.where(inside, _dbasis(self.sy), 0.0) / spacing
        wx = (self.by[:, :, None] * dbx[:, None, :]).reshape(-1, 16)
        wy = (dby[:, :, None] * self.bx[:, None, :]).reshape(-1, 16)
        return wx, wy


def _col(a: np.ndarray | float | int) -> np.ndarray:
    """``a`` as an array that broadcasts against ``(M, 16)``: per-point values become a column."""
    arr = np.asarray(a)
    return arr[:, None] if arr.ndim == 1 else arr


def _stencil(
    points: np.ndarray,
    origin: np.ndarray,
    spacing: float,
    ny: np.ndarray | int,
    nx: np.ndarray | int,
    base: np.ndarray | int = 0,
) -> _Stencil:
    """Locate ``points`` (M, 2) on a lattice; outside points get zero weights (and index ``base``).

    ``origin`` is ``(2,)`` or per point ``(M, 2)``; the lattice has ``ny x nx`` cells (scalars or per point
    ``(M,)``) and its controls start at flat offset ``base`` (scalar or ``(M,)``).
    """
    u = (points - origin) / spacing
    cell = np.floor(u)
    inside = (cell[:, 0] >= 0) & (cell[:, 0] < nx) & (cell[:, 1] >= 0) & (cell[:, 1] < ny)
    s = u - cell
    ix = np.where(inside, cell[:, 0], 0).astype(np.int64)
    iy = np.where(inside, cell[:, 1], 0).astype(np.int64)
    index = _col(base) + (iy[:, None] + _L_OFF) * _col(np.asarray(nx) + 3) + (ix[:, None] + _K_OFF)
    bx = _basis(s[:, 0])
    by = _basis(s[:, 1])
    bx[~inside] = 0.0
    by[~inside] = 0.0
    return _Stencil(index, bx, by, s[:, 0], s[:, 1], inside)


def _gather_eval(st: _Stencil, control: np.ndarray) -> np.ndarray:
    """Displacement ``Σ w_kl phi_kl`` (M, 2) of each stencil over flat controls ``control`` (T, 2)."""
    w = st.weights()
    out = np.empty((len(w), 2))
    for c in range(2):
        out[:, c] = np.einsum("mk,mk->m", w, np.take(control[:, c], st.index))
    return out


@dataclass(frozen=True)
class FFDLevel:
    """One cubic B-spline lattice: a displacement field over ``ny x nx`` cells, identity outside.

    Attributes
    ----------
    origin : (2,) float64
        Image position (pixels, x right, y down) of lattice coordinate ``u = (0, 0)``, the corner of cell
        ``(0, 0)``. Control ``control[a, b]`` sits at ``origin + spacing * (b - 1, a - 1)``.
    spacing : float
        Lattice spacing ``h`` in pixels.
    control : (ny + 3, nx + 3, 2) float64
        Control displacements ``(dx, dy)`` in pixels, row index along y. Read-only.
    """

    origin: np.ndarray
    spacing: float
    control: np.ndarray

    @property
    def cells(self) -> tuple[int, int]:
        """Number of lattice cells ``(ny, nx)``."""
        return self.control.shape[0] - 3, self.control.shape[1] - 3

    def displacement(self, points: np.ndarray) -> np.ndarray:
        """This level's displacement at ``points`` (M, 2) pixels → (M, 2) pixels (zero outside the lattice)."""
        ny, nx = self.cells
        st = _stencil(_as_points(points, "points"), self.origin, self.spacing, ny, nx)
        return _gather_eval(st, self.control.reshape(-1, 2))

    def jacobian(self, points: np.ndarray) -> np.ndarray:
        """Jacobian of ``p ↦ p + D(p)`` at ``points`` (M, 2): ``(M, 2, 2)``, ``J[m, c, d] = ∂W_c / ∂x_d``."""
        ny, nx = self.cells
        st = _stencil(_as_points(points, "points"), self.origin, self.spacing, ny, nx)
        return _level_jacobian(st, self.spacing, self.control.reshape(-1, 2)[st.index])


def _level_jacobian(st: _Stencil, spacing: float, ctrl: np.ndarray) -> np.ndarray:
    """``I + ∂D/∂p`` from a stencil and its gathered controls ``ctrl`` (M, 16, 2): ``(M, 2, 2)``."""
    wx, wy = st.dweights(spacing)
    jac = np.empty((ctrl.shape[0], 2, 2))
    jac[:, :, 0] = np.einsum("mk,mkc->mc", wx, ctrl)
    jac[:, :, 1] = np.einsum("mk,mkc->mc", wy, ctrl)
    jac[:, 0, 0] += 1.0
    jac[:, 1, 1] += 1.0
    return jac


@dataclass(frozen=True)
class FFDWarp:
    """A multilevel cubic B-spline warp of the image plane, pixels to pixels.

    Attributes
    ----------
    levels : tuple of FFDLevel
        Coarse to fine, in the order they apply.
    composed : bool
        True (the injective FFD of :func:`fit_injective_ffd`): ``W = W_L ∘ … ∘ W_1`` with
        ``W_k(p) = p + D_k(p)``. False (plain MBA of :func:`fit_summed_mba`): ``W(p) = p + Σ_k D_k(p)``.
        An empty ``levels`` is the identity either way.
    """

    levels: tuple[FFDLevel, ...]
    composed: bool = True

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Warp ``points`` (M, 2) pixels → (M, 2) float64 pixels."""
        pts = _as_points(points, "points")
        if self.composed:  # one compiled pass per point through every level
            return self._packed.apply(pts, np.zeros(len(pts), np.int64))
        out = pts.copy()
        for level in self.levels:
            out += level.displacement(pts)
        return out

    @cached_property
    def _packed(self) -> PackedLevels:
        return PackedLevels.of_levels(self.levels)

    def jacobian(self, points: np.ndarray) -> np.ndarray:
        """Analytic Jacobian ``∂W/∂p`` at ``points`` (M, 2): ``(M, 2, 2)``, ``J[m, c, d] = ∂W_c / ∂x_d``.

        Composed warps multiply the levels' Jacobians along the path of each point,
        ``J = J_L(p_{L-1}) · … · J_1(p_0)``; summed warps add the levels' derivative fields.
        """
        pts = _as_points(points, "points").copy()
        jac = np.broadcast_to(np.eye(2), (len(pts), 2, 2)).copy()
        for level in self.levels:
            st = _stencil(pts, level.origin, level.spacing, *level.cells)
            ctrl = level.control.reshape(-1, 2)[st.index]
            jl = _level_jacobian(st, level.spacing, ctrl)
            if self.composed:
                jac = np.matmul(jl, jac)
                pts += np.einsum("mk,mkc->mc", st.weights(), ctrl)
            else:
                jac += jl - np.eye(2)
        return jac

    def jacobian_det(self, points: np.ndarray) -> np.ndarray:
        """Determinant of :meth:`jacobian` at ``points`` (M, 2): ``(M,)`` float64; > 0 means no fold there."""
        return np.linalg.det(self.jacobian(points))


IDENTITY = FFDWarp(())


# ---------------------------------------------------------------------------------------------------------
# Fitting. The batched core fits G independent warps at once (one per bone in the layered warp) on one
# lattice per level: group g's controls live at their own flat offset, so one scatter serves every group.


def _as_points(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {arr.shape}")
    return arr


def _ba_controls(points, disp, rho, group, origin, cells, base, spacing: float, n_controls: int) -> np.ndarray:
    """One BA pass: flat control displacements ``(n_controls, 2)`` fitting ``disp`` (N, 2) at ``points``.

    Point ``m`` lies on group ``group[m]``'s lattice (``origin`` (G, 2), ``cells`` (G, 2) as ``(ny, nx)``,
    controls from flat offset ``base`` (G,)). Each point proposes ``phi = w z / Σ w²`` to its 16 controls;
    each control takes ``Σ rho w² phi / Σ rho w²`` over the points that reach it, 0 where none does.
    """
    n = len(points)
    if not (len(disp) == len(rho) == len(group) == n):
        raise ValueError(f"points ({n}), disp ({len(disp)}), weights ({len(rho)}) and groups ({len(group)}) "
                         "must have the same length")  # fmt: skip
    if n and (np.min(group) < 0 or np.max(group) >= len(origin)):
        raise ValueError(f"group indices must lie in 0..{len(origin) - 1}")
    return _ba_kernel(
        np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(disp, dtype=np.float64),
        np.ascontiguousarray(rho, dtype=np.float64), np.ascontiguousarray(group, dtype=np.int64),
        np.ascontiguousarray(origin, dtype=np.float64), np.ascontiguousarray(cells, dtype=np.int64),
        np.ascontiguousarray(base, dtype=np.int64), float(spacing), int(n_controls),
    )  # fmt: skip


@numba.njit(cache=True)
def _ba_kernel(points, disp, rho, group, origin, cells, base, h, n_controls):  # pragma: no cover - compiled
    """The accumulation of :func:`_ba_controls`, one point at a time (a scatter: serial)."""
    num = np.zeros((n_controls, 2))
    den = np.zeros(n_controls)
    w = np.empty(16)
    for m in range(points.shape[0]):
        r = rho[m]
        if not r > 0.0:
            continue
        g = group[m]
        nx = cells[g, 1]
        row0, bx, by = _locate(points[m, 0], points[m, 1], origin[g, 0], origin[g, 1], h, cells[g, 0], nx, base[g])
        if row0 < 0:
            continue
        norm = 0.0
        for a in range(4):
            for k in range(4):
                wk = by[a] * bx[k]
                w[4 * a + k] = wk
                norm += wk * wk
        zx = disp[m, 0] / norm
        zy = disp[m, 1] / norm
        for a in range(4):
            row = row0 + a * (nx + 3)
            for k in range(4):
                wk = w[4 * a + k]
                rw2 = r * wk * wk
                den[row + k] += rw2
                num[row + k, 0] += rw2 * wk * zx
                num[row + k, 1] += rw2 * wk * zy
    out = np.zeros((n_controls, 2))
    for i in range(n_controls):
        if den[i] > 0.0:
            out[i, 0] = num[i, 0] / den[i]
            out[i, 1] = num[i, 1] / den[i]
    return out


def ba_pass(
    points: np.ndarray, disp: np.ndarray, weights: np.ndarray | None, origin: np.ndarray, spacing: float,
    cells: tuple[int, int],
) -> np.ndarray:  # fmt: skip
    """One B-spline approximation pass on a given lattice (no clamp): the controls fitting ``disp``.

    Parameters
    ----------
    points : (N, 2) float
        Data positions, pixels; points outside the lattice's cells are ignored.
    disp : (N, 2) float
        Wanted displacement at each point, pixels.
    weights : (N,) float or None
        Data weights ``rho_c`` ≥ 0 (None: all 1).
    origin : (2,) float
        Image position of lattice coordinate (0, 0), pixels.
    spacing : float
        Lattice spacing ``h``, pixels.
    cells : (int, int)
        Lattice size in cells ``(ny, nx)``.

    Returns
    -------
    (ny + 3, nx + 3, 2) float64
        Control displacements, pixels.
    """
    pts = _as_points(points, "points")
    z = _as_points(disp, "disp")
    rho = np.ones(len(pts)) if weights is None else np.asarray(weights, dtype=np.float64)
    ny, nx = int(cells[0]), int(cells[1])
    one = np.zeros(len(pts), np.int64)
    ctrl = _ba_controls(pts, z, rho, one, np.reshape(origin, (1, 2)), [[ny, nx]], [0], spacing, (ny + 3) * (nx + 3))
    return ctrl.reshape(ny + 3, nx + 3, 2)


@dataclass(frozen=True)
class _LevelStack:
    """One level of G warps fitted together, each on its own lattice of a common spacing.

    Group g's lattice has ``cells[g] = (ny, nx)`` cells from ``origin[g]``; its ``(ny + 3) (nx + 3)``
    controls are rows ``base[g]:`` of ``control``. An unused group (``used[g]`` False) has zero cells.
    """

    spacing: float
    origin: np.ndarray  # (G, 2) float64
    cells: np.ndarray  # (G, 2) int64
    base: np.ndarray  # (G,) int64
    control: np.ndarray  # (T, 2) float64, read-only
    used: np.ndarray  # (G,) bool

    def level(self, g: int) -> FFDLevel:
        """Group ``g``'s level (its controls are a read-only view)."""
        ny, nx = (int(c) for c in self.cells[g])
        b = int(self.base[g])
        ctrl = self.control[b : b + (ny + 3) * (nx + 3)].reshape(ny + 3, nx + 3, 2)
        return FFDLevel(self.origin[g].copy(), self.spacing, ctrl)


def _spacing_ladder(finest: float, coarsest: float) -> list[float]:
    """``coarsest, coarsest / 2, …, finest`` where ``coarsest = finest * 2**k``."""
    k = max(0, int(np.round(np.log2(max(coarsest, finest) / finest))))
    return [finest * 2.0**i for i in range(k, -1, -1)]


def _coarsest_for(extent: np.ndarray, biggest: np.ndarray, finest: float) -> np.ndarray:
    """``finest * 2**k``, the smallest ≥ ``extent / 4`` and ≥ ``biggest`` (arrays of groups)."""
    need = np.maximum(np.maximum(extent / 4.0, biggest), finest)
    return finest * 2.0 ** np.maximum(np.ceil(np.log2(need / finest) - 1e-9), 0.0)


def default_coarsest_spacing(points: np.ndarray, disp: np.ndarray, finest_spacing: float) -> float:
    """The default first spacing: ``finest * 2**k``, the smallest at least a quarter of the data's extent
    and at least the largest displacement component (so a few clamped passes can reach it).

    Parameters
    ----------
    points, disp : (N, 2) float
        Data positions and wanted displacements, pixels.
    finest_spacing : float
        Finest lattice spacing, pixels.

    Returns
    -------
    float
        A spacing in pixels, ``finest_spacing`` times a power of two.
    """
    if len(points) == 0:
        return float(finest_spacing)
    extent = np.max(points.max(axis=0) - points.min(axis=0))
    return float(_coarsest_for(extent, np.max(np.abs(disp)), float(finest_spacing)))


def _fit_composed_batched(
    points: np.ndarray,
    targets: np.ndarray,
    rho: np.ndarray,
    group: np.ndarray,
    n_groups: int,
    finest_spacing: float,
    coarsest: np.ndarray,
    max_repeats: int,
    finest_repeats: int,
    tolerance: float,
) -> list[_LevelStack]:
    """Fit ``n_groups`` independent injective FFDs at once; group g starts at spacing ``coarsest[g]``.

    Points of one group (``group`` (N,) int) form one warp's data. Per group and spacing: a first pass,
    then repeats (at most ``max_repeats`` passes in all) while the clamp bit and the group's largest
    residual exceeds ``tolerance``; at the finest spacing, repeats (at most ``finest_repeats`` passes) while
    the residual exceeds ``tolerance``. Each pass is one BA pass on every active group's own lattice (its
    current points' bounding box plus ``3 h``), all accumulated by one compiled scatter.
    """
    stacks: list[_LevelStack] = []
    if len(points) == 0:
        return stacks
    order = np.argsort(group, kind="stable")
    cur, tgt, rho, group = points[order].copy(), targets[order], rho[order], group[order]
    counted = rho > 0
    ladder = _spacing_ladder(finest_spacing, float(coarsest.max()))
    for h in ladder:
        finest = h == ladder[-1]
        cap = INJECTIVE_FRACTION * h
        started = coarsest >= h * (1.0 - 1e-9)
        redo = np.ones(n_groups, bool)  # groups that need another pass at this spacing
        for _ in range(finest_repeats if finest else max_repeats):
            res = tgt - cur
            err = np.zeros(n_groups)
            np.maximum.at(err, group[counted], _abs_max(res[counted]))
            active = started & redo & (err > tolerance)
            if not active.any():
                break
            sel = active[group] if not active.all() else slice(None)  # (a slice: no copies of every point)
            p, g = cur[sel], group[sel]
            starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
            gid = g[starts]
            lo = np.minimum.reduceat(p, starts, axis=0) - 3.0 * h
            hi = np.maximum.reduceat(p, starts, axis=0) + 3.0 * h
            n_xy = np.maximum(np.ceil((hi - lo) / h).astype(np.int64), 1)
            sizes = (n_xy[:, 0] + 3) * (n_xy[:, 1] + 3)
            bases = np.concatenate([[0], np.cumsum(sizes)[:-1]])
            origin = np.zeros((n_groups, 2))
            cells = np.zeros((n_groups, 2), np.int64)
            base = np.zeros(n_groups, np.int64)
            origin[gid], cells[gid], base[gid] = lo, n_xy[:, ::-1], bases
            ctrl = _ba_controls(p, res[sel], rho[sel], g, origin, cells, base, h, int(sizes.sum()))
            over = np.zeros(n_groups, bool)
            over[gid] = np.maximum.reduceat(_abs_max(ctrl), bases) > cap
            np.clip(ctrl, -cap, cap, out=ctrl)
            cur[sel] = _compose_kernel(p, g, np.array([h]), origin[None], cells[None], base[None], ctrl)
            ctrl.setflags(write=False)
            stacks.append(_LevelStack(h, origin, cells, base, ctrl, active.copy()))
            redo = np.ones(n_groups, bool) if finest else over
    return stacks


def _abs_max(a: np.ndarray) -> np.ndarray:
    """``max(|a_x|, |a_y|)`` of (N, 2) rows (a reduction over a length-2 axis is slow in numpy)."""
    return np.maximum(np.abs(a[:, 0]), np.abs(a[:, 1]))


def _stacks_to_warp(stacks: list[_LevelStack], g: int) -> FFDWarp:
    """Group ``g``'s warp as an :class:`FFDWarp` (its unused levels dropped; controls are views)."""
    return FFDWarp(tuple(s.level(g) for s in stacks if s.used[g]))


@numba.njit(cache=True, inline="always")
def _bspline(s: float) -> tuple[float, float, float, float]:  # pragma: no cover - compiled
    t = 1.0 - s
    s2 = s * s
    s3 = s2 * s
    return t * t * t / 6.0, (3.0 * s3 - 6.0 * s2 + 4.0) / 6.0, (-3.0 * s3 + 3.0 * s2 + 3.0 * s + 1.0) / 6.0, s3 / 6.0


@numba.njit(cache=True, inline="always")
def _locate(x, y, ox, oy, h, ny, nx, base):  # pragma: no cover - compiled
    """A point on a lattice (corner ``(ox, oy)``, spacing ``h``, ``ny x nx`` cells, controls from ``base``):
    the flat index of its stencil's first control and the x and y basis values; index -1 outside."""
    ux = (x - ox) / h
    uy = (y - oy) / h
    fx = np.floor(ux)
    fy = np.floor(uy)
    if not (0 <= fx < nx and 0 <= fy < ny):  # (so written, a NaN is outside too)
        z = (0.0, 0.0, 0.0, 0.0)
        return np.int64(-1), z, z
    return np.int64(base + int(fy) * (nx + 3) + int(fx)), _bspline(ux - fx), _bspline(uy - fy)


@numba.njit(cache=True)
def _compose_kernel(
    points: np.ndarray,
    group: np.ndarray,
    spacing: np.ndarray,
    origin: np.ndarray,
    cells: np.ndarray,
    base: np.ndarray,
    control: np.ndarray,
) -> np.ndarray:  # pragma: no cover - compiled
    """Move each point through its group's levels in order (the composition is a loop per point).

    ``spacing`` (L,), ``origin`` (L, G, 2), ``cells`` (L, G, 2) (0 cells: level unused by the group),
    ``base`` (L, G) offsets into the flat ``control`` (T, 2) of all levels. Points are independent.
    """
    out = points.copy()
    n_levels = spacing.shape[0]
    for m in numba.prange(points.shape[0]):
        g = group[m]
        x = out[m, 0]
        y = out[m, 1]
        for lv in range(n_levels):
            ny = cells[lv, g, 0]
            nx = cells[lv, g, 1]
            if ny == 0:
                continue
            row0, bx, by = _locate(x, y, origin[lv, g, 0], origin[lv, g, 1], spacing[lv], ny, nx, base[lv, g])
            if row0 < 0:
                continue
            dx = 0.0
            dy = 0.0
            for a in range(4):
                row = row0 + a * (nx + 3)
                for k in range(4):
                    w = by[a] * bx[k]
                    dx += w * control[row + k, 0]
                    dy += w * control[row + k, 1]
            x += dx
            y += dy
        out[m, 0] = x
        out[m, 1] = y
    return out


@dataclass(frozen=True)
class PackedLevels:
    """Levels of G warps packed for :func:`compose_packed` (what the layered warp evaluates through)."""

    spacing: np.ndarray  # (L,)
    origin: np.ndarray  # (L, G, 2)
    cells: np.ndarray  # (L, G, 2) int64
    base: np.ndarray  # (L, G) int64 into control
    control: np.ndarray  # (T, 2)

    @classmethod
    def from_stacks(cls, stacks: list[_LevelStack], n_groups: int) -> PackedLevels:
        """Concatenate fitted level stacks (empty list: every group is the identity)."""
        if not stacks:
            z = np.zeros((0, n_groups), np.int64)
            return cls(
                np.zeros(0), np.zeros((0, n_groups, 2)), np.zeros((0, n_groups, 2), np.int64), z, np.zeros((0, 2))
            )
        offsets = np.concatenate([[0], np.cumsum([len(s.control) for s in stacks])[:-1]])
        cells = np.stack([np.where(s.used[:, None], s.cells, 0) for s in stacks])
        return cls(
            np.array([s.spacing for s in stacks]),
            np.stack([s.origin for s in stacks]),
            cells,
            np.stack([s.base + off for s, off in zip(stacks, offsets, strict=True)]),
            np.concatenate([s.control for s in stacks]),
        )

    @classmethod
    def of_levels(cls, levels: tuple[FFDLevel, ...]) -> PackedLevels:
        """One warp's levels as group 0."""
        n = [lv.control.shape[0] * lv.control.shape[1] for lv in levels]
        return cls(
            np.array([lv.spacing for lv in levels], dtype=np.float64),
            np.array([[lv.origin] for lv in levels], dtype=np.float64).reshape(-1, 1, 2),
            np.array([[lv.cells] for lv in levels], dtype=np.int64).reshape(-1, 1, 2),
            np.cumsum([0, *n])[:-1].astype(np.int64).reshape(-1, 1),
            np.concatenate([lv.control.reshape(-1, 2) for lv in levels]) if levels else np.zeros((0, 2)),
        )

    def apply(self, points: np.ndarray, group: np.ndarray) -> np.ndarray:
        """Each point (M, 2) pixels moved through the composed levels of its group (M,) → (M, 2)."""
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if len(self.spacing) == 0 or len(pts) == 0:
            return pts.copy()
        return _compose_kernel(
            pts, np.ascontiguousarray(group, dtype=np.int64), self.spacing, self.origin, self.cells, self.base,
            self.control,
        )  # fmt: skip


def _check_data(points: np.ndarray, targets: np.ndarray, weights: np.ndarray | None, finest_spacing: float):
    pts = _as_points(points, "points")
    tgt = _as_points(targets, "targets")
    if tgt.shape != pts.shape:
        raise ValueError(f"targets must have the shape of points {pts.shape}, got {tgt.shape}")
    if weights is None:
        rho = np.ones(len(pts))
    else:
        rho = np.asarray(weights, dtype=np.float64)
        if rho.shape != (len(pts),):
            raise ValueError(f"weights must have shape ({len(pts)},), got {rho.shape}")
        if not np.all(np.isfinite(rho)) or np.any(rho < 0):
            raise ValueError("weights must be finite and non-negative")
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(tgt))):
        raise ValueError("points and targets must be finite")
    if not (np.isfinite(finest_spacing) and finest_spacing > 0):
        raise ValueError(f"finest_spacing must be a positive number of pixels, got {finest_spacing}")
    return pts, tgt, rho


def fit_injective_ffd(
    points: np.ndarray,
    targets: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    finest_spacing: float = 4.0,
    coarsest_spacing: float | None = None,
    max_repeats: int = 4,
    finest_repeats: int = 6,
    tolerance: float = 0.01,
) -> FFDWarp:
    """Fit a one-to-one multilevel FFD taking ``points`` to ``targets`` (Lee, Chwa, Shin, Wolberg 1995).

    Levels of spacing ``coarsest_spacing, /2, …, finest_spacing`` are fitted in turn to the residual left
    by the composition of the previous ones, every control displacement clamped to ``±0.48 h``, so each
    level, and hence the warp, is one-to-one with a positive Jacobian determinant everywhere (see the
    module docstring). Where the data conflict (two close points pulled apart or across each other) the
    warp gives way rather than folding: such data are not met exactly.

    Parameters
    ----------
    points : (N, 2) float
        Data positions in the source image, pixels (x right, y down).
    targets : (N, 2) float
        Where each point should go, pixels.
    weights : (N,) float or None
        Data weights ``rho_c`` ≥ 0 (None: all 1). A point with weight 0 is ignored. A small weight only
        matters where other points compete for the same controls.
    finest_spacing : float
        Spacing of the finest lattice, pixels; data closer than about this are fitted as one.
    coarsest_spacing : float or None
        Spacing of the first lattice (rounded to ``finest_spacing`` times a power of two). None: the
        smallest such spacing at least a quarter of the data's extent and at least the largest displacement
        component (:func:`default_coarsest_spacing`).
    max_repeats : int
        Most passes at one spacing while the clamp leaves residual.
    finest_repeats : int
        Most passes at the finest spacing while the residual exceeds ``tolerance``.
    tolerance : float
        Residual (pixels, per component) below which a point counts as met.

    Returns
    -------
    FFDWarp
        The composed warp; the identity when there are no data (or none with positive weight).
    """
    pts, tgt, rho = _check_data(points, targets, weights, finest_spacing)
    keep = rho > 0
    pts, tgt, rho = pts[keep], tgt[keep], rho[keep]
    if len(pts) == 0:
        return IDENTITY
    if coarsest_spacing is None:
        coarsest_spacing = default_coarsest_spacing(pts, tgt - pts, finest_spacing)
    stacks = _fit_composed_batched(
        pts, tgt, rho, np.zeros(len(pts), np.int64), 1, float(finest_spacing), np.array([float(coarsest_spacing)]),
        max(1, int(max_repeats)), max(1, int(finest_repeats)), float(tolerance),
    )  # fmt: skip
    return _stacks_to_warp(stacks, 0)


def fit_summed_mba(
    points: np.ndarray,
    targets: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    finest_spacing: float = 4.0,
    coarsest_spacing: float | None = None,
) -> FFDWarp:
    """Plain multilevel B-spline approximation (Lee, Wolberg, Shin 1997): levels summed, no clamp.

    The same BA passes and spacings as :func:`fit_injective_ffd`, one pass per level at the original data
    positions, each fitting the residual of the sum so far. Smooth and close to interpolating, but **not**
    one-to-one: large or conflicting displacements fold the image over. Kept as the reference that shows
    why the layered warp uses :func:`fit_injective_ffd`.

    Parameters
    ----------
    points, targets : (N, 2) float
        Data positions and where they should go, pixels.
    weights : (N,) float or None
        Data weights ≥ 0 (None: all 1).
    finest_spacing, coarsest_spacing : float
        As in :func:`fit_injective_ffd`.

    Returns
    -------
    FFDWarp
        With ``composed=False``.
    """
    pts, tgt, rho = _check_data(points, targets, weights, finest_spacing)
    keep = rho > 0
    pts, tgt, rho = pts[keep], tgt[keep], rho[keep]
    if len(pts) == 0:
        return FFDWarp((), composed=False)
    if coarsest_spacing is None:
        coarsest_spacing = default_coarsest_spacing(pts, tgt - pts, finest_spacing)
    cur = pts.copy()
    levels = []
    for h in _spacing_ladder(float(finest_spacing), float(coarsest_spacing)):
        lo = pts.min(axis=0) - 3.0 * h
        nx, ny = (int(n) for n in np.maximum(np.ceil((pts.max(axis=0) + 3.0 * h - lo) / h), 1))
        st = _stencil(pts, lo, h, ny, nx)
        ctrl = _ba_controls(pts, tgt - cur, rho, np.zeros(len(pts), np.int64), lo[None], [[ny, nx]], [0], h,
                            (ny + 3) * (nx + 3))  # fmt: skip
        cur += _gather_eval(st, ctrl)
        ctrl.setflags(write=False)
        levels.append(FFDLevel(lo, h, ctrl.reshape(ny + 3, nx + 3, 2)))
    return FFDWarp(tuple(levels), composed=False)
