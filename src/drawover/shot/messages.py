"""The shot's error messages: ``<shot file>: <JSON path> = <value>: <what is wrong>; <what to do>``."""

from __future__ import annotations

import difflib
import json
import math
import os
import re
from pathlib import Path
from typing import Any

from drawover.errors import BadShotError

MISSING: Any = object()


class NonFinite:
    """Stands in for a JSON number no shot field can hold (``NaN``, ``Infinity``, ``1e400``, a 5,000-digit
    integer), so the number check can name its field; ``problem`` says what is wrong with it."""

    def __init__(self, text: str, problem: str = "is not a finite number") -> None:
        self.text = text if len(text) <= 40 else text[:37] + "..."
        self.problem = problem

    def __repr__(self) -> str:
        return self.text


def show_value(value: Any) -> str:
    if isinstance(value, NonFinite):
        return value.text
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, Path):
        return json.dumps(str(value))
    try:
        text = json.dumps(value, ensure_ascii=False, default=repr)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)[:80]
    return text if len(text) <= 80 else text[:77] + "..."


def shot_error(src: object, where: str, problem: str, fix: str, value: Any = MISSING) -> BadShotError:
    """``<src>: <where> = <value>: <problem>; <fix>`` as a :class:`BadShotError`."""
    loc = f"{src}: {where}" if where else f"{src}"
    if value is not MISSING:
        loc += f" = {show_value(value)}"
    return BadShotError(f"{loc}: {problem}; {fix}")


def join_path(where: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{where}[{key}]"
    if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-]*", key):
        return f"{where}.{key}" if where else key
    return f"{where}[{json.dumps(key, ensure_ascii=False)}]"


def suggest(word: str, choices: list[str] | tuple[str, ...], n: int = 3) -> str:
    close = difflib.get_close_matches(word, list(choices), n=n, cutoff=0.5)
    return ("did you mean " + " or ".join(repr(c) for c in close) + "?") if close else ""


# --------------------------------------------------------------------------------------------------
# Schema reading


def relative_path(p: Path, folder: Path) -> str:
    """``p`` relative to ``folder`` with POSIX separators.

    A file that shares no folder with ``folder`` but the filesystem root (or is on another drive)
    is written as an absolute path: ``/work/assets/a.glb`` stays that, not ``../../../work/...``.
    """
    p, folder = Path(os.path.abspath(p)), Path(os.path.abspath(folder))
    try:
        common = Path(os.path.commonpath([p, folder]))
    except ValueError:  # different drives
        return p.as_posix()
    if common == Path(common.anchor):
        return p.as_posix()
    return Path(os.path.relpath(p, folder)).as_posix()
