"""Ctrl-C and SIGTERM during a command that writes an output set: one line, the half-written folder deleted."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

__all__ = ["stop_cleanly"]


@contextlib.contextmanager
def stop_cleanly() -> Iterator[None]:
    """Turn SIGTERM and SIGINT into exceptions for the block, so a half-written output folder is deleted on the way out.

    Raised inside compiled code the exception may come out as another one (numba's ``SystemError``), so any
    exception after such a signal counts as the signal: one line, exit status 143 (SIGTERM) or 130 (Ctrl-C).
    """
    got: list[int] = []

    def stop(signum, frame):
        got.append(signum)
        raise KeyboardInterrupt if signum == signal.SIGINT else _Terminated

    def swallowed(u) -> None:
        # the signal landed inside a finalizer (tqdm's __del__), which ignores exceptions: send it again, so it
        # is raised in the running code a moment later, instead of printing "Exception ignored" and going on
        if got and isinstance(u.exc_value, KeyboardInterrupt | _Terminated):
            resend.append(threading.Timer(0.01, os.kill, (os.getpid(), got[-1])))
            resend[-1].start()
            return
        hook(u)

    resend: list[threading.Timer] = []
    hook = sys.unraisablehook
    sys.unraisablehook = swallowed
    before = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    except BaseException:
        if not got:
            raise
        what = "interrupted" if got[0] == signal.SIGINT else "terminated"
        print(f"drawover: {what}; no partial output left", file=sys.stderr)
        raise SystemExit(128 + got[0]) from None
    finally:
        for t in resend:  # the work ended first: a signal sent again now would find the default handler
            t.cancel()
        sys.unraisablehook = hook
        for s, handler in before.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)


class _Terminated(BaseException):
    """SIGTERM arrived (a BaseException, like KeyboardInterrupt, so that no ``except Exception`` swallows it)."""
