"""The pose fit's objective: how far a pose's visible lines are from a drawing's ink, and its normal equations.

Three kinds of residual, each robust, on mesh points of the posed character (:mod:`~.pose_model`):

- *line → ink*: for each visible silhouette, crease and boundary point of the posed mesh
  (:func:`~drawover.view.silhouettes.extract_chains`), ``d(x_i)``, the distance to the drawing's ink centre line
  (:func:`scipy.ndimage.distance_transform_edt`), sampled bilinearly; its gradient ``∇d`` is sampled from the same
  lightly blurred map;
- *ink → line*: for a subsample of the ink's centre line, the distance to the nearest projected line point (a
  KD-tree, re-matched at every evaluation, as in ICP), so lines cannot shrink into ink-dense areas and drawn parts
  pull the mesh parts nearest them;
- *anchors*: the projected anchor mesh point minus its drawing position, weighted ``anchor_weight`` each.

Line and ink residuals are mean-normalised and weighted by a Cauchy loss through IRLS weights
``1 / (1 + (d / c)²)``. The prior (:mod:`~.pose_prior`) is robust too: each joint's share ``q_j = ½ v_jᵀ Λ_j v_j``
costs ``q_j / (1 + q_j / τ)``, which grows like ``q_j`` for a small change and saturates at ``τ`` (``prior_cap``,
px²) for a large one, so a limb the ink clearly puts far away can get there (a quadratic prior against a bounded
data term would always win); its IRLS weight is ``1 / (1 + q_j / τ)²``. The root's share ``½ rᵀ Λ_r r`` is made
robust the same way: a drawing that moves the whole character far moves the root, not every joint.

**Levels.** At level ``s`` the lines are found on an image ``s`` times smaller (fewer, cheaper line points) and
the distance map is the block minimum of the full-resolution one over ``s × s`` blocks, blurred by one block; the
Cauchy scale and the prior grow with ``s`` (:class:`FitLevel`). Residuals are always in full-resolution pixels,
projected with the full camera. The line points are held fixed between re-extractions (visibility changes with
the pose), so an evaluation is a smooth function of the pose for the solver (:mod:`~.pose_solver`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from drawover.stylize.pose_model import PoseModel
from drawover.view.raster import rasterize
from drawover.view.silhouettes import extract_chains

__all__ = ["FitLevel", "InkState", "Lines", "Measure", "PoseObjective", "anchor_arrays"]

_MAX_INK_POINTS = 2500  # ink centre-line samples per level (a grid subsample)
MIN_LINE_POINTS = 8
FIT_SPACING_PX = 2


class _DistanceMap:
    """Distance to ink at one level: block minimum of the full-resolution EDT over ``s × s``, blurred."""

    def __init__(self, edt: np.ndarray, s: int) -> None:
        from scipy.ndimage import gaussian_filter

        H, W = edt.shape
        Hs, Ws = -(-H // s), -(-W // s)
        pad = np.full((Hs * s, Ws * s), np.inf)
        pad[:H, :W] = edt
        pad[:H, W:] = edt[:, -1:]
        pad[H:, :] = pad[H - 1 : H, :]
        d = pad.reshape(Hs, s, Ws, s).min(axis=(1, 3))
        if s > 1:
            d = gaussian_filter(d, 1.0, mode="nearest")
        else:
            d = gaussian_filter(d, 0.5, mode="nearest")
        self.s = s
        self.d = d
        gy, gx = np.gradient(d)
        self.gx, self.gy = gx / s, gy / s  # per full-resolution pixel

    def sample(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (full-resolution px) and its gradient at full-resolution pixels. ``-> (N,), (N, 2)``."""
        s = self.s
        Hs, Ws = self.d.shape
        u = np.clip(xy[:, 0] / s - 0.5, 0.0, Ws - 1.0)
        w = np.clip(xy[:, 1] / s - 0.5, 0.0, Hs - 1.0)
        i0 = np.minimum(np.floor(w).astype(np.int64), Hs - 2) if Hs > 1 else np.zeros(len(w), np.int64)
        j0 = np.minimum(np.floor(u).astype(np.int64), Ws - 2) if Ws > 1 else np.zeros(len(u), np.int64)
        i1, j1 = np.minimum(i0 + 1, Hs - 1), np.minimum(j0 + 1, Ws - 1)
        fy, fx = w - i0, u - j0

        def bil(m):
            return (m[i0, j0] * (1 - fx) + m[i0, j1] * fx) * (1 - fy) + (m[i1, j0] * (1 - fx) + m[i1, j1] * fx) * fy

        return bil(self.d), np.stack([bil(self.gx), bil(self.gy)], axis=1)


def _cauchy(r: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray]:
    """Cauchy loss ``ρ = c²/2 log(1 + (r/c)²)`` and its IRLS weight ``1/(1 + (r/c)²)``."""
    q = (r / c) ** 2
    return 0.5 * c * c * np.log1p(q), 1.0 / (1.0 + q)


def _ink_points(skel: np.ndarray, s: int) -> np.ndarray:
    """Centre-line pixels ``skel (H, W) bool``, one per ``s × s`` cell (at most about :data:`_MAX_INK_POINTS`)."""
    r, c = np.nonzero(skel)
    xy = np.stack([c + 0.5, r + 0.5], axis=1).astype(np.float64)
    if len(xy) == 0:
        return xy
    step = float(s)
    while True:
        cell = np.floor(xy / step).astype(np.int64)
        _, first = np.unique(cell[:, 0] * 1_000_003 + cell[:, 1], return_index=True)
        if len(first) <= _MAX_INK_POINTS:
            return xy[np.sort(first)]
        step *= 1.4


@dataclass
class InkState:
    """A drawing's ink as the fit uses it: mask, centre line, distance to it, and centre-line samples."""

    mask: np.ndarray
    skeleton: np.ndarray
    edt: np.ndarray
    tree: object
    _points: dict

    @classmethod
    def of(cls, mask: np.ndarray, skeleton: np.ndarray) -> InkState:
        from scipy.ndimage import distance_transform_edt
        from scipy.spatial import cKDTree

        ink = cls(mask, skeleton, distance_transform_edt(~skeleton), None, {})
        ink.tree = cKDTree(ink.points(1))
        return ink

    def points(self, s: int) -> np.ndarray:
        """Centre-line samples one per ``s × s`` cell (:func:`_ink_points`), cached."""
        if s not in self._points:
            self._points[s] = _ink_points(self.skeleton, s)
        return self._points[s]


@dataclass
class Lines:
    """Visible line points as mesh points, their pixels where extracted, and the image offset of each from
    its flat support (a refined silhouette lies on the smooth patch, off the flat face; held fixed while the
    pose moves a little)."""

    vertex: np.ndarray
    bary: np.ndarray
    xy: np.ndarray
    offset: np.ndarray


@dataclass(frozen=True, eq=False)
class _Eval:
    """One evaluation of the fit's cost: the pose and projected points it was taken at, the residuals and their
    robust weights. An accepted LM step's evaluation gives the next normal equations without recomputing it."""

    cost: float
    x: np.ndarray
    G: np.ndarray
    allv: np.ndarray
    allb: np.ndarray
    xy: np.ndarray
    Dp: np.ndarray
    li: np.ndarray
    d: np.ndarray
    gd: np.ndarray
    w_f: np.ndarray
    dist_b: np.ndarray
    m: np.ndarray
    w_b: np.ndarray
    a_res: np.ndarray




@dataclass(frozen=True, eq=False)
class FitLevel:
    """What one coarse-to-fine level evaluates with: its scale, distance map, ink samples, Cauchy scale and how many
    times stronger the prior is."""

    s: int
    dmap: _DistanceMap
    ink_xy: np.ndarray
    c: float
    prior: float


class PoseObjective:
    """The robust cost of a pose against one drawing (module notes), with what the solver needs.

    Parameters
    ----------
    model : PoseModel
    ink : InkState
        The drawing's ink (:meth:`InkState.of`).
    topology
        :func:`~drawover.view.lines.line_topology` of the character's mesh.
    prior : (n, n) float
        ``Λ`` at full size.
    anchors : (vertex (A, 3) int, bary (A, 3) float, xy (A, 2) float)
        Anchor mesh points and their drawing positions.
    ink_weight, anchor_weight, robust_px, prior_growth : float
        Weight of the ink → line term, of each anchor's squared error, the Cauchy scale at full size (px), and the
        prior's growth per halving (``prior_growth ** log2(s)`` at level ``s``).
    prior_cap : float
        ``τ``: the most one joint's prior can cost at full size (px²; ``inf``: quadratic).
    """

    def __init__(self, model: PoseModel, ink: InkState, topology, prior: np.ndarray, anchors: tuple,
                 ink_weight: float, anchor_weight: float, robust_px: float, prior_growth: float,
                 prior_cap: float = np.inf) -> None:  # fmt: skip
        self.model, self.ink, self.topology = model, ink, topology
        self.prior = np.asarray(prior, np.float64)
        self.av, self.ab, self.axy = anchors
        self.n_anchor = len(self.axy)
        self.ink_weight, self.anchor_weight = float(ink_weight), float(anchor_weight)
        self.robust_px, self.prior_growth = float(robust_px), float(prior_growth)
        self.prior_cap = float(prior_cap)
        K = model.K
        self._blocks = np.stack([self.prior[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] for k in range(K)]) if K else \
            np.zeros((0, 3, 3))  # fmt: skip
        self._levels: dict[int, FitLevel] = {}

    def with_ink(self, ink: InkState) -> PoseObjective:
        """The same objective against another drawing."""
        m = self
        return PoseObjective(m.model, ink, m.topology, m.prior, (m.av, m.ab, m.axy), m.ink_weight, m.anchor_weight,
                             m.robust_px, m.prior_growth, m.prior_cap)  # fmt: skip

    def prior_terms(self, x: np.ndarray, scale: float = 1.0) -> tuple[float, np.ndarray, np.ndarray]:
        """The robust prior at ``x`` (module notes), ``scale`` times stronger: its cost, and the IRLS normal
        equations' terms ``(H (n, n), g (n,))`` it adds."""
        K = self.model.K
        v = x[: 3 * K].reshape(K, 3)
        Bv = np.einsum("kab,kb->ka", self._blocks, v)
        q = 0.5 * scale * np.einsum("ka,ka->k", v, Bv)
        tau = scale * self.prior_cap
        w = 1.0 / (1.0 + q / tau) ** 2 if np.isfinite(tau) else np.ones(K)
        cost = float(np.sum(q / (1.0 + q / tau))) if np.isfinite(tau) else float(q.sum())
        r = x[3 * K :]
        q_root = 0.5 * scale * float(r @ self.prior[3 * K :, 3 * K :] @ r)
        w_root = 1.0 / (1.0 + q_root / tau) ** 2 if np.isfinite(tau) else 1.0
        cost += q_root / (1.0 + q_root / tau) if np.isfinite(tau) else q_root
        Hm = self.prior * scale
        Hm[: 3 * K, : 3 * K] *= np.repeat(w, 3)[:, None]  # block diagonal: row k's block scaled by w_k
        Hm[3 * K :, 3 * K :] *= w_root
        g = Hm @ x
        return cost, Hm, g

    def prior_cost(self, x: np.ndarray) -> float:
        """The prior's cost at full size (px²): how far ``x`` is from the capture, as the fit weighs it."""
        return self.prior_terms(x)[0]

    def level(self, s: int) -> FitLevel:
        """The level of scale ``s`` (cached)."""
        if s not in self._levels:
            # ink samples no closer than FIT_SPACING_PX full-resolution pixels
            self._levels[s] = FitLevel(s, _DistanceMap(self.ink.edt, s), self.ink.points(max(s, FIT_SPACING_PX)),
                                       self.robust_px * s, float(self.prior_growth ** np.log2(s)))  # fmt: skip
        return self._levels[s]

    def lines(self, x: np.ndarray, s: int, spacing_px: float = 1.0) -> Lines:
        """The visible line points of the pose ``x``, found on an image ``s`` times smaller."""
        model, cam = self.model, self.model.camera
        G = model.pose(x)
        V = model.vertices(G)
        W, H = cam.width, cam.height
        cam_s = cam if s == 1 else cam.with_size(max(1, -(-W // s)), max(1, -(-H // s)))
        faces = model.mesh.faces
        buf = rasterize(cam_s, V, faces, barycentrics=False)
        ch = extract_chains(cam_s, V, faces, buf, topology=self.topology, spacing_px=spacing_px,
                            refine=None if s == 1 else 1)  # fmt: skip
        offset = np.zeros((len(ch.vertex), 2))
        if getattr(ch, "lift", None) is not None and len(ch.vertex):
            offset = ch.xy - cam_s.project(np.einsum("pk,pkc->pc", ch.bary, V[ch.vertex]))[0]
        return Lines(ch.vertex, ch.bary, ch.xy * s, offset * s)

    def evaluate(self, x: np.ndarray, ln: Lines, lv: FitLevel) -> _Eval | None:
        """Robust cost at ``x`` with the line points ``ln`` held, and what :meth:`normal` needs (None when too few
        line points are in front of the camera)."""
        from scipy.spatial import cKDTree

        model, na = self.model, self.n_anchor
        G = model.pose(x)
        allv = np.concatenate([ln.vertex, self.av]) if na else ln.vertex
        allb = np.concatenate([ln.bary, self.ab]) if na else ln.bary
        xy, z, Dp = model.project_jacobian(model.points(G, allv, allb))
        nl = len(ln.vertex)
        xy[:nl] += ln.offset
        li = np.flatnonzero(z[:nl] > 0)
        if len(li) < MIN_LINE_POINTS:
            return None
        d, gd = lv.dmap.sample(xy[li])
        rho_f, w_f = _cauchy(d, lv.c)
        cost = rho_f.mean()
        dist_b, nb = cKDTree(xy[li]).query(lv.ink_xy)  # ink -> nearest line point
        rho_b, w_b = _cauchy(dist_b, lv.c)
        cost += self.ink_weight * rho_b.mean()
        a_res = xy[nl:] - self.axy if na else np.zeros((0, 2))
        cost += self.anchor_weight * float(np.sum(a_res**2))
        cost += self.prior_terms(x, lv.prior)[0]
        return _Eval(float(cost), x, G, allv, allb, xy, Dp, li, d, gd, w_f, dist_b, li[nb], w_b, a_res)

    def normal(self, e: _Eval, lv: FitLevel) -> tuple[np.ndarray, np.ndarray]:
        """The normal equations ``(H, g)`` of the robust cost at an evaluation, its IRLS weights held."""
        # one residual per row: line -> ink (r = d, pixel gradient ∇d), ink -> its nearest line point
        # (r = distance, gradient the unit vector), and each anchor's x and y
        na = self.n_anchor
        nl, li, m = len(e.xy) - na, e.li, e.m
        u = (e.xy[m] - lv.ink_xy) / np.maximum(e.dist_b, 1e-9)[:, None]
        ia = np.repeat(np.arange(nl, nl + na), 2)
        rows = np.concatenate([li, m, ia])
        g = np.concatenate([np.einsum("na,nab->nb", e.gd, e.Dp[li]), np.einsum("na,nab->nb", u, e.Dp[m]),
                            e.Dp[nl:].reshape(-1, 3)])  # fmt: skip
        w = np.concatenate([e.w_f / len(li), self.ink_weight * e.w_b / len(lv.ink_xy),
                            np.full(2 * na, 2.0 * self.anchor_weight)])  # fmt: skip
        r = np.concatenate([e.d, e.dist_b, e.a_res.reshape(-1)])
        Hm, gv = self.model.normal_equations(e.x, e.G, e.allv[rows], e.allb[rows], g, w, r)
        _, Hp, gp = self.prior_terms(e.x, lv.prior)
        return Hm + Hp, gv + gp

    def measure(self, x: np.ndarray, explain_px: float) -> Measure:
        """How the visible lines of ``x`` lie on the ink at full size (:class:`Measure`)."""
        from scipy.spatial import cKDTree

        ln = self.lines(x, 1)
        if len(ln.vertex) < MIN_LINE_POINTS:
            return Measure(np.inf, 0.0, np.inf, ln, np.zeros(0))
        d_f, _ = self.ink.tree.query(ln.xy)  # visible lines are in front of the camera
        d_b, _ = cKDTree(ln.xy).query(self.ink.points(1))
        return Measure(float(d_f.mean()), float(np.mean(d_b <= explain_px)), 0.5 * float(d_f.mean() + d_b.mean()),
                       ln, d_f)  # fmt: skip


@dataclass(frozen=True, eq=False)
class Measure:
    """A pose's visible lines against the ink at full size.

    Attributes
    ----------
    residual : float
        Mean distance (px) from the lines to the ink's centre line.
    explained : float
        Fraction of the ink's centre-line pixels within ``explain_px`` of a line.
    chamfer : float
        Symmetric mean chamfer (px).
    lines : Lines
        The line points measured.
    line_to_ink : (N,) float
        Per line point, the distance to the ink's centre line (px).
    """

    residual: float
    explained: float
    chamfer: float
    lines: object = field(repr=False)
    line_to_ink: np.ndarray = field(repr=False)


def anchor_arrays(anchors: Sequence) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Anchors as mesh points and drawing positions: ``(vertex (A, 3), bary (A, 3), xy (A, 2))``."""
    if not anchors:
        return np.zeros((0, 3), np.int64), np.zeros((0, 3)), np.zeros((0, 2))
    from drawover.stylize.correspond import anchor_mesh_points

    av, ab = anchor_mesh_points(list(anchors))
    return av, ab, np.array([a.xy for a in anchors], dtype=np.float64).reshape(-1, 2)
