"""The one exception family of drawover.

Every problem caused by input (a file, a shot field, a command-line option) raises a subclass of
:class:`DrawoverError` whose message says what is wrong, where (file, field, frame) and what to do.
The CLI prints that message on one line and exits with status 2.
"""

from __future__ import annotations


class DrawoverError(Exception):
    """Base class of every error drawover raises on purpose."""


class BadFileError(DrawoverError):
    """A file cannot be read: missing, truncated, malformed or inconsistent."""


class BadShotError(DrawoverError):
    """A shot file or command-line request names something that does not exist or makes no sense."""


class SolverError(DrawoverError):
    """A numerical stage could not produce a trustworthy result."""


def file_error(path: object, problem: str, fix: str = "") -> BadFileError:
    """Build a :class:`BadFileError` with the standard ``path: problem; fix`` message."""
    msg = f"{path}: {problem}"
    if fix:
        msg += f"; {fix}"
    return BadFileError(msg)
