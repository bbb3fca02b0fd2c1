"""The shot document through its edits: the current state, undo and redo, and what the file holds.

A state is the shot as a JSON-ready dict (:func:`drawover.shot.shot_to_dict`'s form, paths relative to the shot
file), with the drawings it names that wait for Save (:attr:`History.files`). States are never changed once made: an
edit is a function from one state to a new one (:mod:`drawover.editor.edits`), so undo keeps the earlier states
themselves and a reader holding a state (a job solving it outside the lock) sees it stay as it was.

A *gesture* (a drag) commits many states with the same id: the first is one undo step, and each later one
replaces the state of the gesture, so a drag is one step. :meth:`History.step` makes several commits one undo step
(a drawing dropped on a frame with no drawing: the frame is added, then its drawing set), and on an error puts back
the state from before.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = ["History", "State", "copy_doc", "drawings_of", "strip_pairs"]

State = tuple[dict[str, Any], dict[str, Path]]
"""One state of the history: the document and its drawing files (see :class:`History`)."""

UNDO_STEPS = 200
"""Undo steps kept."""


def copy_doc(doc: dict[str, Any]) -> dict[str, Any]:
    """A deep copy that shares the examples' ``pairs`` lists (made by other programs, never changed)."""
    memo: dict[int, Any] = {}
    for e in doc.get("examples", []):
        if isinstance(e.get("pairs"), list):
            memo[id(e["pairs"])] = e["pairs"]
    return copy.deepcopy(doc, memo)


def strip_pairs(doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` without the examples' dense ``pairs`` (a shallow copy: checked once when the shot was opened)."""
    out = dict(doc)
    out["examples"] = [{k: v for k, v in e.items() if k != "pairs"} for e in doc.get("examples", [])]
    return out


def drawings_of(doc: dict[str, Any]) -> set[str]:
    """The drawing paths ``doc``'s examples name."""
    return {e.get("drawing") for e in doc.get("examples", [])}


class History:
    """The states of one shot document.

    A state is a document and its *files*: drawing path (relative, as the document names it) -> the file holding
    that drawing while it is not beside the shot yet (an upload, a pen stroke). The files are a part of the state,
    so two states may name the same drawing with different content (the pen rewrites its example's one drawing
    file; Undo takes a stroke back). A path of the document without a file is the drawing on disk.

    Parameters
    ----------
    doc : dict
        The state to start from.
    saved : bool
        Whether the shot file holds ``doc`` (False for a new shot, not written yet).
    """

    def __init__(self, doc: dict[str, Any], saved: bool = True) -> None:
        self.doc = doc
        self.files: dict[str, Path] = {}
        self.saved_doc: dict[str, Any] | None = copy_doc(doc) if saved else None
        self.version = 0
        self._undo: list[State] = []
        self._redo: list[State] = []
        self._gesture: str | None = None
        self._stepping = 0  # open :meth:`step` blocks: the undo list is trimmed when the outermost ends

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    @property
    def dirty(self) -> bool:
        """True when the state is not what the shot file holds (a drawing waiting for Save is a change)."""
        return self.saved_doc is None or bool(self.files) or self.doc != self.saved_doc

    def gesture_base(self, gesture: str | None) -> dict[str, Any]:
        """The state an edit applies to: the one from before ``gesture`` when it goes on, else the current one."""
        if gesture is not None and gesture == self._gesture and self._undo:
            return self._undo[-1][0]
        return self.doc

    def commit(self, doc: dict[str, Any], gesture: str | None = None, files: dict[str, Path] | None = None) -> None:
        """Make ``doc`` the current state: one undo step, or the same step as the gesture going on.

        ``files``: the state's drawing files (default: the current state's); only those ``doc`` names are kept.
        """
        if not (gesture is not None and gesture == self._gesture and self._undo):
            self._undo.append((self.doc, self.files))
            if not self._stepping:
                del self._undo[:-UNDO_STEPS]
        self._gesture = gesture
        self._redo.clear()
        used = drawings_of(doc)
        self.doc, self.files = doc, {r: p for r, p in (self.files if files is None else files).items() if r in used}
        self.version += 1

    def undo(self) -> bool:
        """Go back one step. False when there is nothing to undo."""
        return self._move(self._undo, self._redo)

    def redo(self) -> bool:
        """Redo the last undone step. False when there is nothing to redo."""
        return self._move(self._redo, self._undo)

    def _move(self, source: list, target: list) -> bool:
        if not source:
            return False
        target.append((self.doc, self.files))
        self.doc, self.files = source.pop()
        self._gesture = None
        self.version += 1
        return True

    def states(self) -> tuple[list[State], list[State]]:
        """The undo states (oldest first) and the redo states (the next one last), as ``(doc, files)`` pairs."""
        return list(self._undo), list(self._redo)

    def restore(self, undo: list[State], doc: dict[str, Any], files: dict[str, Path], redo: list[State]) -> None:
        """Make ``doc`` and ``files`` the current state with ``undo`` below it and ``redo`` above (a recovery)."""
        self._undo, self._redo = list(undo)[-UNDO_STEPS:], list(redo)
        self.doc, self.files = doc, dict(files)
        self._gesture = None
        self.version += 1

    def uses_disk(self, rel: str) -> bool:
        """True when a state of the undo or redo list shows ``rel`` as the drawing on disk (no file of its own)."""
        return any(rel in drawings_of(d) and rel not in f for d, f in (*self._undo, *self._redo))

    def keep_disk(self, rel: str, copy_of_disk: Path) -> None:
        """``copy_of_disk`` holds what is on disk at ``rel`` before a Save replaces it: the undo and redo states
        that showed the disk's drawing show that copy from now on."""
        for stack in (self._undo, self._redo):
            stack[:] = [(d, {**f, rel: copy_of_disk}) if rel in drawings_of(d) and rel not in f else (d, f)
                        for d, f in stack]  # fmt: skip

    def mark_saved(self, written: dict[str, Path] | None = None) -> None:
        """The shot file now holds the current state; ``written``: the files Save put beside the shot (every
        state that held one of them now finds it on disk)."""
        self.saved_doc = copy_doc(self.doc)
        self.files = {}
        for stack in (self._undo, self._redo):
            stack[:] = [(d, {r: p for r, p in f.items() if (written or {}).get(r) is not p}) for d, f in stack]

    def touch(self) -> None:
        """Something the state names changed outside it (a drawing file saved again): a new version, no step."""
        self.version += 1

    @contextmanager
    def step(self) -> Iterator[None]:
        """Make the commits inside one undo step; on an error, put back the state from before them."""
        before, files, depth, redo = self.doc, self.files, len(self._undo), list(self._redo)
        self._stepping += 1
        try:
            yield
        except BaseException:
            if self.doc is not before or self.files is not files:
                self.doc, self.files, self._undo[depth:], self._redo[:] = before, files, [], redo
                self._gesture = None
                self.version += 1
            raise
        else:
            del self._undo[depth + 1:]
            self._gesture = None
        finally:
            self._stepping -= 1
            if not self._stepping:
                del self._undo[:-UNDO_STEPS]
