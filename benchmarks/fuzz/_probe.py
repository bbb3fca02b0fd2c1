"""A kind whose target does what each case's label says: the harness's own test (tests/fuzz/test_harness.py)."""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from benchmarks.fuzz import Case, Crash
from drawover.errors import BadFileError

KIND = "probe"


def cases(rng: np.random.Generator, n: int):
    for i in range(n):
        yield Case(("ok", "refuse")[int(rng.integers(2))], b"%d" % i, ".txt")


def target(case: Case, folder) -> None:
    path = case.write(folder)
    assert path.read_bytes() == case.data
    if case.label == "refuse":
        raise BadFileError(f"{path}: refused on purpose")
    if case.label == "crash":
        raise KeyError("joint")
    if case.label == "http500":
        raise Crash("HTTP 500 from POST /api/x")
    if case.label == "memory":
        np.ones(int(8 * 2**30), dtype=np.uint8)  # 8 GiB, over the 4 GiB limit
    if case.label == "hang":
        time.sleep(60)
    if case.label == "die":
        os.kill(os.getpid(), signal.SIGSEGV)
