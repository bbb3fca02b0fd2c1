"""Where each shot's outputs go: ``OUT/<shot file's stem>/``, numbered when two shots share a stem.

A folder belongs to the shot its ``report.json`` was made from. A shot takes ``OUT/<stem>`` unless that
folder belongs to another shot file (or holds something that is not drawover's, or another shot of this
batch took it first, in command-line order); then ``OUT/<stem>-2``, ``OUT/<stem>-3``, ... the first free one
or its own. Because ownership is read back from the outputs, a shot keeps its folder across runs, whichever
other shots are run beside it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from drawover.batch.inputs import read_report, report_shot


def shot_folders(out: Path, shots: Sequence[Path]) -> list[Path]:
    """The output folder of each shot in ``shots`` (absolute shot paths, no repeats), in the same order."""
    claimed: dict[Path, Path] = {}  # folder -> shot of this batch
    folders = []
    for shot in shots:
        n = 1
        while True:
            folder = out / (shot.stem if n == 1 else f"{shot.stem}-{n}")
            owner = claimed.get(folder) or _owner(folder)
            if owner in (None, shot):
                break
            n += 1
        claimed[folder] = shot
        folders.append(folder)
    return folders


_FOREIGN = Path("/")  # a folder that is not an output of drawover's: nobody's shot can claim it


def _owner(folder: Path) -> Path | None:
    """The shot file ``folder``'s outputs were made from; None for a missing or empty folder."""
    if not folder.exists():
        return None
    if folder.is_dir() and not any(folder.iterdir()):
        return None
    report = read_report(folder) if folder.is_dir() else None
    return (report_shot(report) if report else None) or _FOREIGN
