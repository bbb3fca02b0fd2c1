"""One editor per shot: a lock file beside the shot that says who has it open.

The lock is ``.NAME.lock`` beside ``NAME`` (``.shot.json.lock`` for ``shot.json``), a small JSON file with the
process id, host, port and start time of the editor that holds it. It is created with ``O_CREAT | O_EXCL``, so
of two editors started at once exactly one gets it. A lock whose editor is gone is *stale* and is taken over:

- on the same computer, when its process no longer runs, or its process id now belongs to another program
  (the process's start time differs), or it names this process but no live :class:`ShotLock` here holds it;
- from another computer (a shared folder), when it has not been refreshed for :data:`OTHER_HOST_STALE_S`
  (the holder refreshes it with :meth:`ShotLock.refresh`);
- when it cannot be read and is older than a few seconds (a lock being written is read as empty for a moment).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import socket
import threading
import time
import uuid
from pathlib import Path

__all__ = ["LockHolder", "ShotLock", "lock_path", "OTHER_HOST_STALE_S"]

FORMAT = "drawover.editor-lock/1"
OTHER_HOST_STALE_S = 600.0
"""A lock from another computer not refreshed for this long (seconds) is stale."""

_UNREADABLE_STALE_S = 5.0
_HELD: set[str] = set()  # tokens of the locks this process holds now


def lock_path(shot_path: str | Path) -> Path:
    """The lock file of the shot at ``shot_path`` (``.NAME.lock`` in the same folder)."""
    p = Path(shot_path)
    return p.with_name(f".{p.name}.lock")


def _process_start(pid: int) -> str | None:
    """The start time of process ``pid`` as the kernel counts it (Linux ``/proc``), or None where unknown."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[-1].split()
    return fields[19] if len(fields) > 19 else None


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: it runs
        return True
    except OSError:
        return False
    return True


@dataclasses.dataclass(frozen=True)
class LockHolder:
    """Who holds a shot's lock, as its lock file says."""

    pid: int
    host: str
    port: int | None
    started: float
    token: str
    process_start: str | None = None

    def describe(self) -> str:
        """``the editor at http://127.0.0.1:8765/ (process 1234, since 14:03)`` and the like."""
        since = time.strftime("%H:%M", time.localtime(self.started))
        where = "" if self.host == socket.gethostname() else f" on {self.host}"
        url = f"the editor at http://127.0.0.1:{self.port}/" if self.port else "another editor"
        if not self.pid:  # its lock file is being written or cannot be read
            return f"{url} (starting, since {since})"
        return f"{url} (process {self.pid}{where}, since {since})"

    def to_json(self) -> str:
        """The lock file's text."""
        d = {"format": FORMAT, **dataclasses.asdict(self)}
        d["started_text"] = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(self.started))
        return json.dumps(d, indent=1) + "\n"

    @classmethod
    def from_json(cls, text: str) -> LockHolder | None:
        """Parse a lock file's text; None when it is not one."""
        try:
            d = json.loads(text)
            port = d.get("port")
            return cls(int(d["pid"]), str(d["host"]), int(port) if port else None, float(d["started"]),
                       str(d["token"]), d.get("process_start"))  # fmt: skip
        except (ValueError, KeyError, TypeError, AttributeError):
            return None


class ShotLock:
    """The lock of one shot file, held by this process or not.

    Parameters
    ----------
    shot_path : str or pathlib.Path
        The shot file (it need not exist yet).
    """

    def __init__(self, shot_path: str | Path) -> None:
        self.path = lock_path(Path(os.path.abspath(shot_path)))
        self.mine: LockHolder | None = None
        self._guard = threading.Lock()  # two requests of one editor asking at once

    @property
    def held(self) -> bool:
        """True while this object holds the lock."""
        return self.mine is not None

    def read(self) -> LockHolder | None:
        """The holder the lock file names, or None when there is no (readable) lock file."""
        try:
            return LockHolder.from_json(self.path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError):
            return None

    def acquire(self, port: int | None = None) -> LockHolder | None:
        """Take the lock if it is free or stale.

        Returns
        -------
        LockHolder or None
            None when this object holds the lock now; otherwise the live editor that holds it.

        Raises
        ------
        OSError
            When the lock file cannot be made (a folder that cannot be written).
        """
        with self._guard:
            return self._acquire(port)

    def _acquire(self, port: int | None) -> LockHolder | None:
        if self.mine is not None:
            return None
        me = LockHolder(os.getpid(), socket.gethostname(), port, time.time(), uuid.uuid4().hex,
                        _process_start(os.getpid()))  # fmt: skip
        for _ in range(3):  # a stale lock taken away, then a race with another editor for the free one
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                other = self.read()
                if not self._stale(other):
                    return other or self._unknown()  # a lock being written (or unreadable) still holds
                self._break(other)
                continue
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(me.to_json())
            self.mine = me
            _HELD.add(me.token)
            return None
        return self.read() or self._unknown()

    def _unknown(self) -> LockHolder:
        """The holder of a lock file that cannot be read yet (another editor is writing it): an editor unknown."""
        try:
            since = self.path.stat().st_mtime
        except OSError:
            since = time.time()
        return LockHolder(0, socket.gethostname(), None, since, "")

    def set_port(self, port: int) -> None:
        """Write the port the editor listens on into the lock (shown to a second editor)."""
        if self.mine is None or not self.still_held():
            return
        self.mine = dataclasses.replace(self.mine, port=port)
        # replaced in one rename (readers see the old or the new text); not synced: it is no work of the user's
        tmp = self.path.with_name(f"{self.path.name}.{self.mine.token}.tmp")
        tmp.write_text(self.mine.to_json(), encoding="utf-8")
        os.replace(tmp, self.path)

    def still_held(self) -> bool:
        """True when the lock file is still this object's (nobody removed or took it)."""
        other = self.read()
        return self.mine is not None and other is not None and other.token == self.mine.token

    def refresh(self) -> None:
        """Touch the lock file, so an editor on another computer sees that this one still runs."""
        if self.mine is not None:
            with contextlib.suppress(OSError):
                os.utime(self.path)

    def release(self) -> None:
        """Remove the lock file if it is still this object's."""
        if self.mine is None:
            return
        if self.still_held():
            with contextlib.suppress(OSError):
                self.path.unlink()
        _HELD.discard(self.mine.token)
        self.mine = None

    def _stale(self, other: LockHolder | None) -> bool:
        try:
            age = time.time() - self.path.stat().st_mtime
        except FileNotFoundError:
            return True  # gone meanwhile: free
        except OSError:
            return False
        if other is None:
            return age > _UNREADABLE_STALE_S
        if other.host != socket.gethostname():
            return age > OTHER_HOST_STALE_S
        if other.pid == os.getpid():
            return other.token not in _HELD
        if not _running(other.pid):
            return True
        start = _process_start(other.pid)
        return other.process_start is not None and start is not None and start != other.process_start

    def _break(self, stale: LockHolder | None) -> None:
        """Move a stale lock out of the way; put it back if another editor's fresh lock was moved instead."""
        aside = self.path.with_name(f"{self.path.name}.{uuid.uuid4().hex}.stale")
        try:
            os.rename(self.path, aside)
        except OSError:
            return  # gone already
        try:
            moved = LockHolder.from_json(aside.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError):
            moved = None
        if stale is not None and (moved is None or moved.token != stale.token):
            with contextlib.suppress(OSError):
                os.link(aside, self.path)  # fails if yet another lock was made: that one stands
        with contextlib.suppress(OSError):
            aside.unlink()
