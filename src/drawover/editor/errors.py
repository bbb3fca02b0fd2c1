"""The editor's refusal: a :class:`~drawover.errors.DrawoverError` with the HTTP status that goes with it."""

from __future__ import annotations

from drawover.errors import DrawoverError

__all__ = ["EditorError"]


class EditorError(DrawoverError):
    """A request the editor refuses; ``status`` is the HTTP status that goes with it.

    Parameters
    ----------
    status : int
        400 bad request, 404 unknown example/anchor, 409 conflict, 413 too large, 415 wrong type,
        422 a value that does not fit the shot.
    message : str
        What is wrong and what to do, for the status line.
    """

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
