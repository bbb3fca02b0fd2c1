"""Fit the pose to the drawing from the editor, and pick among the fit's depth alternatives.

"Fit pose to drawing" (:meth:`PoseFitting.fit_pose`) starts where the pipeline's fit starts
(:func:`~drawover.stylize.example_pose.pose_fit_start`), runs :func:`~drawover.stylize.example_pose.fit_example_pose`
outside the session's lock on a snapshot of the example (its drawing, anchors and pose) and writes the result as
one edit; a fit that does not converge changes nothing and its message goes back to the user. A partly fitted pose
is written too, with the parts of the drawing it does not explain in its answer. The fit's depth alternatives
(poses that explain the drawing as well, a limb toward rather than away from the camera) are kept per example
frame until that example changes; :meth:`PoseFitting.apply_alternative` writes one as one edit.

:class:`PoseFitting` is a part of :class:`~drawover.editor.session.Session` (a mixin): it uses the session's lock,
state and edits.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from drawover.shot import Shot, pose_to_dict
from drawover.stylize.example_pose import FitStart, fit_example_pose, pose_fit_start

from . import edits
from .cache import key_of
from .errors import EditorError

__all__ = ["PoseFitting"]


@dataclasses.dataclass(frozen=True)
class _FitJob:
    """What a pose fit at one frame starts from (taken under the session's lock, used outside it)."""

    shot: Shot
    k: int
    start: FitStart
    drawing: Any
    snapshot: tuple  # :meth:`Session._fit_snapshot` when it started


@dataclasses.dataclass
class _FitChoice:
    """The last pose fit at one frame, kept to apply its depth alternatives.

    ``valid`` holds the :meth:`Session._fit_snapshot` keys of the states the fit or an alternative left; in any
    other state the alternatives are stale.
    """

    start: FitStart
    alternatives: tuple
    valid: set = dataclasses.field(default_factory=set)

    def pose(self, joints: dict[str, np.ndarray], root_offset: np.ndarray) -> dict[str, Any]:
        """The example's pose for fitted rotation vectors ``joints`` and a fitted root offset (added to the base)."""
        return pose_to_dict(self.start.pose(joints, root_offset))


def _alternative_summary(index: int, alt) -> dict[str, Any]:
    """What the client shows of a :class:`~drawover.stylize.pose_fit.PoseAlternative`."""
    return {"index": index, "flipped": alt.flipped, "residual_px": round(float(alt.residual_px), 3),
            "prior_cost": round(float(alt.prior_cost), 4)}  # fmt: skip


class PoseFitting:
    """The session's pose fit (see the module notes)."""

    def fit_status(self) -> dict[str, Any] | None:
        """The pose fit in progress (``{"frame", "joints", "elapsed_s"}``), or None."""
        f = self.fitting
        if f is None:
            return None
        return {"frame": f["frame"], "joints": f["joints"], "elapsed_s": round(time.time() - f["started"], 1)}

    def _fit_joints(self, joints: Any, joint: Any, chain: Any) -> list[str] | None:
        """The joint names a fit may turn (None: every skin joint); :class:`EditorError` 422 for bad ones."""
        sk = self.character.skeleton
        skin_joint = self.skin_joint
        if joint is not None:
            if joints not in (None, "all"):
                raise EditorError(400, "give either joints (a list of names) or joint and chain, not both")
            n = 2 if chain is None else chain
            if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n <= 16:
                raise EditorError(422, f"chain = {n!r}: give 0 to 16 joints above the selected one")
            names = [sk.names[skin_joint(joint)]]
            while len(names) <= n:
                parent = self._joint_parent(sk.index(names[-1]))
                if parent is None:
                    break
                names.append(parent)
            return names
        if joints is None or joints == "all":
            return None
        if not isinstance(joints, list) or not joints:
            raise EditorError(422, 'joints must be "all" or a list of joint names')
        return list(dict.fromkeys(sk.names[skin_joint(n)] for n in joints))

    def fit_pose(self, frame: int, joints: Any = None, joint: Any = None, chain: Any = None,
                 root: Any = None, check: Callable[[], None] | None = None,
                 should_stop: Callable[[], bool] | None = None) -> dict[str, Any]:  # fmt: skip
        """Fit the pose of the example at ``frame`` to its drawing (and anchors); one undoable edit.

        Calls :func:`~drawover.stylize.pose_fit.fit_pose` from the example's current pose: the joints being
        fitted start from their present rotations (the other examples' edits and this pose's lengths, scales
        and other joints stay as they are), and the fitted root offset is added to the present one. The fit
        runs outside the session's lock; edits made meanwhile to this example make its result stale (409).
        A *partly fitted* pose (some drawn part not explained, or a part moved with no ink under it) is applied
        too, so the animator sees what it did; the answer says so (``partial``, ``flags``). The fit's depth
        alternatives are kept for this example until it changes: the ``alternative`` pose op applies one
        (:meth:`apply_alternative`).

        Parameters
        ----------
        frame : int
            The example's frame.
        joints : list of str or "all", optional
            The joints the fit may turn (default all).
        joint, chain : str, int, optional
            Instead of ``joints``: this joint and ``chain`` skin joints above it (default 2).
        root : bool, optional
            Also move the whole character (default: when fitting all joints).
        check : callable, optional
            Called before the fitted pose is written; what it raises (a cancelled job) leaves the pose as it was.
        should_stop : callable, optional
            Asked by the fit between its iterations (:meth:`~drawover.editor.jobs.Job.stopping`): a cancelled fit
            stops computing within one iteration and, like one cancelled at its end, writes nothing.

        Returns
        -------
        dict
            ``{"message", "residual_px_before", "residual_px_after", "joints" (how many turned), "seconds",
            "prior_cost", "partial", "flags" (each :meth:`~drawover.stylize.pose_parts.PartFlag.as_dict`),
            "alternatives" ([{"index", "flipped", "residual_px", "prior_cost"}])}``.

        Raises
        ------
        EditorError
            404 no example, 409 no drawing yet / a fit already running / the example changed meanwhile,
            422 bad joints or a fit that did not converge (the fit's "could not fit" message; nothing changes).
        """
        names = self._fit_joints(joints, joint, chain)
        if root is None:
            root = names is None
        if not isinstance(root, bool):
            raise EditorError(422, f"root = {root!r}: give true or false")
        from drawover.stylize.pose_solver import PoseFitStopped  # the fit's modules load on the first fit

        job = self._fit_job(frame, names, root)
        try:
            fit = fit_example_pose(job.shot, job.k, self.character, self.camera, job.start, job.drawing,
                                   should_stop=should_stop)  # fmt: skip
        except PoseFitStopped:
            if check is not None:
                check()  # raises the job's own JobCancelled (cancelled, or superseded)
            raise EditorError(409, f"the pose fit at frame {frame} was stopped; the pose is unchanged") from None
        finally:
            with self.lock:
                self.fitting = None
        message = " ".join(fit.message.split())
        if not fit.converged:
            raise EditorError(422, message[:1].upper() + message[1:] + "; the pose is unchanged")
        choice = _FitChoice(job.start, tuple(fit.alternatives))
        if check is not None:
            check()
        with self.lock:
            if self._fit_snapshot(frame) != job.snapshot:
                raise EditorError(409, f"the drawing frame {frame} changed while the pose was being fitted; "
                                       "press Fit pose again")  # fmt: skip
            self._set_pose(frame, choice.pose(fit.joints, fit.root_offset))
            choice.valid.add(self._fit_snapshot(frame))
            self._fit_choices[frame] = choice
        return {
            "message": message,
            "residual_px_before": round(float(fit.residual_px_before), 3),
            "residual_px_after": round(float(fit.residual_px_after), 3),
            "joints": len([n for n in job.start.fitted if n in fit.joints]),
            "seconds": round(float(fit.seconds), 2),
            "prior_cost": round(float(fit.prior_cost), 4),
            "partial": bool(fit.partial),
            "flags": [f.as_dict() for f in fit.flags],
            "alternatives": [_alternative_summary(i, a) for i, a in enumerate(fit.alternatives)],
        }

    def _fit_job(self, frame: int, names: list[str] | None, root: bool) -> _FitJob:
        """Check that a fit at ``frame`` can start, snapshot what it needs and mark it running (under the lock).

        The fit starts where the pipeline's does (:func:`~drawover.stylize.example_pose.pose_fit_start`): the other
        examples' poses (those left to ``"auto"`` shown unchanged, as the editor shows them) and this example's
        present pose, the fitted joints' rotations as the start.
        """
        with self.lock:
            if self.fitting is not None:
                raise EditorError(409, f"a pose fit at frame {self.fitting['frame']} is already running; wait for it")
            k = self.example_index(frame)
            if not self.drawing_file_exists(frame):
                raise EditorError(409, f"frame {frame} has no drawing yet; load one first: the pose is fitted to it")
            shot = self.shot
            start = pose_fit_start(shot, k, self.character, self.clip, None, names, root)
            job = _FitJob(shot, k, start, self._drawing(frame)[1], self._fit_snapshot(frame))
            self.fitting = {"frame": frame, "started": time.time(), "joints": "all" if names is None else len(names)}
            return job

    def _set_pose(self, frame: int, pose: dict[str, Any]) -> None:
        """Replace the pose of the example at ``frame`` (one edit)."""

        self.edit(lambda doc: edits.set_example(doc, self.example_index(frame, doc), pose=pose), anchors_of=None)

    def apply_alternative(self, frame: int, index: Any) -> dict[str, Any]:
        """Apply depth alternative ``index`` of the last fit at ``frame`` (one undoable edit).

        Its rotation vectors replace the fitted joints' ones and its root offset is added to the pose the fit
        started from, as the fit's own pose was applied. The alternatives stay on offer while the example is as
        the fit (or one of its alternatives) left it.

        Returns
        -------
        dict
            ``{"index", "flipped", "residual_px", "prior_cost"}`` of the alternative applied.

        Raises
        ------
        EditorError
            404 no example, 409 no fit at this frame or the example changed since (stale), 422 a bad ``index``.
        """
        with self.lock:
            self.example_index(frame)
            choice = self._fit_choices.get(frame)
            if choice is None:
                raise EditorError(409, f"frame {frame} has no pose fit to choose an alternative of; "
                                       "press Fit pose to drawing first")  # fmt: skip
            if self._fit_snapshot(frame) not in choice.valid:
                del self._fit_choices[frame]
                raise EditorError(409, f"the drawing frame {frame} changed since the pose was fitted, so its "
                                       "alternatives no longer apply; press Fit pose to drawing again")  # fmt: skip
            n = len(choice.alternatives)
            if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < n:
                which = f"give 0 to {n - 1}" if n else "it found none"
                raise EditorError(422, f"index = {index!r}: the last fit at frame {frame} found {n} depth "
                                       f"alternative(s); {which}")  # fmt: skip
            alt = choice.alternatives[index]
            self._set_pose(frame, choice.pose(alt.joints, alt.root_offset))
            choice.valid.add(self._fit_snapshot(frame))
        return _alternative_summary(index, alt)

    def alternative_docs(self, frame: int) -> list[dict[str, Any]]:
        """The state as each depth alternative of the last fit at ``frame`` would leave it, without applying any.

        Returns
        -------
        list of dict
            One shot document per alternative, in the fit's order (see :meth:`apply_alternative`).

        Raises
        ------
        EditorError
            404 no example, 409 no fit at this frame or the example changed since (the fit's choice is kept).
        """
        with self.lock:
            k = self.example_index(frame)
            choice = self._fit_choices.get(frame)
            if choice is None or self._fit_snapshot(frame) not in choice.valid:
                raise EditorError(409, f"frame {frame} has no current pose fit to show alternatives of; "
                                       "press Fit pose to drawing")  # fmt: skip
            docs = []
            for alt in choice.alternatives:
                docs.append(edits.set_example(self.doc, k, pose=choice.pose(alt.joints, alt.root_offset)))
            return docs

    def _fit_snapshot(self, frame: int) -> tuple:
        """What a fit at ``frame`` depends on: every pose, this example's anchors and its drawing."""
        try:
            e = self.doc["examples"][self.example_index(frame)]
        except EditorError:
            return (None,)
        return (self._pose_key(), key_of(e.get("anchors")), self._drawing_id(e["drawing"]))
