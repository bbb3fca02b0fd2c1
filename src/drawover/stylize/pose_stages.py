"""The pose fit's stages after the solver (:func:`~.pose_fit.fit_pose` wires them): multi-start, least change,
parts put back, the limb search and the depth candidates, each on one fit's fixed parts (:class:`Problem`).

See :mod:`~.pose_fit` for what each stage is for and how they follow each other.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from drawover.stylize.pose_model import PoseModel
from drawover.stylize.pose_objective import Measure, PoseObjective
from drawover.stylize.pose_parts import PartFlag, part_flags, point_parts
from drawover.stylize.pose_search import depth_flips, direction_search, shift_search
from drawover.stylize.pose_solver import coarse_to_fine
from drawover.view.raster import rasterize

__all__ = ["PoseAlternative", "Problem", "depth_candidates", "fit_flags", "hold_unsupported", "least_change",
           "multi_start", "search_limbs", "shift_start"]


@dataclass(frozen=True, eq=False)
class PoseAlternative:
    """A pose that explains the drawing about as well as the fit, but differs in depth (a limb flipped).

    Attributes
    ----------
    joints : dict of str to (3,) ndarray
        Rotation vectors, as :attr:`PoseFit.joints`.
    root_offset : (3,) ndarray
    residual_px : float
    prior_cost : float
        The prior's cost (the fit's is :attr:`PoseFit.prior_cost`): larger is farther from the capture.
    flipped : str
        The joint whose limb was reflected in depth.
    """

    joints: dict
    root_offset: np.ndarray
    residual_px: float
    prior_cost: float
    flipped: str

    def as_dict(self) -> dict:
        r = lambda a: [round(float(x), 6) for x in np.asarray(a).ravel()]  # noqa: E731
        return {"flipped": self.flipped, "residual_px": round(float(self.residual_px), 3),
                "prior_cost": round(float(self.prior_cost), 4),
                "pose": {"joints": {n: {"rotvec": r(v)} for n, v in self.joints.items()},
                         "root_offset": r(self.root_offset)}}  # fmt: skip



@dataclass
class Problem:
    """One fit's fixed parts: the model, the objective, the plans and the thresholds."""

    model: PoseModel
    objective: PoseObjective
    settle: PoseObjective  # the same with the least-3D-change prior: the fit's last stages
    settings: object  # PoseFitSettings
    starts: list
    tail: list
    fail: float
    explain_px: float
    vertex_node: np.ndarray
    anchors: tuple = ()
    n_steps: int = 0
    history: list = field(default_factory=list)
    should_stop: Callable[[], bool] | None = None  # asked between solver iterations (see coarse_to_fine)

    def clamp(self, x: np.ndarray) -> np.ndarray:
        K = self.model.K
        if K == 0:
            return x
        v = x[: 3 * K].reshape(-1, 3)
        ang = np.linalg.norm(v, axis=1)
        lim = self.settings.max_angle
        scale = np.where(ang > lim, lim / np.maximum(ang, 1e-12), 1.0)
        out = x.copy()
        out[: 3 * K] = (v * scale[:, None]).reshape(-1)
        return out

    def run(self, objective, x, schedule, mu=1e-2, free=None):
        x, k, hist, mu = coarse_to_fine(objective, x, schedule, mu, steps=self.settings.steps, clamp=self.clamp,
                                        free=free, should_stop=self.should_stop)  # fmt: skip
        self.n_steps += k
        return x, hist, mu

    def accepts(self, m: Measure) -> bool:
        return bool(m.residual <= self.fail and m.explained >= self.settings.min_explained)

    def measure(self, x, objective=None) -> Measure:
        return (objective or self.objective).measure(x, self.explain_px)


def multi_start(pb: Problem, objective, x_start: np.ndarray, one_start: bool = False,
                 fine=None) -> tuple[np.ndarray, Measure]:  # fmt: skip
    """Every coarse start (or, with ``one_start``, the second alone and ``mirror_outer`` iterations a finer level),
    the ``carry`` best by symmetric chamfer refined to full size with the objective ``fine`` (default the same), the
    best of those kept (one that passes the acceptance test before one that does not, then the smaller chamfer)."""
    fine = fine or objective
    st = pb.settings
    starts = [pb.starts[min(1, len(pb.starts) - 1)]] if one_start else pb.starts
    tail = [(s, min(int(n), int(st.mirror_outer))) for s, n in pb.tail] if one_start else pb.tail
    found = []
    for plan in starts:
        xc, hist, mu = pb.run(objective, x_start, plan)
        pb.history += hist
        score = pb.measure(xc, objective).chamfer if len(starts) > 1 else 0.0
        found.append((score, xc, mu))
    found.sort(key=lambda f: f[0])
    best = None
    for score, xc, mu in found[: max(1, int(st.carry))]:
        if best is not None and not score <= st.carry_ratio * found[0][0]:
            break
        xc, hist, _ = pb.run(fine, xc, tail, mu)
        m = pb.measure(xc, objective)
        rank = (not pb.accepts(m), m.chamfer)
        if best is None or rank < best[0]:
            best = (rank, xc, m, hist)
    _, x, m, hist = best
    pb.history += hist
    return x, m


def shift_start(pb: Problem, m0: Measure, x: np.ndarray, reach: float = 0.3,
                gain: float = 0.75) -> np.ndarray | None:
    """``x`` with the root moved so the unedited lines slide onto the ink (:func:`~.pose_search.shift_search`), or
    None: no root, or no shift within ``reach`` of the lines' image height that brings the capped chamfer under
    ``gain`` times its value without a shift (a drawing that moves the whole character, :mod:`~.pose_fit` notes, 1).
    """
    model = pb.model
    xy = m0.lines.xy
    if not model.n_root or len(xy) == 0:
        return None
    height_px = float(np.ptp(xy[:, 1]))
    shift, score, zero = shift_search(pb.objective.ink.edt, xy, pb.objective.ink.points(2), reach * height_px)
    if not (score < gain * zero and np.hypot(*shift) > 2.0 * pb.settings.robust_px):
        return None
    # the root's image motion per unit of each root parameter, at the character's centre (linear enough here)
    cam = model.camera
    c = model.vertices(model.G0).mean(axis=0)
    eps = 1e-3 * (float(np.ptp(model.vertices(model.G0)[:, 1])) or 1.0)
    pts = np.vstack([c, c + eps * model.root_basis.T])
    p = cam.project(pts)[0]
    J = (p[1:] - p[0]).T / eps  # (2, k)
    out = x.copy()
    out[3 * model.K :] += np.linalg.pinv(J) @ shift
    return out


def _joint_motion_px(pb: Problem, x: np.ndarray, m: Measure) -> np.ndarray:
    """Per fitted joint, the root-mean-square image motion (px) its offset gives the line points below it (a
    linearisation: ``√(v_jᵀ M_jj v_j)`` over those points). ``-> (K,)``."""
    model, ln = pb.model, m.lines
    K = model.K
    if K == 0 or len(ln.vertex) == 0:
        return np.zeros(K)
    G = model.pose(x)
    _, _, Dp = model.project_jacobian(model.points(G, ln.vertex, ln.bary))
    N = len(ln.vertex)
    Hm, _ = model.normal_equations(x, G, np.repeat(ln.vertex, 2, axis=0), np.repeat(ln.bary, 2, axis=0),
                                   Dp.reshape(-1, 3), np.ones(2 * N), np.zeros(2 * N))  # fmt: skip
    below = model.desc[:, point_parts(model.mesh, ln.vertex, ln.bary)].sum(axis=1)  # line points per joint
    v = x[: 3 * K].reshape(K, 3)
    blocks = np.stack([Hm[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] for k in range(K)])
    return np.sqrt(np.maximum(np.einsum("ka,kab,kb->k", v, blocks, v), 0.0) / np.maximum(below, 1))


def least_change(pb: Problem, x: np.ndarray, m: Measure) -> tuple[np.ndarray, Measure, np.ndarray | None]:
    """Hold the joints whose change is negligible at zero and refit the finest levels (:mod:`~.pose_fit` notes, 2).
    Returns the pose, its measure and which parameters are free (None: all)."""
    K = pb.model.K
    small = _joint_motion_px(pb, x, m) < pb.settings.sparse_px
    if K == 0 or not small.any():
        return x, m, None
    free = np.ones(pb.model.n_params, bool)
    free[: 3 * K] = np.repeat(~small, 3)
    xs = x.copy()
    xs[: 3 * K][np.repeat(small, 3)] = 0.0
    xs, hist, _ = pb.run(pb.settle, xs, pb.tail[-2:], free=free)
    ms = pb.measure(xs)
    pb.history += hist
    if pb.accepts(ms) and ms.residual <= max(pb.settings.same_ratio * m.residual, m.residual + pb.settings.same_px):
        return xs, ms, free
    return x, m, None


def hold_unsupported(pb: Problem, x: np.ndarray, m: Measure, skel: np.ndarray, free) -> tuple:
    """A part the fit moved with no ink under its lines goes back: the fitted joints that carry it (it hangs below
    them, and they carry little besides: at most three times its vertices, or a tenth of the mesh) are held at zero
    and the finest levels refitted; kept when the fit is still accepted and no farther from the ink than the
    least-change tolerance allows. Returns the pose, its measure and the free parameters."""
    model, st = pb.model, pb.settings
    flags = [f for f in fit_flags(pb, x, m, skel) if f.kind == "unsupported"]
    K = model.K
    if not flags or K == 0:
        return x, m, free
    names = model.skeleton.names
    size = model.desc[:, pb.vertex_node].sum(axis=1)  # vertices below each fitted joint
    v = x[: 3 * K].reshape(K, 3)
    hold = np.zeros(K, bool)
    for f in flags:  # a few parts
        node = names.index(f.part)
        part = int(np.sum(pb.vertex_node == node))
        hold |= model.desc[:, node] & (size <= max(3 * part, 0.1 * len(pb.vertex_node)))
    hold &= np.linalg.norm(v, axis=1) > 0
    if not hold.any():
        return x, m, free
    free2 = np.ones(model.n_params, bool) if free is None else free.copy()
    free2[: 3 * K] &= np.repeat(~hold, 3)
    xs = x.copy()
    xs[: 3 * K][np.repeat(hold, 3)] = 0.0
    xs, hist, _ = pb.run(pb.settle, xs, pb.tail[-2:], free=free2)
    pb.history += hist
    ms = pb.measure(xs)
    if pb.accepts(ms) and ms.residual <= max(st.same_ratio * m.residual, m.residual + st.same_px):
        return xs, ms, free2
    return x, m, free


def _hidden_anchors(pb: Problem, x: np.ndarray) -> int:
    """How many anchors the pose ``x`` hides (or puts outside the image)."""
    return len(_hidden_anchor_parts(pb, x))


def _hidden_anchor_parts(pb: Problem, x: np.ndarray) -> np.ndarray:
    """The parts (skeleton nodes) of the anchors the pose ``x`` hides or puts outside the image. ``-> (h,) int``"""
    if not pb.anchors:
        return np.zeros(0, np.int64)
    from drawover.stylize.correspond import anchor_mesh_points, anchors_visible

    V = pb.model.vertices(pb.model.pose(x))
    buf = rasterize(pb.model.camera, V, pb.model.mesh.faces, barycentrics=False)
    hidden = ~anchors_visible(list(pb.anchors), pb.model.camera, V, buf)
    vert, bary = anchor_mesh_points([a for a, h in zip(pb.anchors, hidden, strict=True) if h])
    return point_parts(pb.model.mesh, vert, bary) if hidden.any() else np.zeros(0, np.int64)


def _coverage(pb: Problem, x: np.ndarray) -> np.ndarray:
    V = pb.model.vertices(pb.model.pose(x))
    return rasterize(pb.model.camera, V, pb.model.mesh.faces, barycentrics=False).face_id >= 0


def fit_flags(pb: Problem, x: np.ndarray, m: Measure, skel: np.ndarray) -> list[PartFlag]:
    """The per-part flags of the fitted pose (:func:`~.pose_parts.part_flags`)."""
    model = pb.model
    cam = model.camera
    V0 = model.vertices(model.G0)
    V1 = model.vertices(model.pose(x))
    moved = np.linalg.norm(cam.project(V1)[0] - cam.project(V0)[0], axis=1)
    n = model.skeleton.n_nodes
    count = np.bincount(pb.vertex_node, minlength=n)
    moved_px = np.bincount(pb.vertex_node, weights=moved, minlength=n) / np.maximum(count, 1)
    diag = float(np.hypot(cam.width, cam.height))
    return part_flags(model.skeleton.names, model.mesh, m, skel, _coverage(pb, x), moved_px,
                      explain_px=max(2.0 * pb.explain_px, 0.025 * diag), min_stroke_px=0.04 * diag,
                      attach_px=0.03 * diag)  # fmt: skip


def search_limbs(pb: Problem, x: np.ndarray, m: Measure, skel: np.ndarray) -> tuple[np.ndarray, Measure]:
    """For the largest stroke no line explains, swing the nearest limbs over the sphere and refit from the best
    direction; keep what lies closer to the drawing (:mod:`~.pose_fit` notes, 3)."""
    flags = [f for f in fit_flags(pb, x, m, skel) if f.kind != "unsupported"]
    if not flags:
        return x, m
    f = flags[0]
    x0, y0, x1, y1 = f.region_px
    r, c = np.nonzero(skel)
    xy = np.stack([c + 0.5, r + 0.5], axis=1)
    stroke = xy[(xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)]
    best = (m.chamfer, x, m)
    for _, xs, _ in direction_search(pb.model, x, pb.vertex_node, pb.objective.ink.edt, stroke)[:2]:
        xs, hist, mu = pb.run(pb.objective, xs, pb.tail[:-2])
        pb.history += hist
        xs, hist, _ = pb.run(pb.settle, xs, pb.tail[-2:], mu)
        pb.history += hist
        ms = pb.measure(xs)
        if ms.chamfer < best[0] and pb.accepts(ms) or not pb.accepts(best[2]) and ms.chamfer < best[0]:
            best = (ms.chamfer, xs, ms)
    return best[1], best[2]


_SAME_POSE = 0.1  # parameter distance (about radians) under which two candidates are one reading


def depth_candidates(pb: Problem, x: np.ndarray, m: Measure, free) -> tuple[np.ndarray, Measure, list]:
    """The fit and its depth flips, refined at full size; the least prior cost among those that explain the drawing
    as well wins (:mod:`~.pose_fit` notes, 4). Each flip is refined twice: under the full prior (a candidate for the
    fit) and under the range prior alone (offered only). Returns the winner and the others, one per distinct pose,
    as :class:`PoseAlternative`."""
    st, model = pb.settings, pb.model
    cands = [(x, m, "")]
    flips = depth_flips(model, x, pb.vertex_node)
    hidden = _hidden_anchor_parts(pb, x)
    if len(hidden):  # the drawing shows those points: flip the limbs that carry them, however little they lean
        carry = model.desc[:, hidden].any(axis=1)
        flips += [f for f in depth_flips(model, x, pb.vertex_node, min_lean_deg=5.0, max_flips=2, only=carry)
                  if f[0] not in {k for k, _ in flips}]  # fmt: skip
    offered = []  # flips refined without the least-3D-change prior: readings to offer, never the fit itself
    for k, xf in flips:
        name = model.skeleton.names[int(model.js[k])]
        xs, hist, _ = pb.run(pb.settle, xf, pb.tail[-1:], free=free)
        pb.history += hist
        cands.append((xs, pb.measure(xs), name))
        # under that prior a flipped limb often comes back to the fit's side; refined under the range prior alone
        # it stays flipped, and that is the reading the animator may mean
        xo, hist, _ = pb.run(pb.objective, xf, pb.tail[-1:], free=free)
        pb.history += hist
        offered.append((xo, pb.measure(xo), name))
    best_res = min(c[1].residual for c in cands if pb.accepts(c[1]))

    def within(c, ratio, px):
        return pb.accepts(c[1]) and c[1].residual <= max(ratio * best_res, best_res + px)

    # anchors are points the drawing shows: a candidate that hides one behind another part is the wrong depth order
    key = {id(c): (_hidden_anchors(pb, c[0]), pb.settle.prior_cost(c[0])) for c in cands}
    win = min((c for c in cands if within(c, st.same_ratio, st.same_px)), key=lambda c: key[id(c)])
    # the other readings worth offering: close to the best, if not quite as close (a flipped limb under perspective)
    key.update({id(c): (_hidden_anchors(pb, c[0]), pb.settle.prior_cost(c[0])) for c in offered})
    others = []
    for c in sorted((c for c in cands + offered if c is not win and within(c, st.alt_ratio, st.alt_px)),
                    key=lambda c: key[id(c)]):  # fmt: skip
        if all(np.linalg.norm(c[0] - o[0]) > _SAME_POSE for o in [win, *others]) and len(others) < 3:
            others.append(c)
    alts = []
    for xa, ma, name in others:
        v, r = model.split(xa)
        joints = {model.skeleton.names[j]: v[i].copy() for i, j in enumerate(model.js) if np.any(np.abs(v[i]) > 1e-9)}
        alts.append(PoseAlternative(joints, r.copy(), ma.residual, pb.settle.prior_cost(xa),
                                    name or "(the local fit)"))  # fmt: skip
    return win[0], win[1], alts
