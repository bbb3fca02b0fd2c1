"""Unsaved changes kept beside the shot, so that a crash, a kill or Ctrl+C loses nothing.

The recovery of ``NAME`` is the hidden folder ``.NAME.recovery/`` beside it (``.shot.json.recovery/`` for
``shot.json``)::

    .shot.json.recovery/
      state.json          the shot as the editor had it, when, and the shot file it was made from
      drawings/
        3f9a....png       each uploaded drawing that was not saved yet, named by its content's hash

Every file is written atomically, drawings first and ``state.json`` last, so the folder always holds one
whole state: the one before the write or the one after. A drawing file never changes once written (its
name is its hash); drawings no longer named by ``state.json`` are removed after it is written.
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
    """

    saved_at: float
    doc: dict[str, Any]
    drawings: dict[str, Path]
    base: FileStamp | None
    folder: Path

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

    def write(self, doc: dict[str, Any], pending: dict[str, Path], base: FileStamp | None) -> Path:
        """Keep ``doc`` and the uploads it uses; returns the folder.

        Parameters
        ----------
        doc : dict
            The shot document (relative paths).
        pending : dict
            Relative drawing path -> uploaded file, for the drawings of ``doc`` not beside the shot yet.
        base : FileStamp or None
            The shot file the changes were made on.
        """
        drawings_dir = self.folder / "drawings"
        drawings_dir.mkdir(parents=True, exist_ok=True)
        refs: dict[str, str] = {}
        for rel, src in pending.items():
            digest = self._hashes.get(src)
            data = None
            if digest is None:
                data = src.read_bytes()
                digest = self._hashes[src] = hashlib.sha256(data).hexdigest()[:32]
            name = f"drawings/{digest}{src.suffix.lower()}"
            if not (self.folder / name).is_file():
                atomic_write_bytes(self.folder / name, data if data is not None else src.read_bytes())
            refs[rel] = name
        state = {"format": FORMAT, "shot": str(self.shot_path), "saved_at": time.time(),
                 "saved_at_text": time.strftime("%Y-%m-%d %H:%M:%S"), "pid": os.getpid(),
                 "host": socket.gethostname(), "base": base.to_dict() if base is not None else None,
                 "drawings": refs, "doc": doc}  # fmt: skip
        atomic_write_text(self.folder / STATE, json.dumps(state, separators=(",", ":")))
        keep = {self.folder / n for n in refs.values()}
        for p in drawings_dir.iterdir():
            if p not in keep and not p.name.endswith(".part"):
                with contextlib.suppress(OSError):
                    p.unlink()
        return self.folder

    def read(self) -> Recovered | None:
        """The changes kept in the folder; None when there are none, or none that can be read whole."""
        try:
            state = json.loads((self.folder / STATE).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError):
            return None
        if not isinstance(state, dict) or state.get("format") != FORMAT or not isinstance(state.get("doc"), dict):
            return None
        refs = state.get("drawings") if isinstance(state.get("drawings"), dict) else {}
        drawings = {str(rel): self.folder / str(name) for rel, name in refs.items()}
        if any(not p.is_file() for p in drawings.values()):
            return None  # never offer a state whose drawings are gone
        saved_at = state.get("saved_at")
        return Recovered(float(saved_at) if isinstance(saved_at, (int, float)) else 0.0, state["doc"], drawings,
                         FileStamp.from_dict(state.get("base")), self.folder)  # fmt: skip

    def remove(self) -> None:
        """Delete the recovery folder (after a save, or when the user discards it)."""
        with contextlib.suppress(FileNotFoundError):
            (self.folder / STATE).unlink()  # first: a half-removed folder holds no state to offer
        shutil.rmtree(self.folder, ignore_errors=True)
        self._hashes.clear()
