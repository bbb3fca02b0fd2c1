"""Stage 1 for a shot: every example's pose edit, fitted to its drawing where the shot says ``pose: "auto"``.

A pose fit of example ``k`` (:func:`~drawover.stylize.pose_fit.fit_pose`) starts from one clip, built in one
place (:func:`pose_fit_start`) for the pipeline, ``drawover fit-pose`` and the editor's Fit button alike:

- every *other* example's pose edit, eased as the export eases it, so the fitted pose is what the frame shows
  with the hand-made edits applied; an ``"auto"`` one enters with its fit where the caller has it (the pipeline
  and ``drawover fit-pose`` fit the ``"auto"`` examples in shot order, so the earlier ones are in), and is left
  out otherwise (the editor's Fit leaves them out, as Pose mode shows them unfitted; a later ``"auto"`` one whose
  range reaches this frame is fitted after this one and is not in);
- this example's own pose edit without the rotations of the joints being fitted: those are where the fit starts
  (``start``), so fitting again from a hand-tuned pose goes on from it, and the lengths, scales and joints that
  are not fitted stay as they are.

:meth:`FitStart.pose` turns the fit's rotations and root offset back into the example's pose edit.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drawover.errors import BadFileError, BadShotError, SolverError
from drawover.io.drawing import load_drawing
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.shot import JointOffset, PoseEdit, Shot, resolve_camera
from drawover.stylize.motion_edit import MotionEdit, apply_motion_edits, pose_offset

__all__ = ["FitStart", "PoseFitter", "edited_clip", "fit_auto_poses", "fit_drawing", "fit_example_pose",
           "pose_fit_report", "pose_fit_start"]


@dataclass(frozen=True, eq=False)
class FitStart:
    """Where a pose fit of one example starts (:func:`pose_fit_start`).

    Attributes
    ----------
    clip : Clip
        The clip the fit starts from: the other examples' edits and this example's ``base_pose``.
    base_pose : PoseEdit
        This example's pose edit without the fitted joints' rotation vectors.
    fitted : tuple of str
        The joints the fit may turn.
    joints : tuple of str or None
        As asked for (None: every skin joint, the fit's own default).
    start : dict of str to (3,) tuple of float
        Their present rotation vectors (where the fit starts).
    root : bool
        Whether the fit moves the whole character.
    """

    clip: Clip
    base_pose: PoseEdit
    fitted: tuple[str, ...]
    joints: tuple[str, ...] | None
    start: dict[str, tuple[float, ...]]
    root: bool

    def pose(self, joints: Mapping[str, np.ndarray], root_offset: np.ndarray) -> PoseEdit:
        """The example's pose edit for fitted rotation vectors ``joints`` and root offset (added to the base's).

        Values are rounded to 1e-6 as a shot file keeps them; a fitted joint left (nearly) unturned gets no
        rotation entry.
        """
        out = dict(self.base_pose.joints)
        for name in self.fitted:
            rv = joints.get(name)
            if rv is None or not np.any(np.abs(rv) > 1e-6):
                continue
            old = out.get(name, JointOffset())
            out[name] = JointOffset(rotvec=_rounded(rv), translation=old.translation, scale=old.scale)
        root = self.base_pose.root_offset
        if self.root:
            root = _rounded(np.asarray(root, dtype=np.float64) + np.asarray(root_offset, dtype=np.float64))
        return PoseEdit(dict(sorted(out.items())), root)


def _rounded(v) -> tuple[float, ...]:
    return tuple(round(float(x), 6) + 0.0 for x in np.asarray(v).ravel())


def pose_fit_start(shot: Shot, k: int, character: Character, clip: Clip, fits: Mapping[int, object] | None = None,
                   joints: Sequence[str] | None = None, root: bool | None = None) -> FitStart:  # fmt: skip
    """Where a pose fit of ``shot.examples[k]`` starts (see the module notes).

    Parameters
    ----------
    shot, character, clip
        ``clip`` unedited, at the shot's fps.
    k : int
        The example.
    fits : mapping of int to PoseFit, optional
        Fits of other ``pose: "auto"`` examples already made (by example index); other ``"auto"`` ones are left
        out.
    joints : sequence of str, optional
        The joints the fit may turn (default every skin joint).
    root : bool, optional
        Whether the fit moves the whole character (default: when fitting every joint).

    Returns
    -------
    FitStart
    """
    sk = character.skeleton
    fitted = tuple(sk.names[j] for j in sk.joint_indices.tolist()) if joints is None else tuple(joints)
    ex = shot.examples[k]
    own = PoseEdit() if ex.pose == "auto" else ex.pose
    start = {n: tuple(own.joints[n].rotvec) for n in fitted if n in own.joints and any(own.joints[n].rotvec)}
    kept = {n: JointOffset(translation=o.translation, scale=o.scale) if n in start else o
            for n, o in own.joints.items()}
    base = PoseEdit({n: o for n, o in kept.items() if o != JointOffset()}, own.root_offset)
    edits = []
    for j, e in enumerate(shot.examples):
        if j != k and e.pose == "auto":
            if fits is not None and j in fits:
                edits.append(MotionEdit(e.frame, e.before, e.after, fits[j].offset))
            continue
        pose = base if j == k else e.pose
        off = pose_offset(sk, clip, e.frame, pose.joints, pose.root_offset, f"examples[{j}].pose")
        if not off.is_zero():
            edits.append(MotionEdit(e.frame, e.before, e.after, off))
    asked = None if joints is None else tuple(joints)
    root = joints is None if root is None else root
    return FitStart(apply_motion_edits(clip, edits), base, fitted, asked, start, root)


PoseFitter = Callable[[int, FitStart], object]
"""``(k, start) -> PoseFit``: fits example ``k`` from ``start`` (the editor passes one that caches)."""


def fit_drawing(shot: Shot, k: int, camera):
    """Example ``k``'s drawing as its pose fit reads it (a ``Drawing``; ink or not).

    Raises
    ------
    BadShotError
        The drawing is missing or unreadable.
    """
    where = f"{shot.path}: examples[{k}].pose = 'auto'"
    path = Path(shot.examples[k].drawing)
    if not path.is_file():
        raise BadShotError(f"{where}: the drawing {path} is missing; the pose is fitted to it")
    try:
        return load_drawing(path, (camera.width, camera.height), allow_empty=True)
    except (BadShotError, BadFileError) as e:
        raise BadShotError(f"{where}: {e}") from None


def fit_example_pose(shot: Shot, k: int, character: Character, camera, start: FitStart, drawing,
                     should_stop=None):  # fmt: skip
    """Fit ``shot.examples[k]``'s pose to ``drawing`` (and the example's anchors) from ``start``. -> ``PoseFit``.

    ``drawing``: a :class:`~drawover.io.drawing.Drawing` (:func:`fit_drawing`), or None (no ink: a failed fit).
    ``should_stop``: see :func:`~drawover.stylize.pose_fit.fit_pose` (raises ``PoseFitStopped``).
    """
    from drawover.stylize.pose_fit import fit_pose

    ex = shot.examples[k]
    anchors = list(ex.anchors) if ex.anchors != "auto" else []
    return fit_pose(character, start.clip, int(ex.frame), camera, drawing, anchors=anchors,
                    joints=start.joints, root=start.root, start=start.start or None,
                    **({"should_stop": should_stop} if should_stop is not None else {}))  # fmt: skip


def fit_auto_poses(shot: Shot, character: Character, clip: Clip, upto: int | None = None,
                   fitter: PoseFitter | None = None) -> dict:  # fmt: skip
    """Fit the ``pose: "auto"`` examples before ``upto`` (default all) in shot order. ``-> {k: PoseFit}``.

    Each starts from :func:`pose_fit_start` with the fits before it; ``fitter`` (default
    :func:`fit_example_pose` with the shot's camera and :func:`fit_drawing`) makes each fit.

    Raises
    ------
    SolverError
        A fit that does not converge (its "could not fit" message, naming the residual), or one that is only partly
        fitted (naming each drawn stroke the fitted pose leaves unexplained, or part it moved off the ink, and
        where): the pipeline refuses a doubtful pose rather than using it.
    """
    fits: dict = {}
    camera = None
    for k, ex in enumerate(shot.examples[:upto]):
        if ex.pose != "auto":
            continue
        start = pose_fit_start(shot, k, character, clip, fits)
        if fitter is None:
            camera = camera or resolve_camera(shot, character, clip)
            fit = fit_example_pose(shot, k, character, camera, start, fit_drawing(shot, k, camera))
        else:
            fit = fitter(k, start)
        where = f"{shot.path}: examples[{k}].pose = 'auto'"
        if not fit.converged:
            raise SolverError(f"{where}: {fit.message}")
        if fit.partial:
            raise SolverError(f"{where}: could not fit the whole pose: {fit.message}")
        fits[k] = fit
    return fits


def edited_clip(shot: Shot, character: Character, clip: Clip, fits: dict | None = None,
                fitter: PoseFitter | None = None) -> Clip:  # fmt: skip
    """Stage 1 for a shot: the clip with every example's pose edit eased in and out.

    ``pose: "auto"`` examples are fitted first (:func:`fit_auto_poses`, which raises :class:`SolverError` rather
    than use a doubtful fit); ``fits``, when given, receives each :class:`~drawover.stylize.pose_fit.PoseFit` by
    example index.
    """
    done = fit_auto_poses(shot, character, clip, fitter=fitter)
    if fits is not None:
        fits.update(done)
    edits = []
    for k, ex in enumerate(shot.examples):
        if ex.pose == "auto":
            edits.append(MotionEdit(ex.frame, ex.before, ex.after, done[k].offset))
            continue
        off = pose_offset(character.skeleton, clip, ex.frame, ex.pose.joints, ex.pose.root_offset,
                          f"examples[{k}].pose")  # fmt: skip
        if not off.is_zero():
            edits.append(MotionEdit(ex.frame, ex.before, ex.after, off))
    return apply_motion_edits(clip, edits)


def pose_fit_report(fit) -> dict | None:
    """report.json's ``pose_fit`` entry of a :class:`~drawover.stylize.pose_fit.PoseFit` (None: no fit)."""
    if fit is None:
        return None
    r = lambda a: [round(float(x), 6) for x in np.asarray(a).ravel()]  # noqa: E731
    return {
        "message": fit.message,
        "residual_px_before": round(float(fit.residual_px_before), 3),
        "residual_px_after": round(float(fit.residual_px_after), 3),
        "seconds": round(float(fit.seconds), 3),
        "pose": {"joints": {name: {"rotvec": r(v)} for name, v in fit.joints.items()},
                 "root_offset": r(fit.root_offset)},
        "prior_cost": round(float(fit.prior_cost), 4),
        "flags": [f.as_dict() for f in fit.flags],
        "alternatives": [a.as_dict() for a in fit.alternatives],
    }  # fmt: skip
