"""Export from the editor: :func:`drawover.stylize.run.run_shot` in a background thread, with progress.

``run_shot`` reads the shot file, so the editor saves first. Progress is read off what ``run_shot``
writes into the output folder (the stylized glTF first, then one PNG per frame, then the video), so the
library needs no callback for it.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from drawover.errors import DrawoverError
from drawover.io.files import in_progress

__all__ = ["EXPORT_FILES", "ExportJob"]

EXPORT_FILES = ("stylized.glb", "preview.mp4", "report.json")
"""The export outputs the editor offers for download."""


class ExportJob:
    """One export at a time for a shot.

    Parameters
    ----------
    shot_path : pathlib.Path
        The (saved) shot file.
    out_dir : pathlib.Path
        Where ``run_shot`` writes.
    n_frames : int
        Frames of the shot (for the progress fraction).
    """

    def __init__(self, shot_path: Path, out_dir: Path, n_frames: int) -> None:
        self.shot_path = shot_path
        self.out_dir = out_dir
        self.n_frames = max(1, n_frames)
        self.state = "idle"
        self.message = ""
        self.started = 0.0
        self.finished = 0.0
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._on_result: Callable | None = None

    def start(self, on_result: Callable | None = None) -> None:
        """Start exporting; :class:`RuntimeError` if an export is already running.

        ``on_result`` is called with the pipeline's :class:`~drawover.stylize.pipeline.StylizeResult` when the
        export succeeds (the editor keeps it, so its stylized frames need no second solve).
        """
        with self._lock:
            if self.state == "running":
                raise RuntimeError("an export is already running")
            self._on_result = on_result  # after the check: a refused second start keeps the first one's
            self.state, self.message, self.started, self.finished = "running", "solving the drawings", time.time(), 0.0
            self._thread = threading.Thread(target=self._run, name="drawover-export", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        from drawover.stylize.run import run_shot

        try:
            outputs = run_shot(self.shot_path, self.out_dir, progress=False)
            if self._on_result is not None:
                self._on_result(outputs.result)
        except DrawoverError as e:
            self.state, self.message = "failed", str(e)
        except Exception as e:  # noqa: BLE001 - reported to the user, and printed for the log
            traceback.print_exc()
            self.state, self.message = "failed", f"export failed: {type(e).__name__}: {e}"
        else:
            self.state, self.message = "done", f"exported to {self.out_dir}"
        self.finished = time.time()

    def wait(self, timeout: float | None = None) -> None:
        """Block until the running export ends (for tests and scripts)."""
        if self._thread is not None:
            self._thread.join(timeout)

    def _fresh(self, p: Path) -> bool:
        try:
            return p.stat().st_mtime >= self.started - 1.0
        except OSError:
            return False

    def status(self) -> dict[str, Any]:
        """``{"state", "message", "progress" (0..1), "elapsed_s", "files"}``."""
        progress = 0.0
        message = self.message
        if self.state == "running":
            writing = in_progress(self.out_dir) or self.out_dir  # the run writes beside the folder, then swaps
            frames = writing / "frames"
            done = 0
            if frames.is_dir():
                done = sum(1 for p in frames.glob("*.png") if self._fresh(p))
            if done:
                progress = 0.15 + 0.8 * min(1.0, done / self.n_frames)
                message = f"rendering frame {done} of {self.n_frames}"
                if done >= self.n_frames:
                    message = "writing preview.mp4"
            elif self._fresh(writing / "stylized.glb"):
                progress, message = 0.15, "wrote stylized.glb; rendering frames"
            else:
                progress = 0.05
        elif self.state == "done":
            progress = 1.0
        files = [n for n in EXPORT_FILES if self.state == "done" and (self.out_dir / n).is_file()]
        end = self.finished or time.time()
        return {
            "state": self.state,
            "message": message,
            "progress": round(progress, 3),
            "elapsed_s": round(end - self.started, 1) if self.started else 0.0,
            "files": files,
            "folder": str(self.out_dir),
        }
