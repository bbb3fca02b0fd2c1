"""First launch: the editor does its first real work once, in the background, before the animator asks for it.

The renderer, the line extraction, the correspondence stage and the warp are numba kernels compiled on
their first call (then cached on disk), which takes a minute or more on the very first run. The warm-up
runs the editor's own first requests on the shot being opened — a frame, the character's lines at the
first drawing frame, the traced correspondences and the preview there — so the kernels compile (and the
session's caches fill) while the page shows "preparing (first run only) … step i/n" and the terminal a
progress line, instead of a blank picture. On later runs each step takes a moment.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from collections.abc import Callable
from typing import Any

from drawover.errors import DrawoverError

from .session import Session

__all__ = ["SLOW_S", "Warmup", "terminal_reporter"]

SLOW_S = 0.5
"""A step that takes longer than this (seconds) is announced in the terminal and on the page."""


class Warmup:
    """The warm-up of one session: its steps, where it is, and a thread that runs them.

    Parameters
    ----------
    session : Session
    """

    def __init__(self, session: Session) -> None:
        self.session = session
        self.steps = self._steps()
        self.state = "idle"  # idle, running, done, failed
        self.index = 0  # steps finished
        self.error = ""
        self.started = self.finished = 0.0
        self._thread: threading.Thread | None = None

    def _steps(self) -> list[tuple[str, Callable[[], Any]]]:
        s = self.session
        first = s.shot.frame_indices[0]
        steps: list[tuple[str, Callable[[], Any]]] = [
            ("drawing the first frame", lambda: s.render_png(int(first))),
            ("drawing frames for playback", lambda: s.render_png(int(first), scale=0.5)),
        ]
        ex = next((e for e in s.doc["examples"] if s.drawing_file_exists(e["frame"])), None)
        frame = int(ex["frame"]) if ex is not None else int(first)
        steps.append(("finding the character's lines", lambda: s._example_frame(frame)))
        if ex is not None:
            steps.append(("tracing the lines between anchors", lambda: s.anchors_view(frame, curves=True)))
            steps.append(("bending the character to the drawing", lambda: s.preview_png(frame)))
        return steps

    def start(self, report: Callable[[str], None] | None = None) -> None:
        """Run the steps in a background thread; ``report`` gets a progress line per step (the terminal)."""
        self.state, self.started = "running", time.time()
        self._thread = threading.Thread(target=self._run, args=(report,), name="drawover-warmup", daemon=True)
        self._thread.start()

    def _run(self, report: Callable[[str], None] | None) -> None:
        n = len(self.steps)
        shown: list[int] = []

        def announce(i: int, label: str) -> None:
            if report and self.index == i and self.state == "running":
                shown.append(i)
                report(f"preparing (first run only) {_bar(i, n)} step {i + 1}/{n}: {label}…")

        try:
            for i, (label, step) in enumerate(self.steps):
                self.index = i
                # a step is announced once it takes a while: on later runs (kernels cached) nothing is printed
                timer = threading.Timer(SLOW_S, announce, (i, label))
                timer.daemon = True
                timer.start()
                try:
                    step()
                except DrawoverError:
                    pass  # the shot's own problem (no ink near an anchor, ...): the user is told when they look
                finally:
                    timer.cancel()
            self.index, self.state = n, "done"
        except Exception as e:  # noqa: BLE001 - the editor still works; the first request compiles instead
            traceback.print_exc()
            self.state, self.error = "failed", f"{type(e).__name__}: {e}"
        self.finished = time.time()
        if report and (shown or self.state == "failed"):
            report(f"ready ({self.finished - self.started:.0f} s)" if self.state == "done"
                   else f"preparing failed ({self.error}); the editor works, its first steps are slow")  # fmt: skip

    def wait(self, timeout: float | None = None) -> None:
        """Block until the warm-up ends (for tests and scripts)."""
        if self._thread is not None:
            self._thread.join(timeout)

    def status(self) -> dict[str, Any]:
        """``{"state", "step" (1-based, the one running), "steps", "label", "elapsed_s", "error"}``."""
        n = len(self.steps)
        i = min(self.index, n - 1) if n else 0
        end = self.finished or time.time()
        return {"state": self.state, "step": min(self.index + 1, n), "steps": n,
                "label": self.steps[i][0] if n and self.state == "running" else "",
                "elapsed_s": round(end - self.started, 1) if self.started else 0.0, "error": self.error}  # fmt: skip


def _bar(i: int, n: int, width: int = 20) -> str:
    k = round(width * i / max(1, n))
    return "[" + "#" * k + "-" * (width - k) + "]"


def terminal_reporter(stream=None) -> Callable[[str], None]:
    """Progress lines for a terminal: rewritten in place on a TTY, one per line otherwise."""
    out = stream or sys.stderr
    tty = getattr(out, "isatty", lambda: False)()

    def report(line: str) -> None:
        if tty:
            out.write("\r\033[K" + line + ("\n" if line.startswith(("ready", "preparing failed")) else ""))
        else:
            out.write(line + "\n")
        out.flush()

    return report
