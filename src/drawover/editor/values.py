"""Numbers from a request body, checked before they are converted: JSON gives any type and any size.

A value is taken only when it is a JSON number (not a boolean, a string or a list) whose size is within a bound
checked *before* the conversion to float (``float(10**400)`` raises), and finite (Python's JSON reader takes
``NaN`` and ``Infinity``). Anything else is None, and the caller refuses it naming its field.
"""

from __future__ import annotations

import math
import reprlib
from typing import Any

import numpy as np

__all__ = ["brief", "number", "numbers"]

_BRIEF = reprlib.Repr()
_BRIEF.maxlevel, _BRIEF.maxlist, _BRIEF.maxdict, _BRIEF.maxstring, _BRIEF.maxlong = 2, 4, 4, 30, 20


def number(value: Any, bound: float) -> float | None:
    """``value`` as a float when it is a finite JSON number of magnitude at most ``bound``; else None."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if isinstance(value, int) and abs(value) > bound:  # before float(): a 400-digit integer overflows it
        return None
    f = float(value)
    return f if math.isfinite(f) and abs(f) <= bound else None


def numbers(value: Any, n: int, bound: float) -> np.ndarray | None:
    """``value`` as ``(n,)`` floats when it is a JSON list of ``n`` numbers each taken by :func:`number`; else None."""
    if not isinstance(value, list | tuple) or len(value) != n:
        return None
    out = [number(v, bound) for v in value]
    return None if any(v is None for v in out) else np.array(out, dtype=np.float64)


def brief(value: Any) -> str:
    """A short ``repr`` of ``value`` for a message (long strings, lists and deep nesting cut)."""
    try:
        return _BRIEF.repr(value)
    except ValueError:  # an integer past Python's 4300 digits for str()
        return f"a {type(value).__name__}"
