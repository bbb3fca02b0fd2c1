"""Argument types shared by the commands, and the parser that reports a bad option in one line (exit 2)."""

from __future__ import annotations

import argparse
from pathlib import Path

from drawover.shot.fields import MAX_FPS

__all__ = ["Parser", "fps", "out_path", "size"]


def size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size {text!r} must look like 640x480") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"--size {text!r} must be between 16x16 and 8192x8192")
    return w, h


def fps(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0 < v <= MAX_FPS:  # the clip is sampled at this rate over its whole length
        raise argparse.ArgumentTypeError(f"{text!r} must be a frame rate above 0 and at most {MAX_FPS:g}")
    return v


def out_path(text: str) -> Path:
    if not text.strip():  # Path("") is the current folder
        raise argparse.ArgumentTypeError("is empty; name the output folder, e.g. --out out")
    return Path(text)


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, like every other bad input
        self.exit(2, f"drawover: error: {message} (see drawover {self.prog.split()[-1]} --help)\n")
