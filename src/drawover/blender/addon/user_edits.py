"""Keep what the user placed by hand in ``shot.json`` when Stylize writes it again.

Stylize writes the shot from the scene each time, but an animator may have opened ``shot.json`` in
``drawover edit`` and placed anchors, given pairs or set a pose edit for a drawing. Those are the user's
work: for each example frame that is still marked, they are carried over into the new shot instead of the
panel's ``"auto"`` settings.
"""

from __future__ import annotations

import json
from pathlib import Path

#: Example fields that hold hand-made work when they are lists / objects rather than ``"auto"``.
KEPT = {"anchors": list, "pairs": list, "pose": dict}


def previous_examples(path: Path) -> dict[int, dict]:
    """The examples of an existing shot file by frame; empty when there is none or it cannot be read."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(doc, dict) or not isinstance(doc.get("examples"), list):
        return {}
    out = {}
    for ex in doc["examples"]:
        if isinstance(ex, dict) and isinstance(ex.get("frame"), int):
            out[ex["frame"]] = ex
    return out


def keep_user_edits(examples: list[dict], previous: dict[int, dict]) -> list[int]:
    """Copy hand-made ``anchors``, ``pairs`` and ``pose`` from ``previous`` into ``examples`` (in place).

    Returns the frames whose example kept something.
    """
    kept = []
    for ex in examples:
        old = previous.get(ex["frame"])
        if old is None:
            continue
        hit = False
        for key, kind in KEPT.items():
            if isinstance(old.get(key), kind) and old[key]:
                ex[key] = old[key]
                hit = True
        if hit:
            kept.append(ex["frame"])
    return kept
