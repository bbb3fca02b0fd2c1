"""The client of ``drawover batch``: hands the shots to a Dask cluster and writes each one's outputs.

Each shot is solved on one worker (:func:`~drawover.batch.tasks.solve`); its frames are then rendered in
chunks on any workers (the solved shot goes worker to worker), and the client writes the folder as
``drawover stylize`` does: :func:`~drawover.stylize.run.write_solved` into an
:func:`~drawover.io.files.output_set` of :data:`~drawover.stylize.run.STYLIZE_OUTPUTS`, with the chunks'
frames written in order and the preview encoded from them. A shot that fails (a bad file, a bad field, a
solver that gives up, a crash) is reported with its one-line error; the others go on.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from drawover.batch.folders import shot_folders
from drawover.batch.inputs import ShotInputs, shot_inputs, up_to_date
from drawover.batch.tasks import RenderedChunk, frame_chunks, render_chunk, solve
from drawover.errors import DrawoverError
from drawover.io.files import atomic_write_bytes, output_set
from drawover.stylize.options import StylizeOptions
from drawover.stylize.run import STYLIZE_OUTPUTS, SolvedShot, write_solved
from drawover.view.sequence import SequenceResult

Status = Literal["ok", "skipped", "failed"]


@dataclass
class ShotOutcome:
    """What became of one shot.

    Attributes
    ----------
    shot : pathlib.Path
        The shot file, absolute.
    folder : pathlib.Path
        Its output folder.
    status : {"ok", "skipped", "failed"}
        Written; up to date (not run); or failed, with ``message`` saying why.
    message : str
        One line.
    seconds : float
        From the batch's start until the shot's folder was written (or the failure seen).
    crashed : bool
        The failure was not a :class:`~drawover.errors.DrawoverError` (a bug, a worker that died).
    """

    shot: Path
    folder: Path
    status: Status = "ok"
    message: str = ""
    seconds: float = 0.0
    crashed: bool = False


@dataclass(frozen=True)
class BatchSettings:
    """How to run a batch: ``render`` frames and preview; ``force`` re-run up-to-date shots;
    ``chunk_frames`` frames per render task (None: enough chunks for two per worker, at least 16 frames)."""

    render: bool = True
    force: bool = False
    chunk_frames: int | None = None
    progress: bool = True
    options: StylizeOptions = field(default_factory=StylizeOptions)


@dataclass
class _Shot:
    """A shot in flight: its inputs, its solve and the chunks of frames that have come back."""

    outcome: ShotOutcome
    inputs: ShotInputs
    solve: object = None  # the solve's future
    solved: SolvedShot | None = None
    n_chunks: int = 0
    chunks: list[RenderedChunk] = field(default_factory=list)
    bar: object = None


def run_batch(shots: Sequence[Path], out: Path, client, settings: BatchSettings = BatchSettings(),  # noqa: B008
              say: Callable[[str], None] = print) -> list[ShotOutcome]:  # fmt: skip
    """Stylize and render ``shots`` on ``client``'s cluster into ``out/<name>/``; one outcome per shot.

    Repeated shot files are run once. ``say`` gets one line per shot as it finishes.
    """
    from tqdm import tqdm

    paths = list(dict.fromkeys(Path(s).expanduser().resolve() for s in shots))
    out = Path(out).expanduser().resolve()
    t0 = time.perf_counter()
    pending = _prepare(paths, shot_folders(out, paths), settings)
    outcomes = [p.outcome if isinstance(p, _Shot) else p for p in pending]
    todo = [p for p in pending if isinstance(p, _Shot)]
    overall = tqdm(total=len(paths), desc="shots", unit="shot", disable=not settings.progress)

    def tell(o: ShotOutcome) -> None:
        o.seconds = o.seconds or time.perf_counter() - t0
        line = f"{o.status:7s} {o.folder} ({o.shot})" + (f": {o.message}" if o.message else f" at {o.seconds:.1f} s")
        tqdm.write(line) if settings.progress else say(line)
        overall.update(1)

    try:
        for o in outcomes:
            if o.status != "ok":
                tell(o)
        _Run(client, settings, todo, tell, settings.progress).go()
    finally:
        overall.close()
    return outcomes


def _prepare(paths: list[Path], folders: list[Path], settings: BatchSettings) -> list[_Shot | ShotOutcome]:
    """Each shot's inputs digest, or its failure (a bad shot file), or "skipped" when its outputs are up to date."""
    from drawover.io.files import check_output_folder

    found: list[_Shot | ShotOutcome] = []
    for shot, folder in zip(paths, folders, strict=True):
        outcome = ShotOutcome(shot, folder)
        try:
            inputs = shot_inputs(shot, {"render": settings.render})
            check_output_folder(folder, STYLIZE_OUTPUTS)
        except DrawoverError as e:
            outcome.status, outcome.message = "failed", _one_line(e)
            found.append(outcome)
            continue
        if not settings.force and up_to_date(folder, inputs):
            outcome.status, outcome.message = "skipped", "up to date"
            found.append(outcome)
        else:
            found.append(_Shot(outcome, inputs))
    return found


class _Run:
    """The client's loop: submit the solves, then each shot's chunks as its solve lands; write each shot."""

    def __init__(self, client, settings: BatchSettings, shots: list[_Shot], tell, progress: bool) -> None:
        self.client, self.settings, self.shots, self.tell, self.progress = client, settings, shots, tell, progress
        self.workers = sorted(client.scheduler_info(n_workers=-1).get("workers", {}))
        self.n_workers = max(1, len(self.workers))
        self.turn = 0  # the worker the next chunk goes to first

    def go(self) -> None:
        from distributed import as_completed

        owner: dict[str, tuple[_Shot, str]] = {}
        futures = []
        for s in self.shots:
            s.solve = self.client.submit(solve, str(s.outcome.shot), self.settings.options, pure=False,
                                         key=f"solve {s.outcome.folder.name}-{id(s):x}")  # fmt: skip
            owner[s.solve.key] = (s, "solve")
            futures.append(s.solve)
        done = as_completed(futures)
        try:
            for fut in done:
                s, kind = owner.pop(fut.key)
                if s.outcome.status == "failed":
                    continue  # an earlier chunk of it failed
                if fut.status != "finished":  # "error", or "cancelled" (by whoever runs the cluster)
                    self._fail(s, fut.exception() if fut.status == "error" else RuntimeError(f"task {fut.status}"))
                elif kind == "solve":
                    for chunk in self._solved(s, fut.result()):
                        owner[chunk.key] = (s, "chunk")
                        done.add(chunk)
                else:
                    s.chunks.append(fut.result())
                    if s.bar is not None:
                        s.bar.update(len(s.chunks[-1].frames))
                    if len(s.chunks) == s.n_chunks:
                        self._write(s)
        finally:
            for s in self.shots:
                if s.bar is not None:
                    s.bar.close()

    def _solved(self, s: _Shot, solved: SolvedShot) -> list:
        """The solve landed: the render tasks of its frames (none: the folder is written now)."""
        s.solved = solved
        frames = solved.result.frames
        if not self.settings.render or len(frames) == 0:
            self._write(s)
            return []
        per = self.settings.chunk_frames or -(-len(frames) // (2 * self.n_workers))
        chunks = frame_chunks(np.asarray(frames), per)
        s.n_chunks = len(chunks)
        if self.progress:
            from tqdm import tqdm

            s.bar = tqdm(total=len(frames), desc=s.outcome.folder.name, unit="frame", leave=False)
        return [self._submit_chunk(s, c) for c in chunks]

    def _submit_chunk(self, s: _Shot, frames: np.ndarray):
        """A render task, meant for the next worker in turn (or any, if that one is busy or gone): left to
        itself the scheduler runs every chunk where the solved shot is, one worker rendering the whole shot."""
        where = {}
        if self.workers:
            where = {"workers": [self.workers[self.turn % len(self.workers)]], "allow_other_workers": True}
            self.turn += 1
        return self.client.submit(render_chunk, s.solve, frames, pure=False,
                                  key=f"render {s.outcome.folder.name} {frames[0]}-{frames[-1]}-{id(s):x}",
                                  **where)  # fmt: skip

    def _write(self, s: _Shot) -> None:
        """Write the shot's folder as a set: ``drawover stylize``'s outputs, the frames from the chunks."""
        chunks = sorted(s.chunks, key=lambda c: int(c.frames[0]))
        extra = {"batch": {"shot": str(s.outcome.shot), "inputs": s.inputs.record(),
                           "render_chunks": [{"frames": [int(c.frames[0]), int(c.frames[-1])], "worker": c.worker,
                                              "seconds": round(c.seconds, 4)} for c in chunks]}}  # fmt: skip
        render = (lambda solved, folder: _write_frames(solved, folder, chunks)) if s.n_chunks else None
        try:
            with output_set(s.outcome.folder, STYLIZE_OUTPUTS) as folder:
                write_solved(s.solved, folder, render, report_extra=extra)
        except (DrawoverError, OSError) as e:
            return self._fail(s, e)
        finally:
            s.chunks, s.solved, s.solve = [], None, None  # written: let the frames and the solved shot go
            if s.bar is not None:
                s.bar.close()
                s.bar = None
        self.tell(s.outcome)

    def _fail(self, s: _Shot, e: BaseException | None) -> None:
        s.outcome.status = "failed"
        s.outcome.crashed = not isinstance(e, DrawoverError | OSError)
        s.outcome.message = _one_line(e) if not s.outcome.crashed else f"{type(e).__name__}: {_one_line(e)}"
        if s.bar is not None:
            s.bar.close()
            s.bar = None
        self.tell(s.outcome)


def _write_frames(solved: SolvedShot, folder: Path, chunks: list[RenderedChunk]) -> SequenceResult:
    """Write the chunks' frames as ``frames/NNNN.png`` and ``preview.mp4`` (original | stylized), in frame order,
    as :func:`~drawover.view.sequence.render_sequence` writes them."""
    from PIL import Image

    from drawover.io.video import VideoWriter

    written = []
    video_path = folder / "preview.mp4"
    with VideoWriter(video_path, solved.result.clip.fps) as video:
        for c in chunks:
            for f, stylized, original in zip(c.frames, c.stylized_png, c.original_png, strict=True):
                path = folder / "frames" / f"{int(f):04d}.png"
                atomic_write_bytes(path, stylized)
                written.append(path)
                left, right = (np.asarray(Image.open(io.BytesIO(b))) for b in (original, stylized))
                video.append(np.concatenate([left, right], axis=1))
    return SequenceResult(tuple(written), video_path, solved.camera)


def _one_line(e: BaseException | None) -> str:
    return " ".join(str(e).split()) or type(e).__name__
