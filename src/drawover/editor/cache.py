"""One store for everything the editor keeps to avoid recomputing, under explicit keys.

An entry is named ``(kind, key)``. The kind says what it is and how many of its kind are kept (least recently used
go first); the key is everything the value depends on, spelled out, so no entry can be read for a state it was
not made for:

=============  =======================================================================  ====
kind           key                                                                      kept
=============  =======================================================================  ====
``clip``       every example's timing and pose (``"export"``: and what ``"auto"`` fits)  8
``frame``      mode, its state key, frame, style, scale, background (PNG bytes)         96
``posed``      frame and the poses' key (the rendered mesh at an example frame)         8
``ink``        the drawing file's path and stamp (its ink map and ``Drawing``)          8
``drawing``    example, drawing digest, whether it has anchors (as the pipeline reads)  8
``stylized``   the whole state (the shot stylized)                                      1
``preview``    frame, the whole state, scale (PNG bytes)                                8
``found``      frame, anchors, drawing digest, posed mesh digest (stage 2)              8
``found_last`` frame, posed mesh digest, drawing digest (the last full stage 2 there)   8
``fit``        the poses' and ``"auto"`` inputs' key, example (a pose fit)               8
``digest``     a drawing file's path and stamp (the digest of its bytes)                64
=============  =======================================================================  ====
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

__all__ = ["Cache", "SIZES", "key_of"]

SIZES = {"clip": 8, "frame": 96, "posed": 8, "ink": 8, "drawing": 8, "stylized": 1, "preview": 8, "found": 8,
         "found_last": 8, "fit": 8, "digest": 64}  # fmt: skip
"""Entries kept per kind."""


def key_of(value: Any) -> str:
    """A JSON spelling of ``value`` (keys sorted): a cache key part for a piece of the shot document."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


class Cache:
    """Least-recently-used entries by kind (see the module notes).

    Each read and write is locked (requests, jobs and the warm-up share the cache); ``make`` runs outside the lock,
    so two requests may make the same entry at once, and the first one kept wins (:meth:`keep`).

    Parameters
    ----------
    sizes : dict of str to int, optional
        Entries kept per kind (default :data:`SIZES`); a kind not named is refused.
    """

    def __init__(self, sizes: dict[str, int] | None = None) -> None:
        self.sizes = dict(SIZES if sizes is None else sizes)
        self._entries: dict[str, OrderedDict] = {kind: OrderedDict() for kind in self.sizes}
        self._lock = threading.Lock()

    def _of(self, kind: str) -> OrderedDict:
        try:
            return self._entries[kind]
        except KeyError:
            raise ValueError(f"cache kind {kind!r}: use one of {', '.join(self.sizes)}") from None

    def __contains__(self, item: tuple[str, Hashable]) -> bool:
        kind, key = item
        with self._lock:
            return key in self._of(kind)

    def get(self, kind: str, key: Hashable, make: Callable[[], Any] | None = None) -> Any:
        """The entry, or (when missing) ``make()`` kept and returned; None when missing and no ``make``."""
        entries = self._of(kind)
        with self._lock:
            if key in entries:
                entries.move_to_end(key)
                return entries[key]
        if make is None:
            return None
        return self.keep(kind, key, make())

    def put(self, kind: str, key: Hashable, value: Any) -> Any:
        """Keep ``value`` (dropping the least recently used of its kind past the size). Returns it."""
        entries = self._of(kind)
        with self._lock:
            entries[key] = value
            entries.move_to_end(key)
            while len(entries) > self.sizes[kind]:
                entries.popitem(last=False)
        return value

    def count(self, kind: str) -> int:
        """Entries of ``kind`` kept now."""
        with self._lock:
            return len(self._of(kind))

    def keep(self, kind: str, key: Hashable, value: Any) -> Any:
        """The entry already there (made meanwhile by another request), else ``value`` kept. Returns which."""
        entries = self._of(kind)
        with self._lock:
            if key in entries:
                entries.move_to_end(key)
                return entries[key]
            entries[key] = value
            while len(entries) > self.sizes[kind]:
                entries.popitem(last=False)
        return value
