"""Posing by hand in the editor: the clip with the shot's pose edits, the skeleton as the picture shows it, and the
pose operations of the Pose mode.

The operations themselves are pure functions of :mod:`drawover.editor.pose_ops` (tested without HTTP); this part
of :class:`~drawover.editor.session.Session` (a mixin) checks the request, applies one to the example's pose in the
state it changes and commits the result as one edit (a drag: one gesture, one undo step).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from drawover.rig.clip import Clip
from drawover.rig.fk import global_transforms, local_transforms
from drawover.shot import shot_from_dict
from drawover.stylize.example_pose import edited_clip

from . import edits
from .cache import key_of
from .document import strip_pairs
from .errors import EditorError
from .pose_ops import HAND_OPS, PoseView, apply_pose_op, empty_pose, rounded

__all__ = ["Posing"]


class Posing:
    """The session's hand posing (see the module notes)."""

    def edited(self, doc: dict[str, Any] | None = None) -> Clip:
        """The clip with the pose edits of ``doc`` (default: the current state)."""
        doc = self.doc if doc is None else doc
        key = self._pose_key(doc)

        def make() -> Clip:
            d = strip_pairs(doc)
            # a pose left to automatic fitting (``"auto"``, fitted when stylizing) is shown unchanged
            d["examples"] = [{**e, "pose": {}} if e.get("pose") == "auto" else e for e in d["examples"]]
            return edited_clip(shot_from_dict(d, self.path), self.character, self.clip)

        return self.cache.get("clip", key, make)

    def _pose_key(self, doc: dict[str, Any] | None = None) -> str:
        doc = self.doc if doc is None else doc
        return key_of([[e["frame"], e["before"], e["after"], e.get("pose")] for e in doc["examples"]])

    def skeleton_view(self, frame: int) -> dict[str, Any]:
        """Joint positions in the image at ``frame`` (edited pose), and the selected example's sliders."""
        frame = self._frame_arg(frame)
        with self.lock:
            sk = self.character.skeleton
            clip = self.edited()
            G = global_transforms(sk, local_transforms(clip.frames([frame])))[0]
            joints = sk.joint_indices
            xy, depth = self.camera.project(G[joints, :3, 3])
            offsets: dict[str, Any] = {}
            try:
                e = self.doc["examples"][self.example_index(frame)]
                pose = e.get("pose", {})
                offsets = pose.get("joints", {}) if isinstance(pose, dict) else {}
            except EditorError:
                pass
            out = []
            for i, j in enumerate(joints.tolist()):
                name = sk.names[j]
                off = offsets.get(name, {})
                t0 = self.clip.translation[frame, j]
                s0 = self.clip.scale[frame, j]
                tr = np.asarray(off.get("translation", [0, 0, 0]), dtype=np.float64)
                sc = np.asarray(off.get("scale", [0, 0, 0]), dtype=np.float64)
                length = 1.0 + float(tr @ t0 / (t0 @ t0)) if t0 @ t0 > 1e-18 else 1.0
                out.append({
                    "name": name,
                    "parent": self._joint_parent(j),
                    "xy": rounded(xy[i], 2),
                    "depth": float(depth[i]),
                    "posed": name in offsets,
                    "length": round(length, 4),
                    "scale": round(float(1.0 + np.mean(sc / np.where(s0 != 0, s0, 1.0))), 4),
                })  # fmt: skip
            return {"frame": frame, "joints": out, "root": sk.names[self._root]}

    def pose_op(self, frame: int, body: dict[str, Any]) -> dict[str, Any] | None:
        """One pose edit of the example at ``frame``.

        ``body["op"]`` is one of

        - ``rotate``: ``joint``, ``angles`` ``{"view": a, "right": b, "up": c}`` radians about the camera's
          axes (the view axis points into the picture), totals since the gesture began;
        - ``ik``: ``joint`` (the end effector), ``target`` ``[x, y]`` pixels, ``chain`` (number of parents);
        - ``root``: ``delta`` ``[dx, dy]`` pixels, moves the character in the picture plane;
        - ``length``: ``joint``, ``value`` (bone length factor, 1 = unchanged);
        - ``scale``: ``joint``, ``value`` (scale factor, 1 = unchanged);
        - ``reset``: ``joint`` (or none: the whole pose);
        - ``fit``: fit the pose to the drawing (see :meth:`fit_pose`): ``joints`` (a list of names, or ``"all"``,
          the default) or ``joint`` and ``chain`` (that joint and ``chain`` joints above it), ``root`` (also move
          the whole character; default only when fitting all joints);
        - ``alternative``: ``index``, apply that depth alternative of the last fit at this frame (see
          :meth:`apply_alternative`).

        Returns
        -------
        dict or None
            For ``fit``: ``{"fit": what the fit reached}`` (see :meth:`fit_pose`); for ``alternative``:
            ``{"alternative": the one applied}``; else None.
        """
        self.example_index(frame)  # 404 when there is none
        op = body.get("op")
        gesture = body.get("gesture")
        sk = self.character.skeleton
        if op == "fit":
            return {"fit": self.fit_pose(frame, joints=body.get("joints"), joint=body.get("joint"),
                                         chain=body.get("chain"), root=body.get("root"))}  # fmt: skip
        if op == "alternative":
            return {"alternative": self.apply_alternative(frame, body.get("index"))}
        if op not in HAND_OPS:
            raise EditorError(400, f"unknown pose operation {op!r}; use rotate, ik, root, length, scale, reset, fit "
                                   "or alternative")  # fmt: skip
        j = None
        if op != "root" and (op != "reset" or body.get("joint") is not None):
            j = self.skin_joint(body.get("joint"))

        def change(doc: dict[str, Any]) -> dict[str, Any]:
            k = self.example_index(frame, doc)  # in this state (another request may have added an example)
            pose = doc["examples"][k].get("pose")
            if pose == "auto":
                if op == "reset" and j is None:  # from automatic fitting back to posing by hand
                    return edits.set_example(doc, k, pose=empty_pose())
                raise EditorError(
                    409, f"the pose at frame {frame} is 'auto'; press Reset pose or Fit pose to pose it by hand"
                )
            view = PoseView(sk, self.clip, self.edited(doc), self.camera, frame, self._root)
            return edits.set_example(doc, k, pose=apply_pose_op(view, pose, op, j, body,
                                                                refuse=lambda m: EditorError(422, m)))

        self.edit(change, gesture, anchors_of=None)
        return None
