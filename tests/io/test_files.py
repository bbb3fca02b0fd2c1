"""Atomic writes (:mod:`drawover.io.files`): all or nothing, and no litter from an interrupted save."""

from __future__ import annotations

import os
import time

import pytest

from drawover.io.files import STALE_PART_SECONDS, atomic_write_text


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
