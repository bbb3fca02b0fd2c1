"""What the workers run: solve a shot, render a chunk of its frames. Plain functions of picklable values.

A worker reads the shot and the files it names at the paths the client gives (absolute: a cluster's
workers must see the same files at the same paths, e.g. a shared file system), and writes nothing the
client keeps: a chunk's frames come back as PNG bytes, which the client writes into the shot's folder.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drawover.stylize.options import StylizeOptions
from drawover.stylize.run import SolvedShot, preview_parts, solve_shot
from drawover.view.sequence import render_sequence

POSE_CHUNK = 16
"""Frames that :func:`~drawover.view.sequence.render_sequence` poses at once; a chunk of frames starts on a
multiple of it from the shot's first frame, so each frame is posed in the same batch as in ``drawover stylize``."""


@dataclass(frozen=True)
class RenderedChunk:
    """One chunk of a shot's frames, rendered.

    Attributes
    ----------
    frames : (n,) int64
        Clip frame numbers.
    stylized_png, original_png : tuple of bytes
        Each frame's PNG: the stylized frame (written as ``frames/NNNN.png``) and the unedited one (the
        preview's left half).
    seconds : float
        Time the worker spent on the chunk.
    worker : str
        The worker's address.
    """

    frames: np.ndarray
    stylized_png: tuple[bytes, ...]
    original_png: tuple[bytes, ...]
    seconds: float
    worker: str


def solve(shot_path: str, options: StylizeOptions) -> SolvedShot:
    """Open and stylize one shot."""
    return solve_shot(shot_path, options)


def render_chunk(solved: SolvedShot, frames: np.ndarray) -> RenderedChunk:
    """Render ``frames`` of a solved shot, stylized and original, as ``drawover stylize`` renders them."""
    t0 = time.perf_counter()
    style, stylized, original = preview_parts(solved)
    clip = solved.result.clip
    with tempfile.TemporaryDirectory(prefix="drawover-batch-") as tmp:
        out = Path(tmp)
        for poser, sub in ((stylized, "frames"), (original, "original")):
            render_sequence(solved.character, clip, solved.camera, out, frames, style, video_name=None,
                            progress=False, poser=poser, frames_dir=sub)  # fmt: skip
        pngs = [tuple((out / sub / f"{int(f):04d}.png").read_bytes() for f in frames) for sub in ("frames", "original")]
    return RenderedChunk(np.asarray(frames, dtype=np.int64), pngs[0], pngs[1], time.perf_counter() - t0, _worker())


def _worker() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):  # run outside a worker (a test, a debugger)
        return "local"


def frame_chunks(frames: np.ndarray, per_chunk: int) -> list[np.ndarray]:
    """``frames`` split into runs of ``per_chunk`` (rounded up to a multiple of :data:`POSE_CHUNK`)."""
    n = max(POSE_CHUNK, -(-int(per_chunk) // POSE_CHUNK) * POSE_CHUNK)
    return [frames[i : i + n] for i in range(0, len(frames), n)]
