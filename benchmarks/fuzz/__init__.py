"""The fuzz harness: mutated inputs run in limited worker processes, each outcome classified.

A *kind* is a module of this package (``gltf``, ``bvh``, ``shot``, ``drawing``, ``api``) with

- ``KIND``: its name in the report;
- ``cases(rng, n) -> Iterator[Case]``: ``n`` mutated inputs made from the shared assets, reproducible from
  ``rng`` (a ``numpy.random.Generator``);
- ``target(case, folder) -> None``: reads the input as the CLI or the editor would, in ``folder`` (an empty
  temporary folder the worker made for this case). It returns when the input is accepted and raises
  :class:`~drawover.errors.DrawoverError` when it is refused; anything else is a defect. A kind whose target
  answers HTTP (the editor API) raises :class:`Crash` itself for a 5xx answer.

Each case runs in a long-lived worker process with an address-space limit (``mem_gb``, 4 GB as a user's
machine would give one process) and a time limit. The outcome is one of

- ``accepted``: the target returned;
- ``refused``: a ``DrawoverError`` (the clean refusal the CLI prints as one line, exit 2);
- ``crash``: any other exception, a :class:`Crash`, or the worker dying on a signal (a native abort);
- ``memory``: a ``MemoryError`` (the input asked for more than the limit) or a worker killed for memory;
- ``hang``: no answer within the time limit.

A crash's *cause* is the exception type and the innermost drawover source line it came from, so a thousand
inputs failing at one place count as one cause.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

OUTCOMES = ("accepted", "refused", "crash", "memory", "hang")
STARTUP_S = 120.0
"""Extra seconds the first case of a fresh worker may take (imports, numba caches, a kind's own set-up)."""
ASSETS = Path(__file__).resolve().parents[2].parent / "shared" / "assets"


class Crash(Exception):
    """Raised by a target for a defect it detects itself (an HTTP 500 answer, a file left half-written)."""


@dataclass(frozen=True)
class Case:
    """One fuzz input.

    Attributes
    ----------
    label : str
        The mutation that made it (``"truncate"``, ``"json:accessors[3].count=1e8"``), for the report.
    data : bytes
        The main file's content (or, for the API kind, the request encoded as the kind chooses).
    suffix : str
        The main file's suffix (``".glb"``, ``".bvh"``, ``".json"``, ``".png"``...).
    extra : tuple of (str, bytes)
        Side files written next to the main one (a shot's drawing, a glTF's ``.bin``), as (name, content).
    """

    label: str
    data: bytes
    suffix: str
    extra: tuple[tuple[str, bytes], ...] = ()

    def write(self, folder: Path, stem: str = "input") -> Path:
        """Write the case into ``folder``; returns the main file's path."""
        for name, content in self.extra:
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            (folder / name).write_bytes(content)
        path = folder / f"{stem}{self.suffix}"
        path.write_bytes(self.data)
        return path


@dataclass(frozen=True)
class Outcome:
    """What one case did: ``outcome`` (one of :data:`OUTCOMES`), ``cause`` (for crash/memory/hang) and the
    first line of the message."""

    label: str
    outcome: str
    cause: str = ""
    message: str = ""
    seconds: float = 0.0


@dataclass
class Report:
    """Counts over a run of one kind."""

    kind: str
    counts: Counter = field(default_factory=Counter)
    causes: Counter = field(default_factory=Counter)  # (outcome, cause) -> count, for crash/memory/hang
    examples: dict = field(default_factory=dict)  # (outcome, cause) -> (label, message) of the first case seen
    seconds: float = 0.0

    def add(self, o: Outcome) -> None:
        self.counts[o.outcome] += 1
        if o.outcome in ("crash", "memory", "hang"):
            self.causes[(o.outcome, o.cause)] += 1
            self.examples.setdefault((o.outcome, o.cause), (o.label, o.message))

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    @property
    def defects(self) -> int:
        return self.counts["crash"] + self.counts["memory"] + self.counts["hang"]

    def summary(self) -> str:
        lines = [f"{self.kind}: {self.total} inputs in {self.seconds:.0f} s: " +
                 ", ".join(f"{k} {self.counts[k]}" for k in OUTCOMES)]  # fmt: skip
        for (outcome, cause), n in self.causes.most_common():
            label, msg = self.examples[(outcome, cause)]
            lines.append(f"  {outcome} ×{n}: {cause} — e.g. {label}: {msg[:160]}")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "total": self.total,
            "seconds": self.seconds,
            **{k: self.counts[k] for k in OUTCOMES},
            "distinct_causes": len(self.causes),
            "causes": [
                {"outcome": o, "cause": c, "count": n, "example": self.examples[(o, c)][0]}
                for (o, c), n in self.causes.most_common()
            ],
        }


def truncate(rng, data: bytes) -> tuple[str, bytes]:
    """``data`` cut at a random byte: (label, bytes)."""
    k = int(rng.integers(0, len(data)))
    return f"truncate@{k}", data[:k]


def flip_bytes(rng, data: bytes, lo: int = 0, hi: int | None = None) -> tuple[str, bytes]:
    """One to eight random bytes of ``data[lo:hi]`` replaced by random values: (label, bytes)."""
    hi = len(data) if hi is None else hi
    if hi <= lo:
        return "flip×0", data
    b = bytearray(data)
    n = int(rng.integers(1, 9))
    for i in rng.integers(lo, hi, n):
        b[int(i)] = int(rng.integers(0, 256))
    return f"flip×{n}", bytes(b)


def _cause(exc: BaseException) -> str:
    """The exception type and the innermost drawover frame (file:line) it passed through."""
    where = ""
    for fr in traceback.extract_tb(exc.__traceback__):
        if "drawover" in fr.filename.replace("\\", "/") and "/benchmarks/" not in fr.filename:
            where = f"{Path(fr.filename).name}:{fr.lineno}"
    if not where:
        tb = traceback.extract_tb(exc.__traceback__)
        where = f"{Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else "?"
    return f"{type(exc).__name__} at {where}"


def _classify(exc: BaseException | None) -> tuple[str, str, str]:
    from drawover.errors import DrawoverError

    if exc is None:
        return "accepted", "", ""
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if isinstance(exc, DrawoverError):
        return "refused", "", msg
    if isinstance(exc, MemoryError):
        return "memory", _cause(exc), msg
    return "crash", _cause(exc), msg


def _worker(kind_name: str, conn, mem_gb: float) -> None:  # pragma: no cover - runs in the child
    import importlib
    import resource

    if mem_gb > 0:
        lim = int(mem_gb * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
    kind = importlib.import_module(f"benchmarks.fuzz.{kind_name}")
    while True:
        try:
            case = conn.recv()
        except EOFError:
            return
        if case is None:
            return
        t = time.perf_counter()
        exc: BaseException | None = None
        with tempfile.TemporaryDirectory(prefix="drawover-fuzz-") as d:
            try:
                kind.target(case, Path(d))
            except BaseException as e:  # noqa: BLE001 - classifying every outcome is the point
                exc = e
        outcome, cause, msg = _classify(exc)
        conn.send(Outcome(case.label, outcome, cause, msg, time.perf_counter() - t))


class Runner:
    """A worker process for one kind, restarted after a case kills it or hangs.

    Parameters
    ----------
    kind : str
        The kind module's name in this package.
    mem_gb : float
        The worker's address-space limit in GiB (``0``: none).
    timeout_s : float
        Seconds one case may take before it counts as a hang.
    """

    def __init__(self, kind: str, mem_gb: float = 4.0, timeout_s: float = 30.0) -> None:
        self.kind, self.mem_gb, self.timeout_s = kind, mem_gb, timeout_s
        self._ctx = mp.get_context("spawn")  # a fresh interpreter: no threads or numba state inherited
        self._proc = None
        self._conn = None

    def _start(self) -> None:
        parent, child = self._ctx.Pipe()
        env_threads = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        os.environ.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")  # thread stacks count against the limit
        try:
            self._proc = self._ctx.Process(target=_worker, args=(self.kind, child, self.mem_gb), daemon=True)
            self._proc.start()
        finally:
            for k, v in env_threads.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child.close()
        self._conn = parent

    def run(self, case: Case, timeout_s: float | None = None) -> Outcome:
        """Run one case; returns its :class:`Outcome`."""
        fresh = self._proc is None or not self._proc.is_alive()
        if fresh:
            self._start()
        t = time.perf_counter()
        limit = self.timeout_s if timeout_s is None else timeout_s
        if fresh:
            limit += STARTUP_S  # a fresh worker imports drawover and builds its kind's fixtures first
        self._conn.send(case)
        if self._conn.poll(limit):
            try:
                return self._conn.recv()
            except EOFError:
                pass
        else:
            self._kill()
            return Outcome(case.label, "hang", f"over {limit:.0f} s", "", time.perf_counter() - t)
        self._proc.join(5)
        code = self._proc.exitcode
        self._proc = None
        why = f"signal {-code}" if code is not None and code < 0 else f"exit {code}"
        outcome = "memory" if code == -9 else "crash"  # SIGKILL: the system's out-of-memory killer
        return Outcome(case.label, outcome, f"worker died ({why})", "", time.perf_counter() - t)

    def _kill(self) -> None:
        if self._proc is not None:
            self._proc.kill()
            self._proc.join(5)
        self._proc = None

    def close(self) -> None:
        if self._proc is not None and self._proc.is_alive():
            try:
                self._conn.send(None)
                self._proc.join(5)
            except (BrokenPipeError, OSError):
                pass
        self._kill()

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def run_kind(kind: str, n: int, seed: int = 0, mem_gb: float = 4.0, timeout_s: float = 30.0,
             cases: Iterable[Case] | None = None) -> Report:  # fmt: skip
    """Run ``n`` cases of one kind (or the ``cases`` given) and count the outcomes."""
    import importlib

    import numpy as np

    mod = importlib.import_module(f"benchmarks.fuzz.{kind}")
    report = Report(mod.KIND)
    t = time.perf_counter()
    it: Iterator[Case] = iter(cases) if cases is not None else mod.cases(np.random.default_rng(seed), n)
    with Runner(kind, mem_gb, timeout_s) as r:
        for case in it:
            report.add(r.run(case))
    report.seconds = time.perf_counter() - t
    return report
