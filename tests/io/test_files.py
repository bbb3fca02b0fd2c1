"""Atomic writes (:mod:`drawover.io.files`): all or nothing, and no litter from an interrupted save; output folders
replaced as a whole (:func:`~drawover.io.files.output_set`)."""

from __future__ import annotations

import hashlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drawover.errors import BadFileError
from drawover.io import files
from drawover.io.files import STALE_PART_SECONDS, OutputKind, atomic_write_text, output_set


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "shot.json"
    path.write_text("old")

    def broken_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError):
        atomic_write_text(path, "new")
    assert path.read_text() == "old"
    assert not list(tmp_path.glob(".*.part"))


def test_a_killed_save_s_temporary_is_removed_by_the_next_save(tmp_path):
    path = tmp_path / "shot.json"
    stale = tmp_path / ".shot.json.abc123.part"  # what a process killed mid-save leaves
    stale.write_text("half")
    old = time.time() - STALE_PART_SECONDS - 5
    os.utime(stale, (old, old))
    fresh = tmp_path / ".shot.json.def456.part"  # maybe another save in progress: keep it
    fresh.write_text("in progress")
    other = tmp_path / ".notes.txt.zzz.part"  # another file's temporary: not ours to touch
    other.write_text("x")
    os.utime(other, (old, old))
    atomic_write_text(path, "new")
    assert path.read_text() == "new"
    assert not stale.exists()
    assert fresh.exists() and other.exists()


KIND = OutputKind("drawover test", "manifest.json", "drawover.test/1", re.compile(r"out\.bin"))


def _write_set(folder: Path, n_frames: int, tag: str) -> None:
    (folder / "frames").mkdir()
    for f in range(n_frames):
        (folder / "frames" / f"{f:04d}.png").write_text(f"{tag} {f}")
    (folder / "out.bin").write_text(tag)
    (folder / "manifest.json").write_text('{"format": "drawover.test/1"}')


def _hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}  # fmt: skip


def _beside(out: Path) -> list[str]:
    """What output_set may leave beside ``out``: its ``.NAME.partial-``/``.previous-`` folders."""
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()  # reaped: the PID is free (and not reused this soon)
    return p.pid


def test_a_set_replaces_the_whole_folder_and_an_earlier_longer_run_leaves_no_frame(tmp_path):
    out = tmp_path / "out"
    with output_set(out, KIND) as new:
        assert new.parent == tmp_path and new.name.startswith(".out.partial-") and not out.exists()
        _write_set(new, 10, "long")
    with output_set(out, KIND) as new:
        _write_set(new, 3, "short")
        assert len(list((out / "frames").iterdir())) == 10  # the previous set stays until the swap
    assert sorted(p.name for p in (out / "frames").iterdir()) == ["0000.png", "0001.png", "0002.png"]
    assert (out / "out.bin").read_text() == "short"
    assert _beside(out) == []


@pytest.mark.parametrize("error", [RuntimeError("solver failed"), KeyboardInterrupt()])
def test_a_failed_or_interrupted_body_leaves_the_previous_set_untouched(tmp_path, error):
    out = tmp_path / "out"
    with output_set(out, KIND) as new:
        _write_set(new, 4, "first")
    before = _hashes(out)
    with pytest.raises(type(error)):
        with output_set(out, KIND) as new:
            _write_set(new, 2, "second")
            raise error
    assert _hashes(out) == before and _beside(out) == []


def test_a_folder_with_the_user_s_files_is_refused_and_left_as_it_was(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    _write_set(out, 2, "earlier")  # an earlier output: accepted (the negative control)
    with output_set(out, KIND) as new:
        _write_set(new, 2, "again")
    (out / "notes.txt").write_text("mine")  # the user added a file to it
    (out / "frames" / "0001.png").write_text("again 1")
    before = _hashes(out)
    for where, needle in ((out / "notes.txt", "notes.txt is not one of its outputs"), (None, "no manifest.json")):
        if where is None:
            (out / "notes.txt").unlink()
            (out / "manifest.json").unlink()
            before = _hashes(out)
        with pytest.raises(BadFileError, match=re.escape(needle)) as e:
            with output_set(out, KIND):
                pytest.fail("the body must not run")
        assert str(out) in str(e.value) and "nothing was changed" in str(e.value)
        assert _hashes(out) == before and _beside(out) == []


def test_a_file_added_during_the_run_stops_the_swap(tmp_path):
    out = tmp_path / "out"
    with output_set(out, KIND) as new:
        _write_set(new, 2, "first")
    with pytest.raises(BadFileError, match="notes.txt"):
        with output_set(out, KIND) as new:
            _write_set(new, 2, "second")
            (out / "notes.txt").write_text("dropped in while it ran")
    assert (out / "notes.txt").read_text() == "dropped in while it ran" and (out / "out.bin").read_text() == "first"
    assert _beside(out) == []


def test_unusable_output_folders_are_refused_before_anything_is_written(tmp_path, monkeypatch):
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    cases = [("", "is not a folder name"), ("   ", "is not a folder name"), (a_file, "is a file, not a folder"),
             (a_file / "sub", "is a file, not a folder"), ("/", "root of the file system")]  # fmt: skip
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: Path(p) != locked and real_access(p, mode))
    cases += [(locked, "is not writable"), (locked / "new", "is not writable")]
    for out, needle in cases:
        with pytest.raises(BadFileError, match=re.escape(needle)):
            with output_set(out, KIND):
                pytest.fail("the body must not run")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["locked", "taken"] and not any(locked.iterdir())


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write to any folder, so permissions cannot refuse it")
def test_a_read_only_folder_is_refused(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        with pytest.raises(BadFileError, match="is not writable"):
            with output_set(locked / "out", KIND):
                pytest.fail("the body must not run")
    finally:
        locked.chmod(0o755)


def test_sets_of_killed_runs_are_removed_and_those_of_running_ones_kept(tmp_path):
    out = tmp_path / "out"
    dead, alive = _dead_pid(), os.getppid()
    stale = tmp_path / f".out.partial-{dead}-0123abcd"
    running = tmp_path / f".out.partial-{alive}-89abcdef"
    other = tmp_path / f".other.partial-{dead}-0123abcd"  # another folder's: not ours to touch
    for d in (stale, running, other):
        d.mkdir()
        _write_set(d, 1, "x")
    with output_set(out, KIND) as new:
        _write_set(new, 1, "now")
    assert not stale.exists() and running.is_dir() and other.is_dir() and _beside(out) == [running.name]


def test_a_kill_between_the_two_renames_is_undone_by_the_next_run(tmp_path):
    out = tmp_path / "out"
    previous = tmp_path / f".out.previous-{_dead_pid()}-0123abcd"  # out renamed aside, then SIGKILL
    previous.mkdir()
    _write_set(previous, 3, "previous")
    expected = _hashes(previous)
    with pytest.raises(RuntimeError):
        with output_set(out, KIND):
            assert _hashes(out) == expected  # put back as it was before anything else happens
            raise RuntimeError("this run fails too")
    assert _hashes(out) == expected and _beside(out) == []


def test_sigterm_during_the_swap_waits_until_it_is_done(tmp_path):
    got = []
    before = signal.signal(signal.SIGTERM, lambda signum, frame: got.append(signum))
    try:
        with files._signals_held():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
            assert got == []  # held off
        assert got == [signal.SIGTERM]  # and delivered after the block
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        assert got == [signal.SIGTERM] * 2  # the handler is back
    finally:
        signal.signal(signal.SIGTERM, before)


def test_an_earlier_output_with_an_older_drawover_s_temporaries_is_accepted_a_symbolic_link_is_not(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    _write_set(out, 2, "old")
    (out / ".out.bin.k2j3h4.part").write_text("half")  # what a killed older drawover left inside
    (out / "frames" / ".0001.png.x7y8.part").write_text("half")
    with output_set(out, KIND) as new:
        assert files.in_progress(out) == new  # where the editor can read its progress
        _write_set(new, 1, "new")
    assert files.in_progress(out) is None and _hashes(out) == {
        "frames/0000.png": hashlib.sha256(b"new 0").hexdigest(), "manifest.json": _hashes(out)["manifest.json"],
        "out.bin": hashlib.sha256(b"new").hexdigest()}  # fmt: skip
    (out / "out.bin").unlink()
    (out / "out.bin").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(BadFileError, match="out.bin is a symbolic link"):
        with output_set(out, KIND):
            pytest.fail("the body must not run")
