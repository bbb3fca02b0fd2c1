"""Where uploaded drawings wait for Save: a temporary folder of this process, never left behind.

The folder is in the system's temporary folder, named ``drawover-editor-PID-*`` after the editor's process.
It is removed when the session closes (and, failing that, when the interpreter exits); one left by an editor
that was killed (its process is gone) is removed when the next editor starts. Its files are copies only:
what the autosave keeps of unsaved uploads is in the shot's recovery folder (:mod:`~drawover.editor.recovery`).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
import time
from pathlib import Path

from .errors import EditorError

__all__ = ["PREFIX", "PendingFolder", "remove_stale_folders"]

PREFIX = "drawover-editor-"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True  # another user's process (or not a pid we can ask about): not ours to judge
    return True


def remove_stale_folders(root: str | Path | None = None, prefix: str = PREFIX) -> int:
    """Remove the folders ``{prefix}{pid}-*`` of processes that are gone, in ``root`` (the temporary folder).

    Only folders of this user are touched. Returns how many were removed.
    """
    root = Path(root or tempfile.gettempdir())
    name = re.compile(rf"^{re.escape(prefix)}(\d+)-")
    removed = 0
    with contextlib.suppress(OSError):
        for p in root.iterdir():
            m = name.match(p.name)
            with contextlib.suppress(OSError):
                if m and p.is_dir() and p.stat().st_uid == os.getuid() and not _alive(int(m.group(1))):
                    shutil.rmtree(p)
                    removed += 1
    return removed


class PendingFolder:
    """This process's folder of uploads waiting for Save (see the module notes)."""

    def __init__(self) -> None:
        remove_stale_folders()
        self._dir = tempfile.TemporaryDirectory(prefix=f"{PREFIX}{os.getpid()}-")
        self.path = Path(self._dir.name)
        self._count = 0

    def write(self, data: bytes, suffix: str) -> Path:
        """A new file of ``data`` in the folder; :class:`EditorError` 507 when it cannot be written (disk full)."""
        self._count += 1
        tmp = self.path / f"{self._count}_{time.monotonic_ns()}{suffix}"
        try:
            tmp.write_bytes(data)
        except OSError as e:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise EditorError(507, f"could not keep the upload in {self.path} ({e.strerror}); nothing changed: "
                                   "free some disk space and load the drawing again") from None  # fmt: skip
        return tmp

    def cleanup(self) -> None:
        """Remove the folder and what it holds."""
        self._dir.cleanup()
