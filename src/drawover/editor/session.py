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
- the parts of the session (mixins, each its own module): the drawings and uploads waiting for Save, a part of
  each state (:class:`~drawover.editor.drawings.Drawings`, :attr:`Session.pending`); posing by hand
  (:class:`~drawover.editor.posing.Posing`); the pose fit and its depth alternatives
  (:class:`~drawover.editor.fitting.PoseFitting`); anchors (:class:`~drawover.editor.anchoring.Anchoring`);
  frames, previews and the stylized result (:class:`~drawover.editor.preview.Previewing`); saving, re-reading and
  recovering (:class:`~drawover.editor.saving.Saving`).

What the session last read or wrote of the shot file and the drawings is in :attr:`Session.watch`
(:class:`~drawover.editor.watch.DiskWatch`): :meth:`Session.save` refuses to replace a shot file another program
changed since (unless forced), and :meth:`Session.reload` re-reads it as one undo step. While another editor has
the shot (:mod:`~drawover.editor.safety`), :attr:`Session.read_only` says so and every edit is refused with 423.
"""

from __future__ import annotations

import dataclasses
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from drawover.io.load import load_character
from drawover.shot import (
    FORMAT,
    Shot,
    open_shot,
    resolve_camera,
    shot_clip,
    shot_from_dict,
    shot_to_dict,
    validate_shot,
)
from drawover.stylize.example import ExampleContext
from drawover.stylize.motion_edit import root_joint
from drawover.view.camera import Camera

from . import edits
from .anchoring import Anchoring
from .cache import Cache
from .document import History, copy_doc, strip_pairs
from .drawings import MAX_UPLOAD_BYTES, Drawings
from .errors import EditorError
from .fitting import PoseFitting
from .posing import Posing
from .preview import Previewing
from .saving import Saving
from .solve_cache import CorrespondenceCache, FitCache
from .uploads import PendingFolder
from .watch import DiskWatch

__all__ = ["EditorError", "Session", "MAX_UPLOAD_BYTES"]

DEFAULT_EASE = 6
"""Default ``before`` / ``after`` of a new example, frames (cut to the shot's ends)."""


class Session(Drawings, Posing, Saving, PoseFitting, Anchoring, Previewing):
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
             anchors_of: int | None | str = "all", files: dict[str, Path] | None = None) -> None:  # fmt: skip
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
        files : dict, optional
            The new state's drawings waiting for Save (default: the current state's; see :attr:`pending`).
        """
        with self.lock:
            self._refuse_if_read_only()
            doc = change(self.history.gesture_base(gesture))
            self._check(doc, anchors_of)  # raises BadShotError: nothing changes
            self.history.commit(doc, gesture, files)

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
                e["drawing_rev"] = self.drawing_rev(rel)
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

    # ------------------------------------------------------------------ saving, re-reading, closing

    def _refuse_if_read_only(self) -> None:
        if self.read_only is not None:
            raise EditorError(423, self.read_only)

    def close(self) -> None:
        """Remove the temporary folder of unsaved uploads and run the :attr:`on_close` callbacks."""
        for f in self.on_close:
            f()
        self.on_close.clear()
        self._pending_dir.cleanup()
