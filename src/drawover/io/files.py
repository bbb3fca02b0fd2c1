"""Atomic writes: nothing the user made is ever left half-written, and a folder of outputs appears as a set.

:func:`atomic_path` and friends replace one file in one rename; :func:`output_set` replaces a whole output
folder in one swap (see its notes on which folders it accepts).
"""

from __future__ import annotations

import contextlib
import glob
import itertools
import json
import os
import re
import secrets
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from drawover.errors import file_error


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` in one rename.

    If the body raises, the temporary file is removed and ``path`` is untouched. Temporaries of ``path`` that a
    killed process left behind (hidden ``.NAME.*.part`` files older than :data:`STALE_PART_SECONDS`) are removed
    first; younger ones may belong to a save still in progress and are left alone.
    """
    path = Path(path)
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise file_error(
            folder, f"cannot create the output folder ({e.strerror})", "choose a writable folder"
        ) from None
    _remove_stale_parts(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=folder)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; outputs get the user's usual mode
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise


STALE_PART_SECONDS = 600.0


def _remove_stale_parts(path: Path) -> None:
    """Delete ``.NAME.*.part`` beside ``path`` not modified for :data:`STALE_PART_SECONDS` (best effort)."""
    now = time.time()
    with contextlib.suppress(OSError):
        for part in path.parent.glob(f".{path.name}.*.part"):
            with contextlib.suppress(OSError):
                if now - part.stat().st_mtime > STALE_PART_SECONDS:
                    part.unlink()


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()  # read once: os.umask is process-wide


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file + rename)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


# --- output folders written as a set -------------------------------------------------------------------------------

_FRAME_NAME = re.compile(r"\d{4,}\.png")
_PART_NAME = re.compile(r"\..+\.part")  # an atomic_path temporary an older drawover left behind
_SIBLING = re.compile(r"\.(?P<name>.+)\.(?P<kind>partial|previous)-(?P<pid>\d+)-[0-9a-f]{8}")
MANIFEST_MAX_BYTES = 256 * 2**20
"""A manifest larger than this is not drawover's (and is not read)."""


@dataclass(frozen=True)
class OutputKind:
    """What a folder of one command's outputs holds, to tell an earlier output from a folder of the user's.

    Parameters
    ----------
    command : str
        ``"drawover stylize"``: named in messages.
    manifest : str
        The JSON file the command writes last, e.g. ``"report.json"``.
    format : str
        Its ``"format"`` field, e.g. ``"drawover.report/1"``.
    names : re.Pattern
        Every other top-level file the command writes.
    folders : tuple of str
        Subfolders it writes; they hold only numbered frames ``NNNN.png``.
    """

    command: str
    manifest: str
    format: str
    names: re.Pattern
    folders: tuple[str, ...] = ("frames",)

    def foreign(self, folder: Path) -> str | None:
        """``None`` if ``folder`` holds nothing but an earlier output of this kind, else what does not belong."""
        if not self._manifest_ok(folder / self.manifest):
            some = [p.name for p in itertools.islice(folder.iterdir(), 4)]
            held = ", ".join(some[:3]) + (", ..." if len(some) > 3 else "")
            return f"it holds {held} and no {self.manifest} of {self.format}"
        for entry in folder.iterdir():
            name = entry.name
            if entry.is_symlink():
                return f"{name} is a symbolic link"
            if name in self.folders and entry.is_dir():
                odd = next((p.name for p in entry.iterdir() if not self._frame_ok(p)), None)
                if odd is not None:
                    return f"{name}/{odd} is not a numbered frame"
            elif not (entry.is_file() and (name == self.manifest or self._named(name))):
                return f"{name} is not one of its outputs"
        return None

    def _manifest_ok(self, path: Path) -> bool:
        try:
            if not path.is_file() or path.is_symlink() or path.stat().st_size > MANIFEST_MAX_BYTES:
                return False
            data = json.loads(path.read_bytes())
        except (OSError, ValueError, RecursionError):
            return False
        return isinstance(data, dict) and data.get("format") == self.format

    def _named(self, name: str) -> bool:
        return bool(self.names.fullmatch(name) or _PART_NAME.fullmatch(name))

    @staticmethod
    def _frame_ok(p: Path) -> bool:
        ok_name = _FRAME_NAME.fullmatch(p.name) or _PART_NAME.fullmatch(p.name)
        return bool(ok_name) and p.is_file() and not p.is_symlink()


def check_output_folder(out: str | Path, kind: OutputKind) -> Path:
    """Refuse an output folder that cannot take ``kind``'s outputs; return it absolute, symbolic links resolved.

    Refused with a :class:`~drawover.errors.BadFileError`: an empty path (``""`` would mean the current
    folder), an existing file, a folder (or the nearest existing folder above it) without write permission,
    and a folder that holds anything but an earlier output of ``kind`` (see :meth:`OutputKind.foreign`):
    the swap replaces the whole folder, so it must be drawover's alone.
    """
    if isinstance(out, str) and not out.strip():
        raise file_error(repr(out), "is not a folder name", "give --out a folder, e.g. --out out")
    path = Path(os.path.abspath(Path(out).expanduser())).resolve()
    if path.parent == path:
        raise file_error(path, "is the root of the file system", "give --out a folder of its own")
    fix = f"give --out a new or empty folder, or one an earlier {kind.command} wrote"
    if path.exists() and not path.is_dir():
        raise file_error(path, "is a file, not a folder", fix)
    above = path.parent
    while not above.exists():
        above = above.parent
    if not above.is_dir():
        raise file_error(above, "is a file, not a folder", fix)
    for folder in (path, above) if path.exists() else (above,):
        if not os.access(folder, os.W_OK | os.X_OK):
            raise file_error(folder, "is not writable (no permission)", fix)
    if path.is_dir() and any(path.iterdir()) and (why := kind.foreign(path)):
        raise file_error(path, f"holds files {kind.command} did not write ({why}); nothing was changed", fix)
    return path


@contextlib.contextmanager
def output_set(out: str | Path, kind: OutputKind) -> Iterator[Path]:
    """Yield an empty folder beside ``out``; on success it replaces ``out`` as a whole.

    The outputs are written into ``.NAME.partial-PID-XXXXXXXX`` in ``out``'s parent (the same file system);
    at the end ``out`` is renamed aside to ``.NAME.previous-PID-XXXXXXXX``, the new folder renamed to
    ``out`` and the previous one deleted, with SIGINT/SIGTERM held off for those steps. So ``out`` holds the
    previous complete set or the new one, never a mix, and no frame of an earlier, longer run survives.

    Because the whole folder is replaced, ``out`` must be empty, missing, or an earlier output of ``kind``
    (:func:`check_output_folder`, checked before and again just before the swap); files the user put there
    are never deleted: such a folder is refused instead. If the body raises (a bad shot, Ctrl-C, SIGTERM
    turned into an exception) the new folder is deleted and ``out`` is untouched. A process killed outright
    (SIGKILL, power loss) leaves its ``.partial-``/``.previous-`` folder; the next ``output_set`` for ``out``
    deletes those whose process no longer runs, and puts a ``.previous-`` folder back as ``out`` when ``out``
    is missing (a kill between the two renames). The process check is by PID on this computer.
    """
    path = check_output_folder(out, kind)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale_sets(path)
        new = _sibling(path, "partial")
        new.mkdir()
    except OSError as e:
        raise file_error(path, f"cannot create the output folder ({e.strerror})", "choose a writable folder") from None
    try:
        yield new
        check_output_folder(path, kind)  # the user may have added files to it meanwhile
        _swap_in(new, path)
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)
        raise


def in_progress(out: str | Path) -> Path | None:
    """The folder an :func:`output_set` of this process is writing for ``out`` (None if none): to show progress."""
    path = Path(os.path.abspath(Path(out).expanduser())).resolve()
    return next(iter(sorted(path.parent.glob(f".{glob.escape(path.name)}.partial-{os.getpid()}-*"))), None)


def _sibling(out: Path, kind: str) -> Path:
    return out.parent / f".{out.name}.{kind}-{os.getpid()}-{secrets.token_hex(4)}"


def _swap_in(new: Path, out: Path) -> None:
    """Rename ``out`` aside, ``new`` to ``out``, delete the old one; SIGINT/SIGTERM wait until it is done."""
    with _signals_held():
        old = None
        if os.path.lexists(out):
            old = _sibling(out, "previous")
            os.rename(out, old)
        try:
            os.rename(new, out)
        except BaseException:
            if old is not None:
                os.rename(old, out)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _remove_stale_sets(out: Path) -> None:
    """Delete ``.NAME.partial-*``/``.previous-*`` of ``out`` whose process is gone; restore a lone previous set."""
    found = []
    for p in out.parent.glob(f".{glob.escape(out.name)}.*-*-*"):
        m = _SIBLING.fullmatch(p.name)
        if m and m["name"] == out.name and p.is_dir() and not p.is_symlink() and not _running(int(m["pid"])):
            with contextlib.suppress(OSError):
                found.append((-p.stat().st_mtime, m["kind"], p))
    for _, kind, p in sorted(found):  # newest first
        if kind == "previous" and not os.path.lexists(out):
            os.rename(p, out)  # killed between the swap's two renames: the previous set is the complete one
        else:
            shutil.rmtree(p, ignore_errors=True)


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists (this process counts: its own sets may be in progress in a thread)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except PermissionError:  # another user's process
        return True
    except (ProcessLookupError, OverflowError):  # OverflowError: no PID is that large
        return False
    return True


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM off for the block, then deliver them (main thread only: elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    before = {s: signal.signal(s, lambda signum, frame: pending.append(signum)) for s in held}
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        for s in pending:
            signal.raise_signal(s)
