"""Files changed on disk behind the editor's back: the shot file, and drawings saved again in a paint program.

The shot file's identity is its size, modification time and SHA-256: a touch that leaves the bytes as they
were is not a change. Drawings are told apart by size and modification time only (what the session's ink
caches are keyed by), so a drawing saved again is a change even when a paint program writes the same
pixels.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path

__all__ = ["FileStamp", "DiskWatch", "file_stamp"]


@dataclasses.dataclass(frozen=True)
class FileStamp:
    """What a file was when last looked at."""

    size: int
    mtime_ns: int
    sha256: str

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (kept in the recovery file)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: object) -> FileStamp | None:
        """Parse :meth:`to_dict`'s form; None for anything else."""
        try:
            return cls(int(d["size"]), int(d["mtime_ns"]), str(d["sha256"]))  # type: ignore[index]
        except (KeyError, TypeError, ValueError):
            return None


def file_stamp(path: str | Path) -> FileStamp | None:
    """The stamp of ``path`` now; None when there is no such file."""
    try:
        st = os.stat(path)
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        return None
    return FileStamp(st.st_size, st.st_mtime_ns, h.hexdigest())


def _stat_key(path: Path) -> tuple[int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_size, st.st_mtime_ns)


class DiskWatch:
    """Tells whether the shot file and the drawings on disk changed since the editor last read or wrote them.

    Parameters
    ----------
    shot_path : pathlib.Path
    """

    def __init__(self, shot_path: Path) -> None:
        self.shot_path = shot_path
        self.known: FileStamp | None = file_stamp(shot_path)
        self._drawings: dict[Path, tuple[int, int] | None] = {}

    def mark_shot(self) -> None:
        """The shot file as it is now is the editor's own (just opened, saved or re-read)."""
        self.known = file_stamp(self.shot_path)

    def shot_changed(self) -> bool:
        """True when the shot file's bytes differ from :attr:`known` (or it appeared or vanished)."""
        now = _stat_key(self.shot_path)
        if self.known is None:
            return now is not None
        if now == (self.known.size, self.known.mtime_ns):
            return False
        stamp = file_stamp(self.shot_path)
        if stamp is not None and stamp.sha256 == self.known.sha256:
            self.known = stamp  # touched, not changed
            return False
        return True

    def mark_drawings(self, paths: list[Path]) -> None:
        """The drawings at ``paths`` as they are now are known (after opening, saving or re-reading)."""
        self._drawings = {p: _stat_key(p) for p in paths}

    def changed_drawings(self, paths: list[Path]) -> list[Path]:
        """Those of ``paths`` whose file changed since last seen, and remember them as they are now.

        A path not seen before is remembered, not reported (it was just made, or an undo brought it back).
        """
        changed = []
        for p in paths:
            now = _stat_key(p)
            if p in self._drawings and self._drawings[p] != now and now is not None:
                changed.append(p)
            self._drawings[p] = now
        return changed
