"""Unsaved changes kept beside the shot, so that a crash, a kill or Ctrl+C loses nothing.

The recovery of ``NAME`` is the hidden folder ``.NAME.recovery/`` beside it (``.shot.json.recovery/`` for
``shot.json``)::

    .shot.json.recovery/
      state.json          the shot as the editor had it, its undo and redo steps, when, and the shot file it was
                          made from
      drawings/
        3f9a....png       each drawing not saved yet (of the state or of an undo or redo step), named by its
                          content's hash

Every file is written atomically, drawings first and ``state.json`` last, so the folder always holds one
whole state: the one before the write or the one after. A drawing file never changes once written (its
name is its hash); drawings no longer named by ``state.json`` are removed after it is written. The undo and redo
steps are kept so that Undo still works after a recovery (an examples' dense ``pairs``, never changed by the
editor, are written once and referred to by the steps that share them).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
import socket
import time
from pathlib import Path
from typing import Any

from drawover.io.files import atomic_write_bytes, atomic_write_text

from .watch import FileStamp

__all__ = ["FORMAT", "Recovered", "RecoveryStore", "recovery_dir"]

Step = tuple[dict[str, Any], dict[str, Path]]
"""An undo or redo step: the shot document and its drawings not saved yet (relative path -> file)."""

FORMAT = "drawover.editor-recovery/1"
STATE = "state.json"


def recovery_dir(shot_path: str | Path) -> Path:
    """The recovery folder of the shot at ``shot_path`` (``.NAME.recovery`` in the same folder)."""
    p = Path(shot_path)
    return p.with_name(f".{p.name}.recovery")


@dataclasses.dataclass(frozen=True)
class Recovered:
    """Unsaved changes found in a recovery folder.

    Attributes
    ----------
    saved_at : float
        When they were written (seconds since the epoch).
    doc : dict
        The shot document, paths relative to the shot file.
    drawings : dict
        Drawings it uses that were not saved beside the shot: relative path -> file in the recovery folder.
    base : FileStamp or None
        The shot file the changes were made on (None: a new shot, not written yet).
    folder : pathlib.Path
    undo, redo : tuple of (dict, dict)
        The undo steps (oldest first) and redo steps (the next one last) that led to ``doc``, as
        :class:`~drawover.editor.document.History` keeps them (drawing files in the recovery folder).
    """

    saved_at: float
    doc: dict[str, Any]
    drawings: dict[str, Path]
    base: FileStamp | None
    folder: Path
    undo: tuple = ()
    redo: tuple = ()

    def when(self) -> str:
        """``14:03`` today, else ``2026-12-17 14:03``."""
        t = time.localtime(self.saved_at)
        today = time.localtime()
        fmt = "%H:%M" if t[:3] == today[:3] else "%Y-%m-%d %H:%M"
        return time.strftime(fmt, t)


class RecoveryStore:
    """Writes, reads and removes the recovery folder of one shot.

    Parameters
    ----------
    shot_path : str or pathlib.Path
    """

    def __init__(self, shot_path: str | Path) -> None:
        self.shot_path = Path(os.path.abspath(shot_path))
        self.folder = recovery_dir(self.shot_path)
        self._hashes: dict[Path, str] = {}  # uploads never change: hash each one once

    def write(self, doc: dict[str, Any], pending: dict[str, Path], base: FileStamp | None,
              undo: list[Step] = (), redo: list[Step] = ()) -> Path:  # fmt: skip
        """Keep ``doc``, its undo and redo steps and the drawings they use; returns the folder.

        Parameters
        ----------
        doc : dict
            The shot document (relative paths).
        pending : dict
            Relative drawing path -> uploaded file, for the drawings of ``doc`` not beside the shot yet.
        base : FileStamp or None
            The shot file the changes were made on.
        undo, redo : list of (dict, dict)
            The undo and redo steps (:meth:`~drawover.editor.document.History.states`).
        """
        drawings_dir = self.folder / "drawings"
        drawings_dir.mkdir(parents=True, exist_ok=True)
        pairs: dict[int, int] = {}
        table: list = []

        def step(d: dict[str, Any], files: dict[str, Path]) -> dict[str, Any]:
            examples = []
            for e in d.get("examples", []):
                if isinstance(e.get("pairs"), list):  # written once, referred to by index
                    n = pairs.setdefault(id(e["pairs"]), len(table))
                    if n == len(table):
                        table.append(e["pairs"])
                    e = {**e, "pairs": {"$pairs": n}}
                examples.append(e)
            return {"doc": {**d, "examples": examples}, "drawings": self._keep(files)}

        steps = {"undo": [step(d, f) for d, f in undo], "redo": [step(d, f) for d, f in redo]}
        refs = self._keep(pending)
        state = {"format": FORMAT, "shot": str(self.shot_path), "saved_at": time.time(),
                 "saved_at_text": time.strftime("%Y-%m-%d %H:%M:%S"), "pid": os.getpid(),
                 "host": socket.gethostname(), "base": base.to_dict() if base is not None else None,
                 "drawings": refs, "doc": doc, "pairs": table, **steps}  # fmt: skip
        atomic_write_text(self.folder / STATE, json.dumps(state, separators=(",", ":")))
        keep = {self.folder / n for n in refs.values()}
        keep |= {self.folder / n for k in ("undo", "redo") for st in steps[k] for n in st["drawings"].values()}
        for p in drawings_dir.iterdir():
            if p not in keep and not p.name.endswith(".part"):
                with contextlib.suppress(OSError):
                    p.unlink()
        return self.folder

    def _keep(self, files: dict[str, Path]) -> dict[str, str]:
        """Write each of ``files`` under its content's hash (once); relative path -> its name in the folder."""
        refs: dict[str, str] = {}
        for rel, src in files.items():
            digest = self._hashes.get(src)
            data = None
            if digest is None:
                data = src.read_bytes()
                digest = self._hashes[src] = hashlib.sha256(data).hexdigest()[:32]
            name = f"drawings/{digest}{src.suffix.lower()}"
            if not (self.folder / name).is_file():
                atomic_write_bytes(self.folder / name, data if data is not None else src.read_bytes())
            refs[rel] = name
        return refs

    def read(self) -> Recovered | None:
        """The changes kept in the folder; None when there are none, or none that can be read whole.

        Undo and redo steps that cannot be read whole are left out (with the steps below them): the state itself
        is still offered."""
        try:
            state = json.loads((self.folder / STATE).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError):
            return None
        if not isinstance(state, dict) or state.get("format") != FORMAT or not isinstance(state.get("doc"), dict):
            return None
        drawings = self._files(state.get("drawings"))
        if drawings is None:
            return None  # never offer a state whose drawings are gone
        table = state.get("pairs") if isinstance(state.get("pairs"), list) else []
        undo, redo = self._steps(state.get("undo"), table), self._steps(state.get("redo"), table)
        saved_at = state.get("saved_at")
        return Recovered(float(saved_at) if isinstance(saved_at, (int, float)) else 0.0, state["doc"], drawings,
                         FileStamp.from_dict(state.get("base")), self.folder, tuple(undo), tuple(redo))  # fmt: skip

    def _files(self, refs: Any) -> dict[str, Path] | None:
        """Relative path -> file in the folder; None when one is missing."""
        refs = refs if isinstance(refs, dict) else {}
        files = {str(rel): self.folder / str(name) for rel, name in refs.items()}
        return None if any(not p.is_file() for p in files.values()) else files

    def _steps(self, raw: Any, table: list) -> list[Step]:
        """The steps of ``raw`` that read whole. Undo and redo both take their steps from the end of the list, so a
        broken one drops every step before it (they could not be reached past it)."""
        out: list[Step] = []
        for st in raw if isinstance(raw, list) else []:
            got = self._step(st, table)
            out = [] if got is None else [*out, got]
        return out

    def _step(self, st: Any, table: list) -> Step | None:
        if not isinstance(st, dict) or not isinstance(st.get("doc"), dict):
            return None
        files = self._files(st.get("drawings"))
        examples = st["doc"].get("examples")
        if files is None or not isinstance(examples, list):
            return None
        out = []
        for e in examples:
            ref = e.get("pairs") if isinstance(e, dict) else None
            if isinstance(ref, dict):
                n = ref.get("$pairs")
                if not isinstance(n, int) or not 0 <= n < len(table):
                    return None
                e = {**e, "pairs": table[n]}
            out.append(e)
        return {**st["doc"], "examples": out}, files

    def remove(self) -> None:
        """Delete the recovery folder (after a save, or when the user discards it)."""
        with contextlib.suppress(FileNotFoundError):
            (self.folder / STATE).unlink()  # first: a half-removed folder holds no state to offer
        shutil.rmtree(self.folder, ignore_errors=True)
        self._hashes.clear()
