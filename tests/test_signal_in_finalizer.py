"""A SIGTERM that lands inside a finalizer (tqdm's ``__del__`` swallows exceptions) still stops the command
cleanly: one line and exit status 143, not "Exception ignored" and a run that goes on."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = r"""
import gc, os, signal, sys, time
from drawover.cli import _stop_cleanly

class Finalized:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGTERM)  # the handler runs here, inside __del__
        time.sleep(0.2)

with _stop_cleanly():
    Finalized()
    gc.collect()
    for _ in range(300):  # the command's work goes on: the signal must stop it
        time.sleep(0.01)
    print("went on to the end", file=sys.stderr)
"""


def test_a_signal_swallowed_by_a_finalizer_still_stops_with_one_line():
    p = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=60)
    assert p.returncode == 143, p.stderr
    assert p.stderr.strip().splitlines() == ["drawover: terminated; no partial output left"], p.stderr
