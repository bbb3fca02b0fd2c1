"""The editor's session: one shot open, every request the server passes on, and the state it keeps.

The session wires modules that each hold one concept:

- the shot document and its undo/redo (:class:`~drawover.editor.document.History`): states are JSON-ready dicts
  (the form :func:`drawover.io.shot.shot_to_dict` writes, paths relative to the shot file), never changed once
  made; every edit is a pure function from one state to the next (:mod:`drawover.editor.edits`, and the hand
  pose edits of :mod:`drawover.editor.pose_ops`), checked with the functions the CLI uses
  (:func:`~drawover.io.shot.shot_from_dict`, :func:`~drawover.io.shot.validate_shot`) before it becomes current,
  so a refused edit changes nothing. (Anchors are checked where they are made: a mesh point comes from snapping
  to the visible lines and is checked against the mesh's triangle edges, indexed once; a drawing point is inside
  the image.) A *gesture* (a drag) sends many updates with the same ``gesture`` id: one undo step, each update
  applied to the state from before it, so updates carry totals, not increments;
- the preview, which is the export's own per-example solve (:mod:`drawover.editor.preview`,
  :func:`drawover.stylize.example.solve_example`);
- one cache with explicit keys for everything slow to recompute (:mod:`drawover.editor.cache`);
- the pose fit and its depth alternatives (:class:`~drawover.editor.fitting.PoseFitting`, a part of the session);
- drawings uploaded but not saved yet, in a temporary folder outside the shot folder (:attr:`Session.pending`).

What the session last read or wrote of the shot file and the drawings is in :attr:`Session.watch`
(:class:`~drawover.editor.watch.DiskWatch`): :meth:`Session.save` refuses to replace a shot file another program
changed since (unless forced), and :meth:`Session.reload` re-reads it as one undo step. While another editor has
the shot (:mod:`~drawover.editor.safety`), :attr:`Session.read_only` says so and every edit is refused with 423.
"""

from __future__ import annotations

import copy
import dataclasses
import io
import os
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from drawover.errors import DrawoverError
from drawover.geometry.mesh import edge_keys
from drawover.io.files import atomic_write_bytes
from drawover.io.load import load_character
from drawover.io.shot import (
    FORMAT,
    Shot,
    load_shot,
    open_shot,
    resolve_camera,
    save_shot,
    shot_clip,
    shot_from_dict,
    shot_to_dict,
    validate_shot,
)
from drawover.rig.clip import Clip
from drawover.rig.fk import global_transforms, local_transforms
from drawover.rig.skinning import pose_clip
from drawover.stylize.assemble import example_weights
from drawover.stylize.example import (
    ExampleContext,
    PosedFrame,
    example_drawing,
    posed_frame,
    shown_vertices,
    solve_example,
)
from drawover.stylize.example_pose import edited_clip, fit_drawing
from drawover.stylize.example_warp import mesh_points
from drawover.stylize.motion_edit import root_joint
from drawover.stylize.pipeline import StylizeResult, example_frames, stylize, stylized_vertices
from drawover.view.camera import Camera
from drawover.view.render import RenderStyle, render_buffers

from . import edits
from .cache import Cache, key_of
from .document import History, copy_doc
from .errors import EditorError
from .fitting import PoseFitting
from .pose_ops import HAND_OPS, PoseView, apply_pose_op, empty_pose, rounded
from .preview import CorrespondenceCache, FitCache
from .snap import InkMap, load_ink, snap_to_chains
from .watch import DiskWatch

__all__ = ["EditorError", "Session", "MAX_UPLOAD_BYTES"]

MAX_UPLOAD_BYTES = 50 * 1024 * 1024
"""Largest drawing upload accepted (50 MB)."""

DEFAULT_EASE = 6
"""Default ``before`` / ``after`` of a new example, frames (cut to the shot's ends)."""

MESH_SNAP_PX = 30.0
INK_SNAP_PX = 40.0


def _encode_png_fast(image: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def _strip_pairs(doc: dict[str, Any]) -> dict[str, Any]:
    out = dict(doc)
    out["examples"] = [{k: v for k, v in e.items() if k != "pairs"} for e in doc.get("examples", [])]
    return out


class Session(PoseFitting):
    """One shot open in the editor.

    Parameters
    ----------
    shot_path : str or pathlib.Path
        The shot file. It is read if it exists; otherwise ``character_path`` starts a new shot there.
    character_path : str or pathlib.Path, optional
        For a new shot: the character file (its first clip, all frames, automatic camera, 640x480).

    Raises
    ------
    DrawoverError
        For a shot or character that cannot be read.
    """

    def __init__(self, shot_path: str | Path, character_path: str | Path | None = None) -> None:
        self.path = Path(os.path.abspath(shot_path))
        self.folder = self.path.parent
        self.lock = threading.RLock()
        if self.path.exists():
            # drawings are not required yet: the editor is where they get made
            shot, self.character, self.clip = open_shot(self.path, check_drawings=False)
            self.is_new = False
        else:
            if character_path is None:
                raise EditorError(404, f"{self.path}: shot file not found; give a shot file or a character file")
            self.character = load_character(character_path)
            shot = self._new_shot(Path(os.path.abspath(character_path)))
            self.clip = shot_clip(shot, self.character)
            self.is_new = True
        self.history = History(shot_to_dict(shot), saved=not self.is_new)
        # dense pairs made by other programs are kept as they are: parsed once, shared by every state
        self._pairs: dict[int, tuple[list, tuple]] = {}
        for e, ex in zip(self.doc["examples"], shot.examples, strict=True):
            if "pairs" in e:
                self._pairs[id(e["pairs"])] = (e["pairs"], ex.pairs)
        self._pending_dir = tempfile.TemporaryDirectory(prefix="drawover-editor-")
        self.pending: dict[str, Path] = {}  # drawing path (relative, as in the doc) -> uploaded file
        self.camera: Camera = resolve_camera(shot, self.character, self.clip)
        self.context = ExampleContext.of(shot, self.character, self.camera)  # what every example's solve shares
        self.weld, self.topology, self.weights = self.context.weld, self.context.topology, self.context.weights
        self._root = root_joint(self.character.skeleton)
        self._shot_cache: tuple[int, Shot] | None = None
        self.cache = Cache()  # everything kept to avoid recomputing, by kind and explicit key
        self._found = CorrespondenceCache(self.cache)
        self._fits = FitCache(self.cache)
        self._edge_keys: np.ndarray | None = None
        self.fitting: dict[str, Any] | None = None  # the pose fit in progress: {"frame", "started", "joints"}
        self._fit_choices: dict = {}  # example frame -> its last fit, for its alternatives
        self.export = None  # set by the server (an ExportJob)
        self.read_only: str | None = None  # why every edit is refused (another editor has the shot), or None
        self.watch = DiskWatch(self.path)  # the shot file and drawings as the session last read or wrote them
        self.watch.mark_drawings(self.disk_drawings())
        self.on_close: list[Callable[[], None]] = []  # called by close() (the lock's release)

    # ------------------------------------------------------------------ basics

    def _new_shot(self, character_path: Path) -> Shot:
        names = self.character.clip_names
        if not names:
            raise EditorError(422, f"{character_path}: has no animation to edit; give a character with a clip")
        clip = self.character.clip(0, 24.0)
        rel = os.path.relpath(character_path, self.folder)
        data = {
            "format": FORMAT,
            "character": {"path": Path(rel).as_posix(), "clip": names[0]},
            "fps": 24,
            "frames": [0, int(clip.n_frames) - 1],
            "camera": "auto",
            "examples": [],
        }
        return shot_from_dict(data, self.path)

    @property
    def shot(self) -> Shot:
        """The current state as a :class:`~drawover.io.shot.Shot` (paths absolute)."""
        if self._shot_cache is None or self._shot_cache[0] != self.version:
            self._shot_cache = (self.version, self._shot_of(self.doc))
        return self._shot_cache[1]

    def _shot_of(self, doc: dict[str, Any]) -> Shot:
        """Parse ``doc``; its (unchanged) pairs are taken from the parse made when the shot was opened."""
        shot = shot_from_dict(_strip_pairs(doc), self.path)
        if not any("pairs" in e for e in doc["examples"]):
            return shot
        examples = []
        for e, ex in zip(doc["examples"], shot.examples, strict=True):
            if "pairs" in e:
                known = self._pairs.get(id(e["pairs"]))
                pairs = known[1] if known is not None and known[0] is e["pairs"] else None
                if pairs is None:
                    pairs = shot_from_dict({**_strip_pairs(doc), "examples": [e]}, self.path).examples[0].pairs
                ex = dataclasses.replace(ex, pairs=pairs)
            examples.append(ex)
        return dataclasses.replace(shot, examples=tuple(examples))

    @property
    def doc(self) -> dict[str, Any]:
        """The current state (:class:`~drawover.editor.document.History`); never change it in place."""
        return self.history.doc

    @property
    def version(self) -> int:
        """Counts the states made (edits, undo, redo, files changed on disk)."""
        return self.history.version

    @property
    def saved_doc(self) -> dict[str, Any] | None:
        """The state the shot file holds (None: a new shot, not written yet)."""
        return self.history.saved_doc

    @property
    def dirty(self) -> bool:
        """True when there are changes that are not in the shot file."""
        return self.history.dirty

    def _check(self, doc: dict[str, Any], anchors_of: int | None | str = "all") -> None:
        """Check ``doc`` against the character (raises :class:`~drawover.errors.BadShotError`).

        The pairs were checked when the shot was opened and never change. ``anchors_of``: check the anchors
        of every example (``"all"``), of one example index only, or of none (``None``: the edit did not
        touch anchors, which were checked when they were set); skipping them saves the mesh-edge look-up.
        """
        d = _strip_pairs(doc)
        if anchors_of != "all":
            d["examples"] = [
                e if k == anchors_of or e.get("pose") == "auto" or e.get("anchors") == "auto" else {**e, "anchors": []}
                for k, e in enumerate(d["examples"])
            ]
        validate_shot(shot_from_dict(d, self.path), self.character, self.clip, check_drawings=False)

    def example_index(self, frame: int, doc: dict[str, Any] | None = None) -> int:
        """Index of the example at ``frame``; :class:`EditorError` 404 when there is none."""
        for k, e in enumerate((doc or self.doc)["examples"]):
            if e["frame"] == frame:
                return k
        raise EditorError(404, f"there is no drawing at frame {frame}; add one there first (Add drawing)")

    def edit(self, change: Callable[[dict[str, Any]], dict[str, Any]], gesture: str | None = None,
             anchors_of: int | None | str = "all") -> None:  # fmt: skip
        """Make ``change(state)`` the current state once it is checked (a refused one changes nothing).

        Parameters
        ----------
        change : callable
            A pure function from the state to a new one (:mod:`drawover.editor.edits`); may raise
            :class:`EditorError`.
        gesture : str, optional
            Updates of one drag share an id: the first is the undo step, later ones start again from the state
            before the drag (:meth:`~drawover.editor.document.History.gesture_base`).
        anchors_of : "all", int or None
            Whose anchors the change touches (see :meth:`_check`).
        """
        with self.lock:
            self._refuse_if_read_only()
            doc = change(self.history.gesture_base(gesture))
            self._check(doc, anchors_of)  # raises BadShotError: nothing changes
            self.history.commit(doc, gesture)

    def undo(self) -> bool:
        """Go back one edit. Returns False when there is nothing to undo."""
        with self.lock:
            return self.history.undo()

    def redo(self) -> bool:
        """Redo the last undone edit. Returns False when there is nothing to redo."""
        with self.lock:
            return self.history.redo()

    def state(self) -> dict[str, Any]:
        """What the client shows: the shot (pairs summarised), clip, camera, joints, flags."""
        with self.lock:
            sk = self.character.skeleton
            doc = _strip_pairs(self.doc)
            doc["examples"] = [copy_doc(e) for e in doc["examples"]]
            examples = []
            for e, full in zip(doc["examples"], self.doc["examples"], strict=True):
                n_pairs = len(full.get("pairs", []))
                rel = e["drawing"]
                e["pairs_count"] = n_pairs
                e["has_drawing"] = rel in self.pending or self._resolve(rel).is_file()
                e["pending_drawing"] = rel in self.pending
                examples.append(e)
            doc["examples"] = examples
            return {
                "shot": doc,
                "name": self.path.name,
                "folder": str(self.folder),
                "version": self.version,
                "dirty": self.dirty,
                "can_undo": self.history.can_undo,
                "can_redo": self.history.can_redo,
                "clip": {"name": self.clip.name, "n_frames": int(self.clip.n_frames), "fps": float(self.clip.fps)},
                "image": {"width": self.camera.width, "height": self.camera.height},
                "joints": [{"name": sk.names[j], "parent": self._joint_parent(j)} for j in sk.joint_indices.tolist()],
                "root_joint": sk.names[self._root],
                "export": self.export.status() if self.export is not None else None,
                "fit": self.fit_status(),
            }

    def _joint_parent(self, j: int) -> str | None:
        sk = self.character.skeleton
        p = int(sk.parents[j])
        while p >= 0 and not sk.is_joint[p]:
            p = int(sk.parents[p])
        return sk.names[p] if p >= 0 else None

    def _resolve(self, rel: str) -> Path:
        return Path(os.path.abspath(self.folder / rel))

    def _frame_arg(self, frame: int) -> int:
        if not isinstance(frame, int) or not 0 <= frame < self.clip.n_frames:
            raise EditorError(422, f"frame {frame!r} is outside the clip's frames 0..{self.clip.n_frames - 1}")
        return frame

    # ------------------------------------------------------------------ examples

    def add_example(self, frame: int, before: int | None = None, after: int | None = None) -> None:
        """Add an example (a drawing to come) at ``frame``."""
        a, b = self.doc["frames"]
        if not isinstance(frame, int) or not a <= frame <= b:
            raise EditorError(422, f"frame {frame!r} is outside the shot's frames {a}..{b}; move the playhead there")
        if any(e["frame"] == frame for e in self.doc["examples"]):
            raise EditorError(409, f"frame {frame} already has a drawing; select it instead")
        ex = {
            "frame": frame,
            "drawing": f"drawings/f{frame:04d}.png",
            "before": int(min(DEFAULT_EASE, frame - a)) if before is None else before,
            "after": int(min(DEFAULT_EASE, b - frame)) if after is None else after,
            "pose": {"joints": {}, "root_offset": [0, 0, 0]},
            "anchors": [],
        }

        self.edit(lambda doc: edits.add_example(doc, ex), anchors_of=None)

    def remove_example(self, frame: int) -> None:
        """Remove the example at ``frame`` (its drawing file stays on disk)."""
        k = self.example_index(frame)
        self.edit(lambda doc: edits.remove_example(doc, k), anchors_of=None)

    def set_range(self, frame: int, before: Any = None, after: Any = None, gesture: str | None = None) -> None:
        """Set the ease-in / ease-out lengths (frames) of the example at ``frame``."""
        k = self.example_index(frame)
        for name, v in (("before", before), ("after", after)):
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 0):
                raise EditorError(422, f"{name} = {v!r}: give a whole number of frames, 0 or more")

        given = {n: v for n, v in (("before", before), ("after", after)) if v is not None}
        self.edit(lambda doc: edits.set_example(doc, k, **given), gesture, anchors_of=None)

    def set_auto_anchors(self, frame: int, on: Any) -> None:
        """Let drawover find the example's correspondences (``anchors: "auto"``), or go back to none.

        Placed anchors always win over the automatic match (they guide it), so turning it on is refused while
        the example has anchors; adding one turns it off.
        """
        k = self.example_index(frame)
        if not isinstance(on, bool):
            raise EditorError(422, f"auto_anchors = {on!r}: give true or false")
        placed = self.doc["examples"][k].get("anchors", [])
        if on and isinstance(placed, list) and placed:
            raise EditorError(409, f"frame {frame} has {len(placed)} anchor(s), which guide the match already; "
                                   "delete them to let drawover find the correspondences on its own")  # fmt: skip

        self.edit(lambda doc: edits.set_anchors(doc, k, "auto" if on else []), anchors_of=None)

    # ------------------------------------------------------------------ drawings

    def set_drawing(self, frame: int, data: bytes, name: str | None = None) -> str:
        """Attach an uploaded drawing to the example at ``frame``; it is written beside the shot on save.

        Parameters
        ----------
        frame : int
        data : bytes
            A PNG or JPEG file of exactly the camera's image size.
        name : str, optional
            File name to use under ``drawings/`` (default ``fNNNN.png`` / ``.jpg``); must stay inside the
            shot folder.

        Returns
        -------
        str
            The drawing's path relative to the shot file.
        """
        k = self.example_index(frame)
        if len(data) > MAX_UPLOAD_BYTES:
            raise EditorError(413, f"the drawing is {len(data) / 2**20:.0f} MB; drawings up to 50 MB are accepted")
        try:
            with Image.open(io.BytesIO(data)) as im:
                fmt = im.format
                im.load()
                size = im.size
        except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError):
            raise EditorError(
                415, "that file is not a PNG or JPEG image; save the drawing as PNG and try again"
            ) from None
        if fmt not in ("PNG", "JPEG"):
            raise EditorError(415, f"the drawing is a {fmt} image; save it as PNG (or JPEG) and try again")
        w, h = self.camera.width, self.camera.height
        if size != (w, h):
            raise EditorError(
                422,
                f"the drawing is {size[0]}x{size[1]} pixels but the frames are {w}x{h}; draw over the downloaded "
                "frame and keep its canvas size",
            )
        ext = ".png" if fmt == "PNG" else ".jpg"
        rel = self._drawing_name(frame, name, ext)
        tmp = Path(self._pending_dir.name) / f"{len(self.pending)}_{time.monotonic_ns()}{ext}"
        tmp.write_bytes(data)

        with self.lock:
            self.pending[rel] = tmp
            self.edit(lambda doc: edits.set_example(doc, k, drawing=rel), anchors_of=None)
        return rel

    def _drawing_name(self, frame: int, name: str | None, ext: str) -> str:
        if name:
            if "/" in name or "\\" in name or name in (".", "..") or name.startswith(".") or ":" in name:
                raise EditorError(
                    400, f"drawing name {name!r} leaves the shot folder's drawings/; give a plain file name"
                )
            stem, sfx = os.path.splitext(name)
            if sfx.lower() not in (".png", ".jpg", ".jpeg"):
                raise EditorError(400, f"drawing name {name!r} must end in .png or .jpg")
            rel = f"drawings/{stem}{ext}"
        else:
            rel = f"drawings/f{frame:04d}{ext}"
        target = self._resolve(rel)
        if os.path.commonpath([target, self.folder]) != str(self.folder):
            raise EditorError(400, f"drawing name {name!r} leaves the shot folder; give a plain file name")
        # never overwrite a file on disk (the saved shot or the undo history may point at it): number a new one
        stem = rel[: -len(ext)]
        n = 1
        while rel in self.pending or self._resolve(rel).exists():
            n += 1
            rel = f"{stem}-{n}{ext}"
        return rel

    def drawing_file(self, frame: int) -> Path:
        """The drawing of the example at ``frame`` (uploaded or on disk); 404 when there is none yet."""
        with self.lock:
            k = self.example_index(frame)
            rel = self.doc["examples"][k]["drawing"]
            p = self.pending.get(rel) or self._resolve(rel)
            if not p.is_file():
                raise EditorError(404, f"frame {frame} has no drawing yet; upload one (Load drawing)")
            return p

    def drawing_file_exists(self, frame: int) -> bool:
        """True when the example at ``frame`` has a drawing (uploaded or on disk)."""
        try:
            self.drawing_file(frame)
        except EditorError:
            return False
        return True

    def _ink(self, frame: int) -> InkMap:
        return self._drawing(frame)[0]

    def _drawing(self, frame: int) -> tuple[InkMap, Any]:
        p = self.drawing_file(frame)
        st = p.stat()
        size = (self.camera.width, self.camera.height)
        return self.cache.get("ink", (str(p), st.st_mtime_ns, st.st_size), lambda: load_ink(p, size))

    # ------------------------------------------------------------------ posing

    def edited(self, doc: dict[str, Any] | None = None) -> Clip:
        """The clip with the pose edits of ``doc`` (default: the current state)."""
        doc = self.doc if doc is None else doc
        key = key_of([[e["frame"], e["before"], e["after"], e.get("pose")] for e in doc["examples"]])

        def make() -> Clip:
            d = _strip_pairs(doc)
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
        k = self.example_index(frame)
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
            name = body.get("joint")
            try:
                j = sk.index(name) if isinstance(name, str) else -1
            except KeyError:
                j = -1
            if j < 0 or not sk.is_joint[j]:
                raise EditorError(422, f"joint {name!r} does not exist in {self.character.source_label}")

        def change(doc: dict[str, Any]) -> dict[str, Any]:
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

    # ------------------------------------------------------------------ anchors

    def _example_frame(self, frame: int) -> PosedFrame:
        """The posed mesh at ``frame`` as the user sees it, rendered (cached while the pose stays the same)."""
        return self._posed_at(frame, self.edited(), self._pose_key())

    def _posed_at(self, frame: int, clip: Clip, pose_key: str) -> PosedFrame:
        """The mesh at ``frame`` of ``clip`` (whose poses ``pose_key`` names) rendered as the pipeline renders it."""

        def make() -> PosedFrame:
            G, bind = example_frames(self.character, clip, [frame])
            return posed_frame(self.context, shown_vertices(self.character, G[0], bind[0]))

        return self.cache.get("posed", (frame, pose_key), make)

    def _check_xy(self, xy: Any, what: str) -> np.ndarray:
        p = np.asarray(xy if xy is not None else [], dtype=np.float64)
        W, H = self.camera.width, self.camera.height
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise EditorError(422, f"{what} must be [x, y] in pixels")
        if not (0 <= p[0] <= W and 0 <= p[1] <= H):
            raise EditorError(
                422, f"{what} ({p[0]:g}, {p[1]:g}) is outside the {W}x{H} image; click inside the picture"
            )
        return p

    def snap_mesh(self, frame: int, xy: Any) -> dict[str, Any]:
        """Snap a click to the nearest visible line point of the rendering at ``frame``."""
        with self.lock:
            self.example_index(frame)
            p = self._check_xy(xy, "the click")
            s = snap_to_chains(self._example_frame(frame).chains, p, MESH_SNAP_PX)
            if s is None:
                raise EditorError(422, "no visible line of the character near that click; click on one of its lines")
            self._check_mesh_point(s.anchor)
            return {"mesh": s.anchor, "at": [round(s.at[0], 2), round(s.at[1], 2)], "distance": round(s.distance, 2)}

    def _check_mesh_point(self, m: dict[str, Any]) -> None:
        """What :func:`~drawover.io.shot.validate_shot` checks of a mesh point, with the edges indexed once."""
        n = self.character.mesh.n_vertices
        if self._edge_keys is None:
            self._edge_keys = edge_keys(self.character.mesh.faces, n)
        ids = [m["vertex"]] if "vertex" in m else list(m["edge"])
        ok = all(0 <= int(v) < n for v in ids)
        if ok and "edge" in m:
            key = min(ids) * n + max(ids)
            i = int(np.searchsorted(self._edge_keys, key))
            ok = i < len(self._edge_keys) and self._edge_keys[i] == key and ids[0] != ids[1]
        if not ok:
            raise EditorError(422, f"that line point ({m}) is not a point of the mesh; click on another line")

    def snap_ink(self, frame: int, xy: Any) -> dict[str, Any]:
        """Snap a click to the nearest ink of the drawing at ``frame`` (or keep it if there is none near)."""
        with self.lock:
            self.example_index(frame)
            p = self._check_xy(xy, "the click")
            q = self._ink(frame).snap(p, INK_SNAP_PX)
            if q is None:
                return {"xy": [round(float(p[0]), 2), round(float(p[1]), 2)], "on_ink": False}
            return {"xy": [q[0], q[1]], "on_ink": True}

    def add_anchor(self, frame: int, mesh_xy: Any, xy: Any) -> int:
        """Add an anchor: ``mesh_xy`` snaps to a line of the rendering, ``xy`` to the drawing's ink."""
        with self.lock:
            k = self.example_index(frame)
            self._check_xy(mesh_xy, "the point on the rendering")
            self._check_xy(xy, "the point on the drawing")
            m = self.snap_mesh(frame, mesh_xy)
            d = self.snap_ink(frame, xy)
            entry = {**m["mesh"], "xy": d["xy"]}
            anchors = self.doc["examples"][k].get("anchors", [])
            if anchors == "auto":
                anchors = []
            if any(_same_point(a, entry) for a in anchors):
                raise EditorError(409, "that line point already has an anchor; drag the existing one instead")

            # the entry comes from snap_mesh/snap_ink: checked there
            self.edit(lambda doc: edits.add_anchor(doc, k, entry), anchors_of=None)
            return len(self.doc["examples"][k]["anchors"]) - 1

    def _anchor_index(self, frame: int, index: Any) -> tuple[int, int]:
        k = self.example_index(frame)
        anchors = self.doc["examples"][k].get("anchors", [])
        if anchors == "auto" or not isinstance(index, int) or not 0 <= index < len(anchors):
            raise EditorError(404, f"frame {frame} has no anchor {index!r}")
        return k, index

    def move_anchor(self, frame: int, index: int, mesh_xy: Any = None, xy: Any = None,
                    gesture: str | None = None) -> bool:  # fmt: skip
        """Drag an anchor's rendering end (re-snaps to the lines) or drawing end (re-snaps to the ink).

        Returns False, changing nothing, when the ends snap back to where the anchor already is.
        """
        with self.lock:
            k, i = self._anchor_index(frame, index)
            new: dict[str, Any] = {}
            if mesh_xy is not None:
                self._check_xy(mesh_xy, "the dragged end")  # a refusal that names the drag, not a click
                new.update(self.snap_mesh(frame, mesh_xy)["mesh"])
            if xy is not None:
                self._check_xy(xy, "the dragged end")
                new["xy"] = self.snap_ink(frame, xy)["xy"]
            if not new:
                raise EditorError(400, "give mesh_xy (rendering end) or xy (drawing end) to move the anchor to")
            now = self.doc["examples"][k]["anchors"][i]
            if all(now.get(f) == v for f, v in new.items()):
                return False  # snapped back to the same place: no edit, no undo step

            self.edit(lambda doc: edits.move_anchor(doc, k, i, new), gesture, anchors_of=None)  # ditto
            return True

    def delete_anchor(self, frame: int, index: int) -> None:
        """Remove one anchor."""
        with self.lock:
            k, i = self._anchor_index(frame, index)
            self.edit(lambda doc: edits.delete_anchor(doc, k, i), anchors_of=None)

    def anchors_view(self, frame: int, curves: bool = True) -> dict[str, Any]:
        """Each anchor's two ends in the image (the mesh point as posed now, and the drawing point).

        With ``curves`` also the matched curves the correspondence stage traces between consecutive anchors.
        """
        with self.lock:
            k = self.example_index(frame)
            shot = self.shot
            ex = shot.examples[k]
            anchors = list(ex.anchors) if ex.anchors != "auto" else []
            at = self.camera.project(mesh_points(anchors, self._example_frame(frame).vertices))[0] if anchors else []
            out = []
            for a, p in zip(anchors, at, strict=True):
                mesh = {"vertex": a.vertex} if a.vertex is not None else {"edge": list(a.edge), "t": a.t}
                out.append({"mesh_at": rounded(p, 2), "xy": list(a.xy), "mesh": mesh})
        # not under the lock: tracing takes a while and clicks (snaps) and frames must not wait behind it
        found, notes = self._curves(frame, anchors) if curves and len(anchors) >= 2 else ([], [])
        return {"frame": frame, "anchors": out, "pairs_count": len(ex.pairs), "curves": found, "notes": notes,
                "with_curves": curves}  # fmt: skip

    def _drawing_id(self, rel: str) -> str:
        """Identity of a drawing file's content (path and modification), for cache keys."""
        p = self.pending.get(rel) or self._resolve(rel)
        try:
            st = p.stat()
        except OSError:
            return f"{p}:missing"
        return f"{p}:{st.st_mtime_ns}:{st.st_size}"

    def _describe(self, doc: dict[str, Any]) -> Callable[[int], tuple]:
        """What example ``k``'s stage 2 depends on in ``doc`` (:class:`.preview.CorrespondenceCache`)."""

        def describe(k: int) -> tuple:
            e = doc["examples"][k]
            anchors = e.get("anchors")
            key = key_of([anchors, e.get("pose") == "auto", id(e.get("pairs"))])
            return e["frame"], key, self._drawing_id(e["drawing"]), copy.deepcopy(anchors)

        return describe

    def _solve_shot(self) -> Shot:
        """The current shot with drawings uploaded but not saved yet read from where they wait (under the lock)."""
        shot = self.shot
        examples = tuple(dataclasses.replace(ex, drawing=self.pending.get(e["drawing"], ex.drawing))
                         for ex, e in zip(shot.examples, self.doc["examples"], strict=True))  # fmt: skip
        return dataclasses.replace(shot, examples=examples)

    def _context(self, shot: Shot) -> ExampleContext:
        if shot.layers == self.context.layers:
            return self.context
        return dataclasses.replace(self.context, layers=shot.layers)

    def _example_drawing(self, shot: Shot, k: int) -> tuple:
        """:func:`~drawover.stylize.example.example_drawing` of ``shot`` (from :meth:`_solve_shot`), cached."""
        e = self.doc["examples"][k]
        anchors = e.get("anchors")
        key = ("example", k, self._drawing_id(e["drawing"]), isinstance(anchors, list) and len(anchors) > 0)
        size = (self.camera.width, self.camera.height)
        return self.cache.get("drawing", key, lambda: example_drawing(shot, k, size))

    def correspondences(self, frame: int, quick: bool = False):
        """Stage 2 at the example frame, on the pose as shown (cached), as the pipeline finds it.

        Parameters
        ----------
        frame : int
        quick : bool
            When the full result for the current anchors is not ready, return at once the earlier result
            with the curves next to changed anchors left out (:func:`~drawover.editor.preview.carry_over`).

        Raises
        ------
        BadShotError
            When the correspondence stage refuses the anchors (no ink near one, two at one place, ...).
        """
        with self.lock:
            k = self.example_index(frame)
            shot = self._solve_shot()
            ef = self._example_frame(frame)
            drawing = self._example_drawing(shot, k)[0]
            hook = self._found.hook(self._describe(self.doc), quick, self.lock)
        # tracing takes a while: other requests (scrubbing, posing) go on meanwhile; the inputs are snapshots
        return hook(self._context(shot), shot, k, ef, drawing)

    def _curves(self, frame: int, anchors: list) -> tuple[list[dict[str, Any]], list[str]]:
        """Matched curves between consecutive anchors, and what the correspondence stage said about them."""
        if self.shot.examples[self.example_index(frame)].pairs:
            return [], ["this drawing brings its own dense pairs, so the lines between anchors are not traced"]
        try:
            found = self.correspondences(frame)
        except DrawoverError as err:
            return [], [" ".join(str(err).split())]
        curves = [{"mesh": np.round(c.mesh_curve, 1).tolist(), "ink": np.round(c.drawing_curve, 1).tolist(),
                   "used": bool(c.used), "anchors": list(c.anchors)} for c in found.curves]  # fmt: skip
        return curves, [w.message for w in found.warnings]

    # ------------------------------------------------------------------ rendering

    def render_png(self, frame: int, mode: str = "edited", style: str = "toon", scale: float = 1.0,
                   opaque: bool = False) -> bytes:  # fmt: skip
        """A frame as PNG bytes.

        Parameters
        ----------
        frame : int
            Clip frame.
        mode : {"original", "edited", "stylized"}
            The source clip, the clip with the pose edits (R(t), what one draws over), or the stylized result.
        style : {"toon", "lines"}
        scale : float
            Image size relative to the camera's (0.25..1); the editor renders drags at half size.
        opaque : bool
            Toon frames over white (for drawing over) instead of transparent.
        """
        frame = self._frame_arg(frame)
        if mode not in ("original", "edited", "stylized"):
            raise EditorError(400, f"mode {mode!r}: use original, edited or stylized")
        if style not in ("toon", "lines"):
            raise EditorError(400, f"style {style!r}: use toon or lines")
        if not 0.2 <= scale <= 1.0:
            raise EditorError(400, f"scale {scale!r}: use a value between 0.2 and 1")
        with self.lock:
            if mode == "original":
                dep = ""
            elif mode == "edited":
                dep = self._pose_key()
            else:
                dep = self._stylize_key()
            key = (mode, dep, frame, style, round(scale, 3), opaque)
            if ("frame", key) in self.cache:
                return self.cache.get("frame", key)
            if mode != "stylized":
                V = self._vertices(frame, mode)
        if mode == "stylized":  # the first stylized frame solves the whole shot: not under the lock
            V = stylized_vertices(self.character, self.stylized(), np.array([frame]))[0]
        png = _encode_png_fast(self._draw(V, style, scale, opaque))
        with self.lock:
            return self.cache.keep("frame", key, png)

    def _vertices(self, frame: int, mode: str) -> np.ndarray:
        if mode == "original":
            return pose_clip(self.character, self.clip, [frame])[0]
        return pose_clip(self.character, self.edited(), [frame])[0]

    def _draw(self, V: np.ndarray, style: str, scale: float, opaque: bool, quick_lines: bool = False) -> np.ndarray:
        mesh = self.character.mesh
        cam = self.camera
        if scale != 1.0:
            cam = cam.with_size(max(16, round(cam.width * scale)), max(16, round(cam.height * scale)))
        extra: dict[str, Any] = {}
        if (quick_lines or scale < 1.0) and "line_method" in RenderStyle.__dataclass_fields__:
            extra["line_method"] = "face-pair"  # drags, playback and the live preview: the renderer's quicker lines
        st = RenderStyle(lines_only=style == "lines", background=(1.0, 1.0, 1.0, 1.0) if opaque else None, **extra)
        return render_buffers(cam, V, mesh.faces, mesh.colors, st, weld=self.weld, topology=self.topology).image

    def _stylize_key(self) -> str:
        doc = _strip_pairs(self.doc)
        doc["examples"] = [{**e, "drawing": self._drawing_id(e["drawing"]), "pairs": id(full.get("pairs"))}
                           for e, full in zip(doc["examples"], self.doc["examples"], strict=True)]  # fmt: skip
        return key_of(doc)

    def _export_key(self) -> str:
        """What the export's pose-edited clip depends on: every pose, and what the ``"auto"`` ones are fitted to."""
        return key_of([[e["frame"], e["before"], e["after"], e.get("pose")]
                     + ([e.get("anchors"), self._drawing_id(e["drawing"])] if e.get("pose") == "auto" else [])
                     for e in self.doc["examples"]])  # fmt: skip

    def _export_clip(self, shot: Shot) -> tuple[Clip, str]:
        """The pose-edited clip as the export makes it (``pose: "auto"`` fitted, cached) and its key (under the lock).

        Raises
        ------
        SolverError
            A ``pose: "auto"`` fit that does not converge or explains only part of the drawing.
        """
        if not any(e.get("pose") == "auto" for e in self.doc["examples"]):
            return self.edited(), self._pose_key()
        key = self._export_key()
        fitter = self._fits.hook(lambda k: (key, k), shot, self.character, self.camera,
                                 lambda k: fit_drawing(shot, k, self.camera))  # fmt: skip
        return self.cache.get("clip", ("export", key), lambda: edited_clip(shot, self.character, self.clip,
                                                                       fitter=fitter)), key  # fmt: skip

    def stylized(self, progress: Callable[[str], None] | None = None) -> StylizeResult:
        """The whole shot stylized by :func:`~drawover.stylize.pipeline.stylize` (cached per state).

        Drawings uploaded but not saved yet are used from where they wait; the editor's correspondences and pose
        fits are reused. The solve runs outside the session's lock, on a snapshot of the shot. ``progress`` gets
        the pipeline's stage labels; what it raises (a cancelled job) stops the solve.
        """
        with self.lock:
            key = self._stylize_key()
            if ("stylized", key) in self.cache:
                return self.cache.get("stylized", key)
            shot = self._solve_shot()
            export_key = self._export_key()
            fitter = self._fits.hook(lambda k: (export_key, k), shot, self.character, self.camera,
                                     lambda k: fit_drawing(shot, k, self.camera))  # fmt: skip
            hook = self._found.hook(self._describe(self.doc), False, self.lock)
        result = stylize(shot, self.character, self.clip, self.camera, context=self._context(shot), correspond=hook,
                         fitter=fitter, progress=progress)  # fmt: skip
        with self.lock:
            return self.cache.keep("stylized", key, result)

    def keep_stylized(self) -> Callable[[StylizeResult], None]:
        """A callback that keeps a result solved elsewhere for the shot as it is now (the export's solve of the
        saved shot) as its stylized result: the first stylized frame after an export is drawn at once."""
        with self.lock:
            key = self._stylize_key()

        def keep(result: StylizeResult) -> None:
            with self.lock:
                if self._stylize_key() == key:  # else the shot changed meanwhile: the result is not of this state
                    self.cache.keep("stylized", key, result)

        return keep

    def _overlapped(self, k: int) -> bool:
        """Whether another example's range reaches example ``k``'s frame (then the pipeline solves them together)."""
        ex = self.doc["examples"]
        alpha = example_weights(self.clip.n_frames, [(e["frame"], e["before"], e["after"]) for e in ex])
        others = alpha[ex[k]["frame"]].copy()
        others[k] = 0.0
        return bool(np.any(others > 0))

    def preview_vertices(self, frame: int, quick: bool = False) -> np.ndarray:
        """The stylized mesh at the example frame ``frame``: what the export shows there. ``-> (V, 3)`` world.

        The example is solved by :func:`~drawover.stylize.example.solve_example`, as the pipeline solves it; where
        another example's range reaches this frame, the whole shot is stylized (:meth:`stylized`). ``quick``: right
        after an anchor changed, the earlier curves that did not change are used (see :meth:`correspondences`)
        and the other examples are not solved against this one.
        """
        with self.lock:
            k = self.example_index(frame)
            if self._overlapped(k) and not quick:
                whole = True
            else:
                whole = False
                shot = self._solve_shot()
                clip, key = self._export_clip(shot)
                G, bind = example_frames(self.character, clip, [frame])
                posed = self._posed_at(frame, clip, key)
                drawing = self._example_drawing(shot, k)
                hook = self._found.hook(self._describe(self.doc), quick, self.lock)
        if whole:  # the first stylized frame solves the whole shot: not under the lock
            return stylized_vertices(self.character, self.stylized(), np.array([frame]))[0]
        sol = solve_example(self._context(shot), shot, k, G[0], bind[0], drawing, frame=posed, correspond=hook)
        return shown_vertices(self.character, G[0], bind[0] + sol.offsets)

    def preview_png(self, frame: int, scale: float = 1.0, quick: bool = False) -> bytes:
        """The stylized frame at the example frame ``frame`` (:meth:`preview_vertices`; transparent PNG).

        ``quick`` also draws the quicker face-pair lines; the full preview is drawn as the export renders it.
        """
        with self.lock:
            self.example_index(frame)
            key = (frame, self._stylize_key(), scale)
            if ("preview", key) in self.cache:  # the full preview (a quick one is not kept: the full one replaces it)
                return self.cache.get("preview", key)
        png = _encode_png_fast(self._draw(self.preview_vertices(frame, quick), "toon", scale, False, quick_lines=quick))
        if quick:
            return png
        with self.lock:
            return self.cache.keep("preview", key, png)

    # ------------------------------------------------------------------ saving, re-reading, closing

    def _refuse_if_read_only(self) -> None:
        if self.read_only is not None:
            raise EditorError(423, self.read_only)

    def disk_drawings(self) -> list[Path]:
        """The drawing files on disk that the current state uses (uploads waiting for Save left out)."""
        with self.lock:
            return [self._resolve(e["drawing"]) for e in self.doc["examples"] if e["drawing"] not in self.pending]

    def save(self, force: bool = False) -> dict[str, Any]:
        """Write uploaded drawings beside the shot, then the shot file (each atomically).

        Parameters
        ----------
        force : bool
            Write even when the shot file changed on disk since the editor read or wrote it (replacing
            that change); without it such a save is refused with :class:`EditorError` 409.

        Returns
        -------
        dict
            ``{"path": ..., "missing_drawings": [frames]}``.
        """
        with self.lock:
            self._refuse_if_read_only()
            if not force and self.watch.shot_changed():
                raise EditorError(409, f"{self.path.name} changed on disk since the editor read it (another program "
                                       "saved it); reload to take that version, or save anyway to replace it")
            self._check(self.doc)
            shot = self.shot
            for e in self.doc["examples"]:
                src = self.pending.get(e["drawing"])
                if src is not None:
                    target = self._resolve(e["drawing"])
                    if os.path.commonpath([target, self.folder]) != str(self.folder):
                        raise EditorError(400, f"drawing {e['drawing']!r} would leave the shot folder")
                    atomic_write_bytes(target, src.read_bytes())
            save_shot(shot, self.path)
            for e in self.doc["examples"]:
                self.pending.pop(e["drawing"], None)
            self.history.mark_saved()
            self.is_new = False
            self.watch.mark_shot()
            self.watch.mark_drawings(self.disk_drawings())
            missing = [e["frame"] for e in self.doc["examples"] if not self._resolve(e["drawing"]).is_file()]
            return {"path": str(self.path), "missing_drawings": missing}

    def replace_doc(self, data: dict[str, Any], pending: dict[str, Path] | None = None, saved: bool = False) -> None:
        """Make ``data`` (a shot as its file holds it) the current state, as one undo step.

        Used to re-read the shot file and to recover unsaved changes. Undo brings back the state before.

        Parameters
        ----------
        data : dict
            A ``drawover.shot/1`` document, paths relative to the shot file.
        pending : dict, optional
            Drawings it uses that are not beside the shot yet: relative path -> a file to copy on Save.
        saved : bool
            ``data`` is what the shot file holds now (it was just re-read).

        Raises
        ------
        BadShotError
            When ``data`` is not a valid shot for this character.
        EditorError
            409 when it uses another character, clip, frame rate or camera (the editor must be restarted).
        """
        shot = shot_from_dict(data, self.path)
        doc = shot_to_dict(shot)
        for key in ("character", "fps", "camera"):
            if doc[key] != self.doc[key]:
                raise EditorError(409, f"{self.path.name} now has another {key} than the one open in the editor; "
                                       "stop the editor (Ctrl+C) and start it again to open it")  # fmt: skip
        with self.lock:
            if not saved:  # a read-only editor re-reads the file the other editor saves
                self._refuse_if_read_only()
            self._check(doc)
            for e, ex in zip(doc["examples"], shot.examples, strict=True):
                if "pairs" in e:  # parsed once here, shared by every later state
                    self._pairs[id(e["pairs"])] = (e["pairs"], ex.pairs)
            for rel, src in (pending or {}).items():
                tmp = Path(self._pending_dir.name) / f"{len(self.pending)}_{time.monotonic_ns()}{src.suffix}"
                tmp.write_bytes(src.read_bytes())
                self.pending[rel] = tmp
            self.history.commit(doc)
            if saved:
                self.history.mark_saved()
                self.is_new = False
                self.watch.mark_shot()
            self.watch.mark_drawings(self.disk_drawings())

    def reload(self) -> None:
        """Re-read the shot file (one undo step: Undo brings back what the editor had)."""
        self.replace_doc(shot_to_dict(load_shot(self.path)), saved=True)

    def close(self) -> None:
        """Remove the temporary folder of unsaved uploads and run the :attr:`on_close` callbacks."""
        for f in self.on_close:
            f()
        self.on_close.clear()
        self._pending_dir.cleanup()


def _same_point(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if "vertex" in a and "vertex" in b:
        return a["vertex"] == b["vertex"]
    if "edge" in a and "edge" in b:
        ea, eb = a["edge"], b["edge"]
        if ea == eb:
            return abs(a["t"] - b["t"]) < 1e-9
        if ea == eb[::-1]:
            return abs(a["t"] - (1 - b["t"])) < 1e-9
    return False
