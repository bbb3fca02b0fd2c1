"""Automatic pose fit (the paper's "could be automated", §3.1): the least pose change that explains a drawing.

The unknowns are a rotation vector per fitted joint, in the joint's local frame after its clip rotation, and a root
offset in the image plane (:mod:`~.pose_model`). The cost is the robust distance between the posed character's
visible lines and the drawing's ink, plus anchors (:mod:`~.pose_objective`), plus a prior from the character's own
range of motion (:mod:`~.pose_prior`); a Levenberg–Marquardt solver runs it coarse to fine (:mod:`~.pose_solver`).
On top of that, this module picks among poses, because a drawing is one view and is right in the picture long before
it is right in 3D:

1. **Multi-start.** Three coarse starts from the unedited pose (or ``start``) under the range-of-motion prior alone
   (so they can reach the drawing's basin); the ``carry`` whose lines lie best on the ink (symmetric chamfer; the
   second only within ``carry_ratio`` of the first) are refined to full size under the full prior, least-3D-change
   terms included (every later stage uses it too), and the one that passes the acceptance test, then the one closer
   to the ink, is kept. When sliding the unedited lines over the image lays them clearly better on the ink
   (:func:`~.pose_stages.shift_start`: a drawing that moves the whole character), the same runs again from the root
   moved by that shift, and the better of the two is kept.
2. **Least change.** The prior (:mod:`~.pose_prior`) charges each joint's turn by the 3D vertex displacement it
   causes and by how far outside the character's own range of motion it goes, saturating for large changes. Each
   fitted joint's share of the change is measured as the image motion of the line points below
   it (``√(vᵀ M_jj v)``, ``M`` the pixel Gauss–Newton matrix over those points). Joints under ``sparse_px`` are held
   at zero and the finest levels are refitted: the drawing moves the joints it needs, not every joint a little. The
   sparse pose is kept unless it lies clearly farther from the ink.
3. **A limb no line reaches** (:mod:`~.pose_parts` finds drawn strokes outside the fitted figure that no line
   explains): the limbs nearest such a stroke are swung over the sphere (:func:`~.pose_search.direction_search`)
   and the best direction refined from there; kept when closer to the drawing. No hard cap on a joint's angle
   (``max_angle`` defaults to π, where a rotation vector wraps).
4. **Depth flips** (:func:`~.pose_search.depth_flips`): every limb leaning along the view ray is also tried
   reflected in depth, refined at full size (and the limbs carrying an anchor the fit hides, however little they
   lean). Of the candidates that explain the drawing as well as the best (residual within ``same_px`` or
   ``same_ratio``), the one hiding the fewest anchors, then with the least prior cost — the nearest the capture — is
   the fit; others within ``alt_px`` or ``alt_ratio`` are ``alternatives`` (three at most), each with its residual
   and prior cost, for the editor to offer.
5. **Honest acceptance.** Globally: the mean distance from the fitted lines to the ink's centre line must be at most
   ``fail_px`` (default 0.6 % of the image diagonal) and the lines must explain ``min_explained`` of the ink,
   otherwise the fit reports ``converged=False`` with a "could not fit" message naming the residual; so does a
   drawing without ink. Per part (:func:`~.pose_parts.part_flags`): a part moved with no ink under its lines is put
   back (the joints that carry it held at zero, the finest levels refitted) and reported if that does not take; a
   drawn stroke touching the figure that no line explains is a flag naming the part and its image region, and such
   a fit's message starts "partly fitted", never "fitted" (:attr:`PoseFit.partial`).
6. **Mirror check.** A near-symmetric character can bend into a drawing mirrored left to right, so the mirrored
   drawing is fitted too, from the unedited pose (whatever ``start`` says), one coarse start and at most
   ``mirror_outer`` outer iterations a finer level, to full size; when its residual is below ``mirror_ratio`` times
   the drawing's own and it passes the acceptance test itself, the drawing is refused as flipped (compared at full
   size: half way, hatching and the last pixels of a limb still decide).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from drawover.geometry.mesh import weld_by_position
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.stylize.motion_edit import PoseOffset
from drawover.stylize.pose_model import PoseModel
from drawover.stylize.pose_objective import InkState, Measure, PoseObjective, anchor_arrays
from drawover.stylize.pose_parts import PartFlag
from drawover.stylize.pose_prior import displacement_blocks, range_prior
from drawover.stylize.pose_solver import PoseFitStopped, schedules
from drawover.stylize.pose_stages import (
    PoseAlternative,
    Problem,
    depth_candidates,
    fit_flags,
    hold_unsupported,
    least_change,
    multi_start,
    search_limbs,
    shift_start,
)
from drawover.view.camera import Camera
from drawover.view.lines import line_topology

__all__ = ["PoseAlternative", "PoseFit", "PoseFitSettings", "PoseFitStopped", "PoseModel", "fit_pose"]


@dataclass(frozen=True)
class PoseFitSettings:
    """The pose fit's knobs (:func:`fit_pose`); the defaults are what the pipeline and the editor use.

    Attributes
    ----------
    max_angle : float
        Largest rotation (radians) a fitted joint may turn (π: no cap short of the wrap).
    prior : float
        Weight of the range-of-motion prior (:func:`~.pose_prior.range_prior`'s ``weight``: px² of mean line
        distance per rad² about an axis the clips turn the joint 0.35 rad about).
    root_depth : bool
        Let the root move in depth too (default: only in the image plane).
    displacement, depth_displacement : float
        ``k`` of the least-3D-change priors (:func:`~.pose_prior.displacement_blocks`): a mean vertex displacement
        of 1 % of the character's height (in any direction; along the view rays, which the drawing cannot see)
        costs as much as ``k · 1 %`` of its height in pixels, squared.
    prior_cap : float
        The most one joint's prior may cost (px², :mod:`~.pose_objective`): large changes the ink demands stay possible.
    root_px : float
        A root move of this many pixels (at the character's depth) costs as much as 1 px² of mean line distance.
    levels, outer : sequence of int, optional
        One explicit schedule (scales ending at 1, outer iterations per level) instead of the default starts.
    anchor_weight, ink_weight, robust_px, prior_growth, steps
        The objective's and the solver's (:mod:`~.pose_objective`, :mod:`~.pose_solver`).
    fail_px : float, optional
        Largest residual (px) a fit may leave; default 0.6 % of the image diagonal.
    min_explained : float
        Least fraction of the ink's centre line within ``2 robust_px`` of the fitted lines.
    carry, carry_ratio
        How many coarse starts go on to full size, and how close to the best the second must be.
    sparse_px : float
        Joints whose change moves their line points less than this (px, root mean square) are held at zero.
    search : bool
        Swing the limbs near an unexplained stroke over the sphere (module notes, 3).
    alternatives : bool
        Try the depth flips (module notes, 4).
    same_px, same_ratio : float
        A candidate explains the drawing as well as the best when its residual is within ``same_px`` or
        ``same_ratio`` times the best's (the fit is the one of those nearest the capture).
    alt_px, alt_ratio : float
        The same for the alternatives offered beside the fit (a flipped limb under perspective is a little
        farther from the ink than the fit, and still a reading the animator may mean).
    check_mirror, mirror_ratio, mirror_outer
        The mirror check (module notes, 6).
    """

    max_angle: float = np.pi
    prior: float = 1.0
    root_depth: bool = False
    root_px: float = 20.0
    prior_cap: float = 2.0
    displacement: float = 0.02
    depth_displacement: float = 0.1
    levels: Sequence[int] | None = None
    outer: Sequence[int] | None = None
    anchor_weight: float = 1.0
    ink_weight: float = 0.3
    robust_px: float = 2.5
    prior_growth: float = 4.0
    steps: int = 4
    fail_px: float | None = None
    min_explained: float = 0.5
    carry: int = 2
    carry_ratio: float = 1.5
    sparse_px: float = 1.0
    search: bool = True
    alternatives: bool = True
    same_px: float = 0.3
    same_ratio: float = 1.1
    alt_px: float = 0.75
    alt_ratio: float = 1.5
    check_mirror: bool = True
    mirror_ratio: float = 0.9
    mirror_outer: int = 2


@dataclass(frozen=True, eq=False)
class PoseFit:
    """The result of :func:`fit_pose`.

    Attributes
    ----------
    offset : PoseOffset
        Dense offsets (rotation vectors on the fitted joints, the root offset in the root's local
        translation), ready for :class:`~drawover.stylize.motion_edit.MotionEdit`.
    joints : dict of str to (3,) ndarray
        Fitted rotation vector (radians, local frame) of every fitted joint that moved.
    root_offset : (3,) ndarray
        World-space root offset (file units), as a shot's ``pose.root_offset``.
    residual_px_before, residual_px_after : float
        Mean distance (pixels) from the visible lines to the ink's centre line, at the unedited
        pose and at the fitted one (``inf`` for a drawing without ink).
    converged : bool
        False when the drawing could not be fitted (see ``message``); the offsets are then not to be used.
    message : str
        One line: what the fit reached, or why it could not fit.
    iterations : int
        LM steps taken over all stages.
    seconds : float
        Wall time of the fit.
    mirror_residual_px : float
        The residual of the fit to the drawing mirrored left to right (``nan`` when it was not checked).
    flags : tuple of PartFlag
        Parts the drawing does not support (:mod:`~.pose_parts`); with any but stray ink the fit is "partly fitted"
        (:attr:`partial`).
    alternatives : tuple of PoseAlternative
        Depth-flipped poses that explain the drawing as well, nearest the capture first.
    prior_cost : float
        The fitted pose's prior cost.
    """

    offset: PoseOffset
    joints: dict[str, np.ndarray]
    root_offset: np.ndarray
    residual_px_before: float
    residual_px_after: float
    converged: bool
    message: str
    iterations: int = 0
    seconds: float = 0.0
    history: tuple = field(default=(), repr=False)
    attempted: PoseOffset | None = field(default=None, repr=False)
    mirror_residual_px: float = float("nan")
    flags: tuple[PartFlag, ...] = ()
    alternatives: tuple[PoseAlternative, ...] = ()
    prior_cost: float = 0.0

    @property
    def partial(self) -> bool:
        """A drawn stroke touching the figure is not explained (an ``"unexplained"`` flag): the fit is "partly
        fitted" and the pipeline does not use it. (A part moved with no ink under it that holding its joints could
        not fix, ``"unsupported"``, and stray ink are reported but do not make a fit partial.)"""
        return any(f.kind == "unexplained" for f in self.flags)


def fit_pose(
    character: Character,
    clip: Clip,
    frame: int,
    camera: Camera,
    drawing,
    *,
    anchors: Sequence = (),
    joints: Sequence[str] | None = None,
    root: bool = True,
    start: Mapping[str, Sequence[float]] | None = None,
    settings: PoseFitSettings | None = None,
    prior_clips: Sequence[Clip] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> PoseFit:
    """Fit joint rotation offsets (and a root offset) so that R(te)'s visible lines lie on the drawing's ink.

    Parameters
    ----------
    character : Character
    clip : Clip
        The clip to start from (with any other edits already applied); frame ``frame`` is the example frame.
    frame : int
    camera : Camera
        The camera the drawing was made from; the drawing is ``camera.height × camera.width``.
    drawing : Drawing or None
        A :class:`~drawover.io.drawing.Drawing` (its ``mask`` and ``skeleton`` are used) or anything with a
        boolean ``mask``; None or no ink gives a failed fit.
    anchors : sequence of Anchor
        Mesh points (vertex, or ``t`` along an edge) with drawing positions; heavily weighted residuals.
    joints : sequence of str, optional
        Names of the joints to fit; None: every skin joint.
    root : bool
        Also fit a root offset (in the image plane unless ``settings.root_depth``).
    start : mapping of joint name to rotation vector, optional
        Starting offsets (default none).
    settings : PoseFitSettings, optional
    prior_clips : sequence of Clip, optional
        The clips whose range of motion the prior learns (default ``clip`` and every other clip of the character,
        sampled at ``clip.fps``).
    should_stop : callable, optional
        Asked between the solver's iterations (and once before the model is built); when it answers True the fit
        raises :class:`PoseFitStopped` (the editor's cancel: the work stops instead of running on unwanted).

    Returns
    -------
    PoseFit

    Raises
    ------
    PoseFitStopped
        When ``should_stop`` answered True.
    """
    t_start = time.perf_counter()
    st = settings or PoseFitSettings()
    sk = character.skeleton
    H, W = camera.height, camera.width
    failed = _refusal(sk.n_nodes, t_start)
    mask = None if drawing is None else np.asarray(drawing.mask, bool)
    if mask is None or not mask.any():
        return failed("could not fit the pose: the drawing has no ink (residual inf px)")
    if mask.shape != (H, W):
        return failed(f"could not fit the pose: the drawing is {mask.shape[1]}x{mask.shape[0]}, the camera {W}x{H}")
    skel = getattr(drawing, "skeleton", None)
    if skel is None or not np.any(skel):
        from skimage.morphology import skeletonize

        skel = skeletonize(mask)
    skel = np.asarray(skel, bool)
    if should_stop is not None and should_stop():
        raise PoseFitStopped("the pose fit was stopped")
    pb = _problem(character, clip, frame, camera, InkState.of(mask, skel), anchors, joints, root, st, prior_clips)
    pb.should_stop = should_stop
    model = pb.model
    x = np.zeros(model.n_params)
    for name, rv in (start or {}).items():
        i = int(np.flatnonzero(model.js == sk.index(name))[0])
        x[3 * i : 3 * i + 3] = rv
    m0 = pb.measure(np.zeros(model.n_params))
    if not np.isfinite(m0.residual):
        return failed("could not fit the pose: no visible lines of the character at this frame")
    xs = shift_start(pb, m0, x) if st.search else None
    x, m = multi_start(pb, pb.objective, x, fine=pb.settle)
    if xs is not None:  # the drawing moves the whole character: also start from the shift that lays it on the ink
        x2, m2 = multi_start(pb, pb.objective, xs, fine=pb.settle)
        if (not pb.accepts(m2), m2.chamfer) < (not pb.accepts(m), m.chamfer):
            x, m = x2, m2
    if st.search:
        x, m = search_limbs(pb, x, m, skel)
    free = None
    if pb.accepts(m):
        x, m, free = least_change(pb, x, m)
        x, m, free = hold_unsupported(pb, x, m, skel, free)
    alternatives: list = []
    if st.alternatives and pb.accepts(m):
        x, m, alternatives = depth_candidates(pb, x, m, free)
    if not pb.accepts(m):
        return _not_fitted(pb, m0, m, x, t_start)
    mirror = float("nan")
    if st.check_mirror:
        flipped = InkState.of(mask[:, ::-1].copy(), skel[:, ::-1].copy())
        _, mm = multi_start(pb, pb.objective.with_ink(flipped), np.zeros(model.n_params), one_start=True,
                             fine=pb.settle.with_ink(flipped))  # fmt: skip
        mirror = mm.residual
        if mm.residual < st.mirror_ratio * m.residual and pb.accepts(mm):
            msg = (f"could not fit the pose to the drawing: it matches the character better mirrored left to right "
                   f"(residual {mm.residual:.2f} px mirrored, {m.residual:.2f} px as drawn); check that the drawing "
                   "is not flipped")  # fmt: skip
            return failed(msg, m0.residual, m.residual, pb, model.offset(x), mirror)
    flags = fit_flags(pb, x, m, skel)
    return _fitted(pb, x, m0, m, flags, alternatives, mirror, t_start)


def _refusal(n_nodes: int, t_start: float):
    def failed(msg, before=np.inf, after=np.inf, pb=None, attempted=None, mirror=float("nan")) -> PoseFit:
        return PoseFit(PoseOffset.zeros(n_nodes), {}, np.zeros(3), before, after, False, msg,
                       pb.n_steps if pb else 0, time.perf_counter() - t_start, tuple(pb.history) if pb else (),
                       attempted=attempted, mirror_residual_px=mirror)  # fmt: skip

    return failed


def _problem(character, clip, frame, camera, ink, anchors, joints, root, st, prior_clips) -> Problem:
    """Model, prior and objective of one fit."""
    sk, mesh = character.skeleton, character.mesh
    js = sk.joint_indices if joints is None else np.array([sk.index(n) for n in joints], dtype=np.int64)
    T = camera.T_world_camera
    basis = np.eye(3) if st.root_depth else np.ascontiguousarray(T[:3, :2])  # camera right and up
    model = PoseModel(character, clip, frame, camera, js, root=root, root_basis=basis)
    # the root's prior in pixels at the character's depth: root_px of motion costs 1 px²
    V0 = model.vertices(model.G0)
    depth0 = float(np.median(camera.project(V0[:: max(1, mesh.n_vertices // 500)])[1]))
    px_per_unit = camera.fx if camera.orthographic else camera.fx / max(depth0, 1e-9)
    if prior_clips is None:
        prior_clips = [clip] + [character.clip(i, clip.fps) for i in range(len(character.animations))]
    prior = range_prior([c.rotation for c in prior_clips], clip.rotation[int(frame)], sk.names, js, model.n_root,
                        st.prior, (px_per_unit / st.root_px) ** 2)  # fmt: skip
    topology = line_topology(mesh.positions, mesh.faces, weld_by_position(mesh.positions))
    objective = PoseObjective(model, ink, topology, prior, anchor_arrays(anchors), st.ink_weight,
                              st.anchor_weight, st.robust_px, st.prior_growth, st.prior_cap)  # fmt: skip
    vertex_node = mesh.bone_node[mesh.bone_index[np.arange(mesh.n_vertices), np.argmax(mesh.bone_weight, axis=1)]]
    settle = objective
    if (st.displacement > 0 or st.depth_displacement > 0) and model.K:
        B = _displacement_prior(model, V0, vertex_node, st)
        settle = PoseObjective(model, ink, topology, prior + _block_diag(B, model.n_params),
                               anchor_arrays(anchors), st.ink_weight, st.anchor_weight, st.robust_px, st.prior_growth,
                               st.prior_cap)  # fmt: skip
    starts, tail = schedules(st.levels, st.outer, camera.width, camera.height)
    fail = 0.006 * float(np.hypot(camera.width, camera.height)) if st.fail_px is None else float(st.fail_px)
    return Problem(model, objective, settle, st, starts, tail, fail, 2.0 * st.robust_px, vertex_node, tuple(anchors))


def _displacement_prior(model: PoseModel, V0: np.ndarray, vertex_node: np.ndarray, st: PoseFitSettings) -> np.ndarray:
    """The least-3D-change blocks (:func:`~.pose_prior.displacement_blocks`, all motion and along the view rays),
    weighted ``(k · the character's height in px)²``. ``-> (K, 3, 3)``."""
    camera = model.camera
    height = float(np.ptp(V0[:, 1])) or 1.0
    h_px = float(np.ptp(camera.project(V0)[0][:, 1])) or 1.0
    member = model.desc[:, vertex_node]
    B = displacement_blocks(model.G0, model.js, V0, member, height) * (st.displacement * h_px) ** 2
    if st.depth_displacement > 0:
        rays = np.broadcast_to(camera.forward, V0.shape) if camera.orthographic else V0 - camera.eye
        rays = rays / np.linalg.norm(rays, axis=1, keepdims=True)
        B = B + displacement_blocks(model.G0, model.js, V0, member, height, rays) * (st.depth_displacement * h_px) ** 2
    return B


def _block_diag(blocks: np.ndarray, n: int) -> np.ndarray:
    """``(K, 3, 3)`` blocks on the diagonal of an ``(n, n)`` matrix (zeros after them)."""
    out = np.zeros((n, n))
    for k in range(len(blocks)):  # joints, not vertices
        out[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] = blocks[k]
    return out


def _not_fitted(pb: Problem, m0: Measure, m: Measure, x: np.ndarray, t_start: float) -> PoseFit:
    st = pb.settings
    why = (f"the residual is {m.residual:.2f} px after the fit ({m0.residual:.2f} px before; at most {pb.fail:.2f} px "
           "counts as a fit)" if not m.residual <= pb.fail else
           f"the residual is {m.residual:.2f} px but the lines explain only {100 * m.explained:.0f} % of the ink "
           f"(at least {100 * st.min_explained:.0f} % needed)")  # fmt: skip
    msg = (f"could not fit the pose to the drawing: {why}; check that the drawing shows this character at this frame "
           "from the shot's camera, or place anchors")  # fmt: skip
    return _refusal(pb.model.skeleton.n_nodes, t_start)(msg, m0.residual, m.residual, pb, pb.model.offset(x))


def _fitted(pb: Problem, x, m0: Measure, m: Measure, flags, alternatives, mirror, t_start) -> PoseFit:
    model = pb.model
    v, r = model.split(x)
    names = model.skeleton.names
    fitted = {names[j]: v[i].copy() for i, j in enumerate(model.js) if np.any(np.abs(v[i]) > 1e-9)}
    big = [f"{names[j]} {np.degrees(np.linalg.norm(v[i])):.0f}°" for i, j in enumerate(model.js)
           if np.linalg.norm(v[i]) > np.radians(5)]  # fmt: skip
    blocking = [f for f in flags if f.kind == "unexplained"]
    head = "partly fitted" if blocking else "fitted"
    msg = (f"{head} {len(fitted)} joint(s) in {pb.n_steps} steps: residual {m0.residual:.2f} px -> {m.residual:.2f} "
           f"px, {100 * m.explained:.0f} % of the ink explained" + (f" ({', '.join(big)})" if big else ""))  # fmt: skip
    if blocking:
        msg += "; not explained: " + "; ".join(f.describe() for f in blocking) + \
            " — place an anchor there or fit those joints by hand"  # fmt: skip
    msg += "".join(f"; {f.describe()}" for f in flags if f.kind != "unexplained")
    if alternatives:
        msg += f"; {len(alternatives)} depth alternative(s) nearly as close to the ink"
    return PoseFit(model.offset(x), fitted, r.copy(), m0.residual, m.residual, True, msg, pb.n_steps,
                   time.perf_counter() - t_start, tuple(pb.history), mirror_residual_px=mirror, flags=tuple(flags),
                   alternatives=tuple(alternatives), prior_cost=pb.settle.prior_cost(x))  # fmt: skip
