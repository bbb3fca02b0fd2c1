"""MP4 output through the ffmpeg binary that the imageio-ffmpeg wheel carries."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from drawover.errors import DrawoverError
from drawover.io.files import atomic_path
from drawover.io.images import over_background


class VideoWriter:
    """Write RGB(A) uint8 frames to an H.264 MP4, atomically (the file appears when closed).

    Frames with an alpha channel are composited over white. Odd sizes are padded to even ones
    (yuv420p needs them). Use as a context manager::

        with VideoWriter(path, fps=24) as video:
            video.append(frame)
    """

    def __init__(self, path: str | Path, fps: float, quality: int = 18) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self.crf = int(quality)
        self._atomic = None
        self._gen = None
        self._size: tuple[int, int] | None = None

    def __enter__(self) -> VideoWriter:
        self._atomic = atomic_path(self.path)
        self._tmp = self._atomic.__enter__()
        return self

    def append(self, frame: np.ndarray) -> None:
        """Add one ``(H, W, 3|4)`` uint8 frame."""
        import imageio_ffmpeg

        rgb = over_background(frame) if frame.shape[-1] == 4 else np.asarray(frame, dtype=np.uint8)
        h, w = rgb.shape[:2]
        if self._gen is None:
            self._size = (w + w % 2, h + h % 2)
            self._gen = imageio_ffmpeg.write_frames(
                str(self._tmp),
                self._size,
                fps=self.fps,
                codec="libx264",
                pix_fmt_in="rgb24",
                pix_fmt_out="yuv420p",
                output_params=["-crf", str(self.crf), "-f", "mp4", "-movflags", "+faststart"],
                macro_block_size=1,
                ffmpeg_log_level="error",
            )
            self._gen.send(None)
        W, H = self._size
        if (w + w % 2, h + h % 2) != (W, H):
            raise DrawoverError(f"{self.path}: every frame of a video must have the same size")
        if (w, h) != (W, H):
            rgb = np.pad(rgb, ((0, H - h), (0, W - w), (0, 0)), mode="edge")
        self._gen.send(np.ascontiguousarray(rgb))

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if self._gen is not None:
                self._gen.close()  # ffmpeg finishes the file; it may fail (a full disk, a killed encoder)
        except BaseException as e:
            self._atomic.__exit__(type(e), e, e.__traceback__)  # removes the temporary, then re-raise
            raise
        self._atomic.__exit__(exc_type, exc, tb)


def write_mp4(path: str | Path, frames: Iterable[np.ndarray], fps: float) -> None:
    """Write all ``frames`` (uint8 RGB or RGBA) to an MP4 at ``fps``."""
    with VideoWriter(path, fps) as video:
        for f in frames:
            video.append(f)
