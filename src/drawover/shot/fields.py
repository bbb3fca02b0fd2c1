"""The shot file's JSON: parsed with its limits, then read field by field with errors that name the field.

:func:`parse_shot_json` parses the text keeping what the schema check must name (keys given twice, ``NaN``,
numbers too large to hold) and refuses nesting no shot has; :class:`FieldReader` reads typed values out of
the parsed JSON, range-checked, each failure a :class:`~drawover.errors.BadShotError` naming the shot file,
the JSON path and the value.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from drawover.errors import BadShotError
from drawover.shot.messages import MISSING, NonFinite, join_path, shot_error, suggest

__all__ = ["MAX_DEPTH", "MAX_FPS", "MAX_INT", "MAX_NUMBER", "MAX_SHOT_BYTES", "FieldReader", "json_type",
           "parse_shot_json"]  # fmt: skip

MAX_SHOT_BYTES = 64 * 2**20
"""The largest shot file read (dense ``pairs`` from another program are ~60 bytes each)."""
MAX_DEPTH = 32
"""The deepest JSON nesting read; a shot's own fields are at most about 7 levels deep."""
MAX_INT = 2**31 - 1
"""The largest whole number of a shot (frames, ranges, vertex indices, sizes)."""
MAX_NUMBER = 1e9
"""The largest magnitude of any other number of a shot (offsets, angles, positions, pixels)."""
MAX_FPS = 1000.0
"""The highest frame rate a shot may sample its clip at (motion capture runs up to a few hundred Hz)."""


class _Obj(dict):
    """A JSON object that remembers keys given more than once."""

    duplicates: tuple[str, ...] = ()


class FieldReader:
    """Typed access to parsed JSON with errors that name the shot file and the field path."""

    def __init__(self, src: object) -> None:
        self.src = src

    def fail(self, where: str, problem: str, fix: str, value: Any = MISSING) -> BadShotError:
        return shot_error(self.src, where, problem, fix, value)

    def obj(self, v: Any, where: str, required: tuple[str, ...], optional: tuple[str, ...]) -> Mapping[str, Any]:
        if not isinstance(v, dict):
            raise self.fail(where or "(top level)", f"is a {json_type(v)}, not an object", "write {...}", v)
        for k in getattr(v, "duplicates", ()):
            raise self.fail(join_path(where, k), "is given twice in the same object", "keep only one of them")
        allowed = required + optional
        for k in v:
            if k not in allowed:
                hint = suggest(k, allowed, n=1)
                raise self.fail(
                    join_path(where, k),
                    "is not a field of " + (where or "the shot") + (f" ({hint})" if hint else ""),
                    f"remove it or use one of {list(allowed)}",
                    v[k],
                )
        for k in required:
            if k not in v:
                raise self.fail(join_path(where, k), "is missing", "add it (see docs/shot-format.md)")
        return v

    def integer(self, v: Any, where: str, minimum: int | None = None) -> int:
        if isinstance(v, NonFinite):
            raise self.fail(where, v.problem, f"write a whole number below {MAX_INT + 1:,}", v)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(where, f"is a {json_type(v)}, not a whole number", "write an integer such as 12", v)
        if minimum is not None and v < minimum:
            raise self.fail(where, f"is below {minimum}", f"use a whole number >= {minimum}", v)
        if abs(v) > MAX_INT:  # frames, indices and sizes: every one fits a 32-bit count
            raise self.fail(where, "is too large", f"use a whole number below {MAX_INT + 1:,}", v)
        return int(v)

    def number(self, v: Any, where: str) -> float:
        if isinstance(v, NonFinite):
            raise self.fail(where, v.problem, "write an ordinary number", v)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(where, f"is a {json_type(v)}, not a number", "write a number", v)
        x = float(v)
        if not math.isfinite(x):
            raise self.fail(where, "is not a finite number", "write an ordinary number", v)
        if abs(x) > MAX_NUMBER:  # no angle, length, offset or pixel of a shot is this large
            raise self.fail(where, f"is larger than {MAX_NUMBER:g} in size", "write an ordinary number", v)
        return x

    def vec(self, v: Any, where: str, n: int) -> tuple[float, ...]:
        if not isinstance(v, list) or len(v) != n:
            form = "[x, y]" if n == 2 else "[x, y, z]" if n == 3 else f"a list of {n} numbers"
            raise self.fail(where, f"is not a list of {n} numbers", f"write {form}", v)
        return tuple(self.number(x, join_path(where, i)) for i, x in enumerate(v))

    def string(self, v: Any, where: str) -> str:
        if not isinstance(v, str):
            raise self.fail(where, f"is a {json_type(v)}, not a string", 'write it in double quotes: "..."', v)
        return v

    def boolean(self, v: Any, where: str) -> bool:
        if not isinstance(v, bool):
            raise self.fail(where, f"is a {json_type(v)}, not true or false", "write true or false", v)
        return v

    def array(self, v: Any, where: str) -> list:
        if not isinstance(v, list):
            raise self.fail(where, f"is a {json_type(v)}, not a list", "write [...]", v)
        return v


def json_type(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int | float | NonFinite):
        return "number"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "list"
    if isinstance(v, dict):
        return "object"
    return type(v).__name__


def pairs_hook(pairs: list[tuple[str, Any]]) -> _Obj:
    obj = _Obj()
    dup = []
    for k, v in pairs:
        if k in obj:
            dup.append(k)
        obj[k] = v
    obj.duplicates = tuple(dup)
    return obj


def _parse_float(text: str) -> float | NonFinite:
    x = float(text)
    return x if math.isfinite(x) else NonFinite(text)  # 1e400 overflows: keep the text for the message


def _parse_int(text: str) -> int | NonFinite:
    # Python refuses to convert integers of over 4,300 digits (and slowly converts long ones): keep the text
    return int(text) if len(text) <= 24 else NonFinite(text, f"is a {len(text.lstrip('-'))}-digit number, too large")


def _check_depth(data: Any, src: Path) -> None:
    """Refuse JSON nested deeper than any shot is (a shot is at most about 7 levels deep)."""
    stack = [(data, 0)]
    while stack:
        v, d = stack.pop()
        if d > MAX_DEPTH:
            raise BadShotError(f"{src}: the JSON is nested more than {MAX_DEPTH} levels deep, deeper than any shot "
                               "field; check the file is a drawover shot")  # fmt: skip
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)


def parse_shot_json(text: str, src: Path) -> Any:
    """Parse a shot file's text: duplicate keys remembered, non-finite and huge numbers kept for the schema check.

    Raises
    ------
    BadShotError
        For a syntax error (naming the line and column) or nesting deeper than :data:`MAX_DEPTH`.
    """
    try:
        data = json.loads(text, object_pairs_hook=pairs_hook, parse_constant=NonFinite, parse_float=_parse_float,
                          parse_int=_parse_int)  # fmt: skip
    except json.JSONDecodeError as e:
        raise BadShotError(
            f"{src}: line {e.lineno} column {e.colno}: not valid JSON ({e.msg}); fix the syntax there"
        ) from None
    except RecursionError:
        raise BadShotError(f"{src}: the JSON is nested too deeply to read; check the file is a drawover shot") from None
    _check_depth(data, src)
    return data
