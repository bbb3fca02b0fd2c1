"""The editor's background jobs: slow work (tracing, previews, pose fits, the whole-shot solve) off the request path.

A job has a *kind* (``"trace"``, ``"preview"``, ``"fit"``, ``"stylize"``, ...) and a *key* (usually the
example's frame). At most one job of a kind and key is current: a newer request **supersedes** the older
one, whose waiting request is answered at once (409, ``superseded``) so the client never waits on work it
no longer wants. The older computation is told to stop (:meth:`Job.check` raises :class:`JobCancelled` at
its next check) and its result, if it still finishes, is dropped. A request identical to the current job
(same ``inputs``) joins it instead of starting the same work twice.

The runner also lists what is running (:meth:`JobRunner.active`), so the client can say what the server is
doing and for how long.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import itertools
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Job", "JobCancelled", "JobRunner", "one_blas_thread"]


class JobCancelled(Exception):
    """A job was superseded by a newer request of its kind, or cancelled; ``reason`` says which."""

    def __init__(self, reason: str = "cancelled") -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(eq=False)
class Job:
    """One piece of background work and what became of it.

    Attributes
    ----------
    id : int
    kind, label : str
        What it is (``"preview"``) and what the user is told it does (``"tracing the lines of frame 30"``).
    key : object
        Which example (or ``None``): a newer job of the same kind and key supersedes this one.
    inputs : object
        What it computes from (a state version): an equal request joins this job.
    state : {"queued", "running", "done", "failed", "cancelled"}
    step : str
        What it is doing now (set by the work through :meth:`set_step`).
    """

    id: int
    kind: str
    key: Any
    label: str
    inputs: Any = None
    state: str = "queued"
    step: str = ""
    created: float = field(default_factory=time.monotonic)
    started: float | None = None
    finished: float | None = None
    future: concurrent.futures.Future = field(default_factory=concurrent.futures.Future, repr=False)
    ended: threading.Event = field(default_factory=threading.Event, repr=False)
    """Set when its work has returned (a cancelled job's work may go on to its next check)."""
    _stop: threading.Event = field(default_factory=threading.Event, repr=False)
    _reason: str = "cancelled"
    _then: list = field(default_factory=list, repr=False)  # starts of the jobs waiting for this one to end

    @property
    def done(self) -> bool:
        return self.future.done()

    def check(self) -> None:
        """Raise :class:`JobCancelled` if this job was superseded or cancelled (call between steps)."""
        if self._stop.is_set():
            raise JobCancelled(self._reason)

    def stopping(self) -> bool:
        """True once the job was superseded or cancelled: the ``should_stop`` of work that asks a callable
        (a pose fit, which then stops within one solver iteration)."""
        return self._stop.is_set()

    def set_step(self, step: str) -> None:
        """Say what the job does now (shown beside its label); also a cancellation check."""
        self.step = step
        self.check()

    def cancel(self, reason: str = "cancelled") -> bool:
        """Stop it: its waiting request is answered with :class:`JobCancelled` now. False if it had finished."""
        self._reason = reason
        self._stop.set()
        try:
            self.future.set_exception(JobCancelled(reason))
        except concurrent.futures.InvalidStateError:
            return False
        self.state = "cancelled"
        self.finished = time.monotonic()
        return True

    def as_dict(self) -> dict[str, Any]:
        """``{"id", "kind", "key", "label", "step", "state", "elapsed_s"}`` (elapsed since it was asked for)."""
        end = self.finished if self.finished is not None else time.monotonic()
        key = self.key if isinstance(self.key, (int, str)) or self.key is None else str(self.key)
        return {"id": self.id, "kind": self.kind, "key": key, "label": self.label, "step": self.step,
                "state": self.state, "elapsed_s": round(end - self.created, 2)}  # fmt: skip


class JobRunner:
    """Runs jobs on a few worker threads; one current job per kind and key.

    Parameters
    ----------
    workers : int
        Worker threads: enough that a long job (a pose fit, the whole-shot solve) never holds up a short one
        (a preview). A job that superseded another waits for it to stop without a worker: it is handed to the
        workers when the other one ends.
    """

    def __init__(self, workers: int = 4) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix="drawover-job")
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._current: dict[tuple[str, Any], Job] = {}
        self._jobs: dict[int, Job] = {}

    def submit(self, kind: str, key: Any, label: str, work: Callable[[Job], Any], inputs: Any = None) -> Job:
        """Start ``work(job)`` in the background, superseding the current job of ``kind`` and ``key``.

        With ``inputs`` equal to those of the current, unfinished job of this kind and key, that job is
        returned instead (the same work is not started twice).
        """
        with self._lock:
            old = self._current.get((kind, key))
            if old is not None and not old.done and inputs is not None and old.inputs == inputs:
                return old
            job = Job(next(self._ids), kind, key, label, inputs)
            self._current[(kind, key)] = job
            self._jobs[job.id] = job
            self._forget_finished()
        if old is not None and not old.done:
            old.cancel("superseded by a newer request")

        def start() -> None:
            try:
                self._pool.submit(self._run, job, work)
            except RuntimeError:  # the runner was shut down meanwhile
                job.cancel("the editor is closing")
                self._end(job)

        with self._lock:  # one at a time per key: the job this one superseded stops at its next check first
            if old is not None and not old.ended.is_set():
                old._then.append(start)
                return job
        start()
        return job

    def _end(self, job: Job) -> None:
        """Mark ``job`` ended and start the jobs that were waiting for it."""
        with self._lock:
            job.ended.set()
            then, job._then = job._then, []
        for start in then:
            start()

    def _run(self, job: Job, work: Callable[[Job], Any]) -> None:
        if job.done:  # superseded itself before it started
            self._end(job)
            return
        job.state, job.started = "running", time.monotonic()
        try:
            result = work(job)
        except BaseException as exc:  # noqa: BLE001 - handed to whoever waits for the job
            if _settle(job.future, exc=exc):
                job.state = "cancelled" if isinstance(exc, JobCancelled) else "failed"
        else:
            if _settle(job.future, result=result):
                job.state = "done"
        if job.finished is None:
            job.finished = time.monotonic()
        self._end(job)

    def _forget_finished(self) -> None:
        """Keep the finished jobs of the last minute (for :meth:`get`); drop older ones."""
        now = time.monotonic()
        for jid in [j.id for j in self._jobs.values() if j.done and j.finished and now - j.finished > 60]:
            job = self._jobs.pop(jid)
            if self._current.get((job.kind, job.key)) is job:
                del self._current[(job.kind, job.key)]

    async def result(self, job: Job) -> Any:
        """Wait (without blocking the server) for ``job``'s result; raises what the work raised."""
        return await asyncio.wrap_future(job.future)

    def run(self, kind: str, key: Any, label: str, work: Callable[[Job], Any], inputs: Any = None) -> Any:
        """:meth:`submit`, then block until it ends (for threads and scripts)."""
        return self.submit(kind, key, label, work, inputs).future.result()

    def get(self, job_id: int) -> Job | None:
        with self._lock:
            return self._jobs.get(job_id)

    def active(self) -> list[dict[str, Any]]:
        """The queued and running jobs, oldest first (:meth:`Job.as_dict`)."""
        with self._lock:
            return [j.as_dict() for j in self._jobs.values() if not j.done]

    def cancel(self, job_id: int) -> bool:
        """Cancel one job; False if there is none by that id or it had finished."""
        job = self.get(job_id)
        return job is not None and job.cancel("cancelled")

    def shutdown(self) -> None:
        """Cancel everything and stop the workers (they finish the step they are in)."""
        with self._lock:
            jobs = [j for j in self._jobs.values() if not j.done]
        for j in jobs:
            j.cancel("the editor is closing")
        self._pool.shutdown(wait=False, cancel_futures=True)


def _settle(future: concurrent.futures.Future, result: Any = None, exc: BaseException | None = None) -> bool:
    """Set the future's outcome unless it was already cancelled; True if this set it."""
    try:
        if exc is not None:
            future.set_exception(exc)
        else:
            future.set_result(result)
    except concurrent.futures.InvalidStateError:
        return False
    return True


def one_blas_thread() -> None:
    """Run this process's BLAS (OpenBLAS under numpy and scipy) on one thread.

    The editor's solves are small (the tracing's banded Cholesky has a few thousand unknowns) and many run side
    by side in the jobs. With a BLAS thread pool on a busy machine a pool thread that waits for a descheduled one
    spins: the tracing after an anchor change took 1.2-9 s instead of 0.2 s (measured on 2 shared cores at load
    5; the same run on one BLAS thread, 0.14-0.23 s). Without ``threadpoolctl`` this does nothing.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a dependency; the editor still works, slower on a busy machine
        return
    threadpool_limits(limits=1, user_api="blas")
