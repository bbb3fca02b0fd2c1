"""Saving the shot, re-reading it, and taking recovered changes back.

Save writes the drawings waiting in the state (:attr:`~drawover.editor.drawings.Drawings.pending`) beside the
shot, then the shot file, each atomically; a drawing it replaces on disk that an undo state still shows is kept
first, so Undo after a Save gives it back. A shot file another program changed since the editor read it is not
replaced unless forced. Re-reading the file, and recovering unsaved changes (with their undo steps,
:meth:`Saving.recover`), each make one undo step.

:class:`Saving` is a part of :class:`~drawover.editor.session.Session` (a mixin).
"""

from __future__ import annotations

import errno
from pathlib import Path
from typing import Any

from drawover.io.files import atomic_write_bytes
from drawover.shot import load_shot, save_shot, shot_from_dict, shot_to_dict

from .document import State
from .errors import EditorError

__all__ = ["Saving"]


class Saving:
    """The session's saving and re-reading (see the module notes)."""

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
            written: dict[str, Path] = {}
            try:
                for rel, src in self.pending.items():
                    writing = self._in_folder(rel, f"drawing {rel!r} would leave the shot folder")
                    if writing.is_file() and self.history.uses_disk(rel):  # an undo state shows the disk's drawing
                        self.history.keep_disk(rel, self._pending_file(writing.read_bytes(), writing.suffix))
                    atomic_write_bytes(writing, src.read_bytes())  # the old file stays whole until the new one is
                    written[rel] = src
                writing = self.path
                save_shot(shot, self.path)
            except OSError as e:  # each write is atomic: what is on disk is whole, the shot file as it was
                full = e.errno in (errno.ENOSPC, errno.EDQUOT)
                raise EditorError(507, f"could not write {writing} ({e.strerror or e}); {self.path.name} on disk is "
                                       "unchanged and your changes are still here: "
                                       f"{'free some disk space' if full else 'fix that'} and save again") from None
            self.history.mark_saved(written)
            self.is_new = False
            self.watch.mark_shot()
            self.watch.mark_drawings(self.disk_drawings())
            missing = [e["frame"] for e in self.doc["examples"] if not self._resolve(e["drawing"]).is_file()]
            return {"path": str(self.path), "missing_drawings": missing}

    def replace_doc(self, data: dict[str, Any], pending: dict[str, Path] | None = None, saved: bool = False) -> None:
        """Make ``data`` (a shot as its file holds it) the current state, as one undo step.

        Used to re-read the shot file. Undo brings back the state before.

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
        doc = self._parsed(data)
        with self.lock:
            if not saved:  # a read-only editor re-reads the file the other editor saves
                self._refuse_if_read_only()
            self._check(doc)
            self.history.commit(doc, files=self._copies(pending or {}, {}))
            if saved:
                self.history.mark_saved()
                self.is_new = False
                self.watch.mark_shot()
            self.watch.mark_drawings(self.disk_drawings())

    def recover(self, data: dict[str, Any], pending: dict[str, Path], undo: list[State] = (),
                redo: list[State] = ()) -> None:  # fmt: skip
        """Make recovered unsaved changes the current state, with the undo and redo steps that led to them.

        The state the editor had (the shot file as opened) stays below them: Undo goes back through the recovered
        steps, then to it. Undo and redo states of another character, clip, frame rate or camera (the shot file
        was changed that much since) are left out, with every step below such a one.

        Parameters
        ----------
        data, pending
            As :meth:`replace_doc`: the recovered state and its drawings (files are copied: the recovery folder
            goes once the changes are saved).
        undo, redo : list of (dict, dict)
            The recovered undo states (oldest first) and redo states (the next one last): documents and their
            drawings (relative path -> a file).
        """
        doc = self._parsed(data)
        copies: dict[Path, Path] = {}
        undo_states, redo_states = [], []
        for d, files in undo:
            if not self._same_setup(d):
                undo_states = []
                continue
            undo_states.append((d, self._copies(files, copies)))
        for d, files in reversed(list(redo)):  # the next redo last: cut above the first that does not fit
            if not self._same_setup(d):
                break
            redo_states.insert(0, (d, self._copies(files, copies)))
        with self.lock:
            self._refuse_if_read_only()
            self._check(doc)
            opened = (self.doc, self.history.files)
            if not undo_states or undo_states[0][0] != opened[0] or undo_states[0][1]:
                undo_states.insert(0, opened)
            self.history.restore(undo_states, doc, self._copies(pending, copies), redo_states)
            self.watch.mark_drawings(self.disk_drawings())

    def _parsed(self, data: dict[str, Any]) -> dict[str, Any]:
        """``data`` parsed (refused with :class:`~drawover.errors.BadShotError` when it is not a shot) in the form
        of the editor's states; its dense pairs registered; 409 when its setup is not the open one's."""
        shot = shot_from_dict(data, self.path)
        doc = shot_to_dict(shot)
        for key in ("character", "fps", "camera"):
            if doc[key] != self.doc[key]:
                raise EditorError(409, f"{self.path.name} now has another {key} than the one open in the editor; "
                                       "stop the editor (Ctrl+C) and start it again to open it")  # fmt: skip
        for e, ex in zip(doc["examples"], shot.examples, strict=True):
            if "pairs" in e:  # parsed once here, shared by every later state
                self._pairs[id(e["pairs"])] = (e["pairs"], ex.pairs)
        return doc

    def _same_setup(self, doc: Any) -> bool:
        """True when ``doc`` is a shot document of the open character, clip, frame rate and camera."""
        return isinstance(doc, dict) and isinstance(doc.get("examples"), list) and all(
            doc.get(k) == self.doc[k] for k in ("format", "character", "fps", "camera", "frames"))  # fmt: skip

    def _copies(self, files: dict[str, Path], made: dict[Path, Path]) -> dict[str, Path]:
        """``files`` copied into the session's folder of waiting drawings (each source once, through ``made``)."""
        out = {}
        for rel, src in files.items():
            if src not in made:
                made[src] = self._pending_file(src.read_bytes(), src.suffix)
            out[rel] = made[src]
        return out

    def reload(self) -> None:
        """Re-read the shot file (one undo step: Undo brings back what the editor had)."""
        self.replace_doc(shot_to_dict(load_shot(self.path)), saved=True)
