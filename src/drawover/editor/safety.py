"""No lost work: one editor per shot, autosave to a recovery folder, changes on disk noticed, a clean stop.

A :class:`Safety` belongs to one :class:`~drawover.editor.session.Session` (:meth:`Safety.of`). It takes the
shot's lock (:mod:`~drawover.editor.lock`); when another live editor has it, the session is read-only and
refuses every edit with 423 and the reason. A read-only editor takes the lock over as soon as it is free,
and follows the shot file meanwhile (it has no edits of its own to lose).

With :meth:`Safety.start`, a thread writes the unsaved state to the recovery folder
(:mod:`~drawover.editor.recovery`) once the editor has been idle for :data:`AUTOSAVE_IDLE_S` with unsaved
changes, and removes it once they are saved (or undone). A recovery found when the shot is opened is offered;
until the user recovers or discards it, edits are refused (409), so the offered changes cannot be
overwritten by the next autosave. :meth:`Safety.shutdown` (Ctrl+C, SIGTERM) writes the recovery of unsaved
changes and says where in one line.
"""

from __future__ import annotations

import json
import re
import threading
import time
import weakref
from pathlib import Path
from typing import Any

from PIL import Image

from .lock import LockHolder, ShotLock
from .recovery import Recovered, RecoveryStore
from .session import EditorError, Session
from .watch import file_stamp

__all__ = ["AUTOSAVE_IDLE_S", "Safety"]

AUTOSAVE_IDLE_S = 2.0
"""Unsaved changes are written to the recovery folder after this many seconds without an edit."""

TICK_S = 0.5
LOCK_REFRESH_S = 30.0

_SAFETIES: weakref.WeakKeyDictionary[Session, Safety] = weakref.WeakKeyDictionary()  # until Safety.close


def _same_doc(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


class Safety:
    """The lock, the autosave and the disk watch of one session (make it with :meth:`of`).

    Parameters
    ----------
    session : Session
    idle_s : float
        Seconds without an edit before unsaved changes are written to the recovery folder.
    """

    def __init__(self, session: Session, idle_s: float = AUTOSAVE_IDLE_S) -> None:
        self.session = session
        self.idle_s = idle_s
        self.lock = ShotLock(session.path)
        self.store = RecoveryStore(session.path)
        self.port: int | None = None
        self.holder: LockHolder | None = None
        self.offer: Recovered | None = None
        self._io = threading.Lock()  # one recovery write or removal at a time
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._seen = (session.version, 0.0)  # (version, when it was first seen)
        self._written: int | None = None  # the version in the recovery folder
        self._dirty = (None, None, False)  # (version, id(saved_doc), dirty): a deep comparison only when they change
        self._refreshed = 0.0
        self._fresh = json.dumps(session.doc, sort_keys=True) if session.is_new else None  # a new shot as it starts
        if self._take_lock():
            self.offer = self._find_recovery()
        session.on_close.append(self.close)

    @classmethod
    def of(cls, session: Session, idle_s: float = AUTOSAVE_IDLE_S) -> Safety:
        """The session's :class:`Safety`, made on first use (one per session, whoever asks)."""
        found = _SAFETIES.get(session)
        if found is None:
            found = _SAFETIES[session] = cls(session, idle_s)
        return found

    # ------------------------------------------------------------------ lock

    @property
    def read_only(self) -> bool:
        """True while another editor has the shot (or its folder cannot be written)."""
        return self.session.read_only is not None

    def _take_lock(self) -> bool:
        """Try to hold the lock; True when this editor holds it now."""
        name = self.session.path.name
        try:
            self.holder = self.lock.acquire(self.port)
        except OSError as e:
            self.session.read_only = (f"read-only: the folder of {name} cannot be written ({e.strerror}); copy the "
                                      "shot's folder to one you can write to and open it there")  # fmt: skip
            return False
        if self.holder is not None:
            self.session.read_only = (f"read-only: {name} is open in {self.holder.describe()}; edit it there, or "
                                      "close that editor and this one becomes editable")  # fmt: skip
            return False
        self.session.read_only = None
        return True

    def set_port(self, port: int) -> None:
        """The port this editor listens on (written into the lock for a second editor to show)."""
        self.port = port
        self.lock.set_port(port)

    def opening_lines(self) -> list[str]:
        """What the terminal says when the editor starts: read-only, or unsaved changes to recover."""
        name = self.session.path.name
        if self.read_only:
            return [f"drawover editor: {self.session.read_only}"]
        if self.offer is not None:
            return [f"drawover editor: found unsaved changes to {name} from {self.offer.when()} (in "
                    f"{self.offer.folder}); the editor offers to recover them"]  # fmt: skip
        return []

    # ------------------------------------------------------------------ recovery

    def _find_recovery(self) -> Recovered | None:
        found = self.store.read()
        if found is None:
            return None
        if not found.drawings and _same_doc(found.doc, self.session.doc):
            self.store.remove()  # written just before a save that then completed: nothing unsaved in it
            return None
        return found

    def offer_info(self) -> dict[str, Any] | None:
        """The offered recovery, for the client: when, and whether the shot file changed since."""
        rec = self.offer
        if rec is None:
            return None
        now = file_stamp(self.session.path)
        changed = (now is not None and rec.base is not None and now.sha256 != rec.base.sha256) or (
            rec.base is None and now is not None)  # fmt: skip
        return {"time": rec.when(), "saved_at": rec.saved_at, "folder": str(rec.folder), "drawings": len(rec.drawings),
                "examples": len(rec.doc.get("examples", [])), "shot_changed_since": changed}  # fmt: skip

    def restore(self) -> None:
        """Make the offered changes the current state, with their undo and redo steps (Save writes them)."""
        rec = self._offered()
        doc = json.loads(json.dumps(rec.doc))
        self.session.recover(doc, rec.drawings, list(rec.undo), list(rec.redo))
        self.offer = None
        self._written = None  # the folder holds them until the next autosave or Save

    def discard(self) -> None:
        """Delete the offered changes."""
        self._offered()
        with self._io:
            self.store.remove()
        self.offer = None

    def _offered(self) -> Recovered:
        if self.read_only:
            raise EditorError(423, self.session.read_only or "read-only")
        if self.offer is None:
            raise EditorError(409, "there are no unsaved changes to recover")
        return self.offer

    def autosave(self) -> Path | None:
        """Write the unsaved state to the recovery folder now; None when there is nothing unsaved."""
        s = self.session
        with s.lock:
            if self.read_only or self.offer is not None or not self._unsaved():
                return None
            doc, version, base, pending = s.doc, s.version, s.watch.known, s.pending
            undo, redo = s.history.states()
        with self._io:  # states are never changed in place: written outside the session's lock
            folder = self.store.write(doc, pending, base, undo, redo)
            self._written = version
        return folder

    def forget(self) -> None:
        """Remove the recovery folder (the changes it held are saved)."""
        with self._io:
            if self.offer is None:
                self.store.remove()
            self._written = None

    # ------------------------------------------------------------------ the autosave thread

    def start(self) -> None:
        """Autosave and refresh the lock in a background thread until :meth:`close`."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="drawover-autosave", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        said = ""
        while not self._stop.wait(TICK_S):
            try:
                self.tick(time.monotonic())
                said = ""
            except Exception as e:  # noqa: BLE001 - a full disk must not stop the editor; the next tick tries again
                line = f"drawover editor: cannot write the recovery folder {self.store.folder}: {e}"
                if line != said:  # once, not twice a second
                    print(line, flush=True)
                said = line

    def _unsaved(self) -> bool:
        """Changes not in the shot file (a new shot nobody changed yet has none worth keeping)."""
        s = self.session
        if s.saved_doc is None:
            return json.dumps(s.doc, sort_keys=True) != self._fresh
        return s.dirty

    def _is_dirty(self) -> bool:
        s = self.session
        key = (s.version, id(s.saved_doc))
        if self._dirty[:2] != key:
            self._dirty = (*key, self._unsaved())
        return self._dirty[2]

    def tick(self, now: float) -> None:
        """One round of the thread: refresh the lock, write or remove the recovery as the state asks."""
        if self.read_only:
            return
        if now - self._refreshed > LOCK_REFRESH_S:
            self.lock.refresh()
            self._refreshed = now
        version = self.session.version
        if version != self._seen[0]:
            self._seen = (version, now)
        if self.offer is not None:
            return
        if not self._is_dirty():
            if self._written is not None or self.store.folder.exists():
                self.forget()
        elif version != self._written and now - self._seen[1] >= self.idle_s:
            self.autosave()

    def shutdown(self) -> str:
        """Stop (Ctrl+C, SIGTERM): keep unsaved changes in the recovery folder; the line to print says where."""
        self._stop.set()
        name = self.session.path.name
        try:
            if self.read_only:
                return f"drawover editor: stopped (it was read-only; {name} stays open in the other editor)"
            if self.offer is not None:
                return (f"drawover editor: stopped; the unsaved changes from {self.offer.when()} are still in "
                        f"{self.offer.folder} (open {name} again to recover them)")  # fmt: skip
            try:
                folder = self.autosave()
            except OSError as e:
                return f"drawover editor: the unsaved changes are lost: cannot write {self.store.folder} ({e})"
            if folder is not None:
                return f"drawover editor: unsaved changes kept in {folder} (open {name} again to recover them)"
            self.forget()
            return "drawover editor: stopped; everything is saved"
        finally:
            self.close()

    def close(self) -> None:
        """Stop the thread and give the lock back."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(5)
        self.lock.release()
        if _SAFETIES.get(self.session) is self:
            del _SAFETIES[self.session]  # the entry holds the session: let both go

    # ------------------------------------------------------------------ the disk

    def poll(self) -> dict[str, Any]:
        """What changed on disk (and whether this editor may edit now); what the client polls.

        A read-only editor takes the lock when it is free, and re-reads the shot file when it changed. Drawings
        saved again beside the shot are noticed: the session's version goes up so every picture is made again
        (the ink caches are keyed by the files' size and time).
        """
        s = self.session
        took_over = self.read_only and self._take_lock()
        with s.lock:  # not between a save's write and its note of what it wrote
            changed = s.watch.shot_changed()
        reloaded = False
        if changed and (self.read_only or took_over):
            s.reload()
            reloaded, changed = True, False
        if took_over:  # the other editor may have left unsaved changes
            self.offer = self._find_recovery()
        return {"read_only": s.read_only, "took_over": took_over, "shot_changed": changed, "reloaded": reloaded,
                "drawings": self._changed_drawings(), "recovery": self.offer_info(), "dirty": s.dirty,
                "version": s.version}  # fmt: skip

    def _changed_drawings(self) -> list[dict[str, Any]]:
        s = self.session
        with s.lock:
            changed = set(s.watch.changed_drawings(s.disk_drawings()))
            if not changed:
                return []
            s.history.touch()  # new picture URLs; the caches see new file stamps
            hits = [(e["frame"], e["drawing"]) for e in s.doc["examples"]
                    if s._resolve(e["drawing"]) in changed]  # fmt: skip
        out = []
        w, h = s.camera.width, s.camera.height
        for frame, rel in hits:
            note = {"frame": frame, "drawing": rel}
            try:
                with Image.open(s.folder / rel) as im:
                    if im.size != (w, h):
                        note["problem"] = f"it is {im.size[0]}x{im.size[1]} pixels and the frames are {w}x{h}"
            except OSError:
                note["problem"] = "it cannot be read as a PNG or JPEG image (is it still being written?)"
            out.append(note)
        return out

    def opened(self) -> dict[str, Any]:
        """The page was (re)loaded: re-read the shot file if it changed on disk and nothing here is unsaved."""
        out = self.poll()
        if out["shot_changed"] and not self.session.dirty:
            self.session.reload()
            out.update(shot_changed=False, reloaded=True, version=self.session.version)
        return out

    def reload(self, discard: Any) -> None:
        """Re-read the shot file; with unsaved changes only when ``discard`` is true."""
        if not isinstance(discard, bool):
            raise EditorError(422, f"discard = {discard!r}: give true or false")
        if self.session.dirty and not self.read_only and not discard:
            raise EditorError(409, "there are unsaved changes; reloading replaces them with the file's version "
                                   "(Undo brings them back): confirm to discard them")  # fmt: skip
        self.session.reload()

    # ------------------------------------------------------------------ requests

    _ALWAYS = re.compile(r"^/api/(opened|examples/\d+/snap)$")
    _READ_ONLY_OK = re.compile(r"^/api/reload$")
    _OFFER_OK = re.compile(r"^/api/recovery$")

    def refusal(self, method: str, path: str) -> EditorError | None:
        """Why a request that would change the shot is refused now (read-only, or a recovery to decide); or None."""
        if method in ("GET", "HEAD", "OPTIONS") or not path.startswith("/api/") or self._ALWAYS.match(path):
            return None
        if self.read_only:
            return None if self._READ_ONLY_OK.match(path) else EditorError(423, self.session.read_only or "read-only")
        if self.offer is not None and not self._OFFER_OK.match(path):
            return EditorError(409, f"first choose whether to recover the unsaved changes from {self.offer.when()} "
                                    "(Recover or Discard)")  # fmt: skip
        return None
