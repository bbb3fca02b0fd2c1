"""The shot document through its edits: the current state, undo and redo, and what the file holds.

A state is the shot as a JSON-ready dict (:func:`drawover.shot.shot_to_dict`'s form, paths relative to the shot
file). States are never changed once made: an edit is a function from one state to a new one
(:mod:`drawover.editor.edits`), so undo keeps the earlier states themselves and a reader holding a state (a job
solving it outside the lock) sees it stay as it was.

A *gesture* (a drag) commits many states with the same id: the first is one undo step, and each later one
replaces the state of the gesture, so a drag is one step. :meth:`History.step` makes several commits one undo step
(a drawing dropped on a frame with no drawing: the frame is added, then its drawing set), and on an error puts back
the state from before.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["History", "copy_doc", "strip_pairs"]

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


class History:
    """The states of one shot document.

    Parameters
    ----------
    doc : dict
        The state to start from.
    saved : bool
        Whether the shot file holds ``doc`` (False for a new shot, not written yet).
    """

    def __init__(self, doc: dict[str, Any], saved: bool = True) -> None:
        self.doc = doc
        self.saved_doc: dict[str, Any] | None = copy_doc(doc) if saved else None
        self.version = 0
        self._undo: list[dict[str, Any]] = []
        self._redo: list[dict[str, Any]] = []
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
        """True when the state is not what the shot file holds."""
        return self.saved_doc is None or self.doc != self.saved_doc

    def gesture_base(self, gesture: str | None) -> dict[str, Any]:
        """The state an edit applies to: the one from before ``gesture`` when it goes on, else the current one."""
        if gesture is not None and gesture == self._gesture and self._undo:
            return self._undo[-1]
        return self.doc

    def commit(self, doc: dict[str, Any], gesture: str | None = None) -> None:
        """Make ``doc`` the current state: one undo step, or the same step as the gesture going on."""
        if not (gesture is not None and gesture == self._gesture and self._undo):
            self._undo.append(self.doc)
            if not self._stepping:
                del self._undo[:-UNDO_STEPS]
        self._gesture = gesture
        self._redo.clear()
        self.doc = doc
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
        target.append(self.doc)
        self.doc = source.pop()
        self._gesture = None
        self.version += 1
        return True

    def mark_saved(self) -> None:
        """The shot file now holds the current state."""
        self.saved_doc = copy_doc(self.doc)

    def touch(self) -> None:
        """Something the state names changed outside it (a drawing file saved again): a new version, no step."""
        self.version += 1

    @contextmanager
    def step(self) -> Iterator[None]:
        """Make the commits inside one undo step; on an error, put back the state from before them."""
        before, depth, redo = self.doc, len(self._undo), list(self._redo)
        self._stepping += 1
        try:
            yield
        except BaseException:
            if self.doc is not before:
                self.doc, self._undo[depth:], self._redo[:] = before, [], redo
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
