"""The editor's session: one shot open, every request the server passes on, and the state it keeps.

The session wires modules that each hold one concept:

- the shot document and its undo/redo (:class:`~drawover.editor.document.History`): states are JSON-ready dicts
  (the form :func:`drawover.shot.shot_to_dict` writes, paths relative to the shot file), never changed once
  made; every edit is a pure function from one state to the next (:mod:`drawover.editor.edits`, and the hand
  pose edits of :mod:`drawover.editor.pose_ops`), checked with the functions the CLI uses
  (:func:`~drawover.shot.shot_from_dict`, :func:`~drawover.shot.validate_shot`) before it becomes current,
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

import dataclasses
import errno
import io
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from drawover.io.files import atomic_write_bytes
from drawover.io.load import load_character
from drawover.rig.clip import Clip
from drawover.rig.fk import global_transforms, local_transforms
from drawover.shot import (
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
from drawover.shot.model import MAX_IMAGE_SIDE
from drawover.stylize.example import (
    ExampleContext,
)
from drawover.stylize.example_pose import edited_clip
from drawover.stylize.motion_edit import root_joint
from drawover.view.camera import Camera

from . import edits
from .anchoring import Anchoring
from .cache import Cache, key_of
from .document import History, copy_doc, strip_pairs
from .errors import EditorError
from .fitting import PoseFitting
from .pose_ops import HAND_OPS, PoseView, apply_pose_op, empty_pose, rounded
from .preview import CorrespondenceCache, FitCache, Previewing
from .snap import InkMap, load_ink
from .uploads import PendingFolder
from .values import brief
from .watch import DiskWatch

__all__ = ["EditorError", "Session", "MAX_UPLOAD_BYTES"]

MAX_UPLOAD_BYTES = 50 * 1024 * 1024
"""Largest drawing upload accepted (50 MB)."""

MAX_NAME_BYTES = 200
"""Longest drawing name of an upload (UTF-8 bytes; the file system's limit is 255, and a ``-N`` may be added)."""

DEFAULT_EASE = 6
"""Default ``before`` / ``after`` of a new example, frames (cut to the shot's ends)."""



class Session(PoseFitting, Anchoring, Previewing):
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
        self._pending_dir = PendingFolder()
        self.pending: dict[str, Path] = {}  # drawing path (relative, as in the doc) -> uploaded file
        self.camera: Camera = resolve_camera(shot, self.character, self.clip)
        self.context = ExampleContext.of(shot, self.character, self.camera)  # what every example's solve shares
        self.weld, self.topology = self.context.weld, self.context.topology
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
        """The current state as a :class:`~drawover.shot.Shot` (paths absolute)."""
        if self._shot_cache is None or self._shot_cache[0] != self.version:
            self._shot_cache = (self.version, self._shot_of(self.doc))
        return self._shot_cache[1]

    def _shot_of(self, doc: dict[str, Any]) -> Shot:
        """Parse ``doc``; its (unchanged) pairs are taken from the parse made when the shot was opened."""
        shot = shot_from_dict(strip_pairs(doc), self.path)
        if not any("pairs" in e for e in doc["examples"]):
            return shot
        examples = []
        for e, ex in zip(doc["examples"], shot.examples, strict=True):
            if "pairs" in e:
                known = self._pairs.get(id(e["pairs"]))
                pairs = known[1] if known is not None and known[0] is e["pairs"] else None
                if pairs is None:
                    pairs = shot_from_dict({**strip_pairs(doc), "examples": [e]}, self.path).examples[0].pairs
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
        d = strip_pairs(doc)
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
            doc = strip_pairs(self.doc)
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

    def skin_joint(self, name: Any) -> int:
        """The node index of skin joint ``name``; :class:`EditorError` 422 naming the character when there is none."""
        sk = self.character.skeleton
        try:
            j = sk.index(name) if isinstance(name, str) else -1
        except KeyError:
            j = -1
        if j < 0 or not sk.is_joint[j]:
            raise EditorError(422, f"joint {name!r} does not exist in {self.character.source_label}")
        return j

    def _joint_parent(self, j: int) -> str | None:
        sk = self.character.skeleton
        p = int(sk.parents[j])
        while p >= 0 and not sk.is_joint[p]:
            p = int(sk.parents[p])
        return sk.names[p] if p >= 0 else None

    def _pending_file(self, data: bytes, suffix: str) -> Path:
        """A new file of ``data`` in the folder of drawings waiting to be saved (507 when it cannot be written)."""
        return self._pending_dir.write(data, suffix)

    def _in_folder(self, rel: str, refusal: str) -> Path:
        """``rel`` resolved; :class:`EditorError` 400 ``refusal`` when it is outside the shot folder, symbolic links
        followed (a linked ``drawings/`` must not let an upload land elsewhere)."""
        target = self._resolve(rel)
        real, folder = os.path.realpath(target), os.path.realpath(self.folder)
        if os.path.commonpath([real, folder]) != folder:
            raise EditorError(400, refusal)
        return target

    def _resolve(self, rel: str) -> Path:
        return Path(os.path.abspath(self.folder / rel))

    def _own_file(self, rel: str, frame: int) -> Path:
        """The drawing ``rel`` of the example at ``frame`` on disk; :class:`EditorError` 403 when it resolves
        (symbolic links followed) outside the shot folder: the editor serves and reads only the shot's own files."""
        p = self._resolve(rel)
        real, folder = os.path.realpath(p), os.path.realpath(self.folder)
        if os.path.commonpath([real, folder]) != folder:
            raise EditorError(403, f"the drawing of frame {frame}, {brief(rel)}, is outside the shot folder {folder}; "
                                   "the editor reads only the shot's own files: copy the drawing into the folder "
                                   "and name it from there")  # fmt: skip
        return p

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
        self.example_index(frame)  # 404 when there is none
        self.edit(lambda doc: edits.remove_example(doc, self.example_index(frame, doc)), anchors_of=None)

    def set_range(self, frame: int, before: Any = None, after: Any = None, gesture: str | None = None) -> None:
        """Set the ease-in / ease-out lengths (frames) of the example at ``frame``."""
        self.example_index(frame)  # 404 when there is none
        for name, v in (("before", before), ("after", after)):
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 0):
                raise EditorError(422, f"{name} = {v!r}: give a whole number of frames, 0 or more")

        given = {n: v for n, v in (("before", before), ("after", after)) if v is not None}
        self.edit(lambda doc: edits.set_example(doc, self.example_index(frame, doc), **given), gesture, anchors_of=None)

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

        anchors = "auto" if on else []
        self.edit(lambda doc: edits.set_anchors(doc, self.example_index(frame, doc), anchors), anchors_of=None)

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
        self.example_index(frame)  # 404 when there is none
        if len(data) > MAX_UPLOAD_BYTES:
            raise EditorError(413, f"the drawing is {len(data) / 2**20:.0f} MB; drawings up to 50 MB are accepted")
        ext = ".png" if self._check_image(data) == "PNG" else ".jpg"
        with self.lock:  # the name and the waiting file are chosen under the lock: two uploads never share one
            rel = self._drawing_name(frame, name, ext)
            tmp = self._pending_file(data, ext)
            before = self.pending.get(rel)
            self.pending[rel] = tmp
            try:
                self.edit(lambda doc: edits.set_example(doc, self.example_index(frame, doc), drawing=rel),
                          anchors_of=None)  # fmt: skip
            except BaseException:  # refused: nothing of the upload stays
                if before is None:
                    self.pending.pop(rel, None)
                else:
                    self.pending[rel] = before
                tmp.unlink(missing_ok=True)
                raise
        return rel

    def _check_image(self, data: bytes) -> str:
        """Refuse ``data`` unless it is a PNG or JPEG of the camera's size that decodes; the size is read from
        its header and checked before the pixels are decoded (a small file can declare 13000x13000).

        Returns ``"PNG"`` or ``"JPEG"``."""
        bad = EditorError(415, "that file is not a PNG or JPEG image; save the drawing as PNG and try again")
        w, h = self.camera.width, self.camera.height
        try:
            with Image.open(io.BytesIO(data)) as im:  # reads the header only
                fmt, size = im.format, im.size
                if fmt not in ("PNG", "JPEG"):
                    raise EditorError(415, f"the drawing is a {fmt} image; save it as PNG (or JPEG) and try again")
                if size != (w, h) or max(size) > MAX_IMAGE_SIDE:
                    raise EditorError(422, f"the drawing is {size[0]}x{size[1]} pixels but the frames are {w}x{h}; "
                                           "draw over the downloaded frame and keep its canvas size")  # fmt: skip
                im.load()
                return fmt
        except Image.DecompressionBombError:
            raise EditorError(422, f"the drawing declares far more pixels than the {w}x{h} frames; draw over the "
                                   "downloaded frame and keep its canvas size") from None  # fmt: skip
        except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
            raise bad from None  # SyntaxError: PIL's word for some broken PNG chunks

    def _drawing_name(self, frame: int, name: str | None, ext: str) -> str:
        if name is not None:
            size = len(name.encode("utf-8", "replace"))
            odd = any(ord(c) < 32 or ord(c) == 127 or 0xD800 <= ord(c) <= 0xDFFF for c in name)
            if size > MAX_NAME_BYTES or odd:
                why = "has control characters" if odd else f"is too long ({size} bytes)"
                raise EditorError(400, f"drawing name {brief(name)} {why}; give a plain file name of at most "
                                       f"{MAX_NAME_BYTES} bytes")  # fmt: skip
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
        self._in_folder(rel, f"drawing name {name!r} leaves the shot folder; give a plain file name")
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
            p = self.pending.get(rel) or self._own_file(rel, frame)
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
            writing = self.path
            try:
                for e in self.doc["examples"]:
                    src = self.pending.get(e["drawing"])
                    if src is not None:
                        writing = self._in_folder(e["drawing"], f"drawing {e['drawing']!r} would leave the shot folder")
                        atomic_write_bytes(writing, src.read_bytes())
                writing = self.path
                save_shot(shot, self.path)
            except OSError as e:  # each write is atomic: what is on disk is whole, the shot file as it was
                full = e.errno in (errno.ENOSPC, errno.EDQUOT)
                raise EditorError(507, f"could not write {writing} ({e.strerror or e}); {self.path.name} on disk is "
                                       "unchanged and your changes are still here: "
                                       f"{'free some disk space' if full else 'fix that'} and save again") from None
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
                self.pending[rel] = self._pending_file(src.read_bytes(), src.suffix)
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
