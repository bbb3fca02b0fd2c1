"""The export's progress follows the run into the folder it writes beside the output (issue 14's output set)."""

from __future__ import annotations

import os
import time

from drawover.editor.export import ExportJob


def test_progress_counts_the_frames_in_the_folder_being_written(tmp_path):
    out = tmp_path / "shot_export"
    job = ExportJob(tmp_path / "shot.json", out, n_frames=4)
    job.state, job.started = "running", time.time()  # as start() leaves it, without running a real export
    assert job.status()["progress"] == 0.05  # nothing written yet
    partial = tmp_path / f".shot_export.partial-{os.getpid()}-abcd1234"
    (partial / "frames").mkdir(parents=True)
    (partial / "stylized.glb").write_bytes(b"glTF")
    assert job.status()["message"] == "wrote stylized.glb; rendering frames"
    for i in range(2):
        (partial / "frames" / f"{i:04d}.png").write_bytes(b"")
    st = job.status()
    assert st["message"] == "rendering frame 2 of 4" and abs(st["progress"] - (0.15 + 0.8 * 0.5)) < 1e-9
    # another process's folder for the same output is not ours
    other = tmp_path / ".shot_export.partial-1-ffff0000"
    (other / "frames").mkdir(parents=True)
    partial.rename(tmp_path / "gone")
    assert job.status()["progress"] == 0.05
