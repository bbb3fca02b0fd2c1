"""Every change the editor makes to a shot document, as a pure function: a state in, a new state out.

States follow :func:`drawover.shot.shot_to_dict`'s form. A new state shares what did not change with the old one
(the other examples, their pairs), so states must never be changed in place; these functions copy the path down
to what they change. None of them checks the result against the character: the session does that
(:func:`drawover.shot.validate_shot`) before making it current (:class:`drawover.editor.document.History`).
"""

from __future__ import annotations

import copy
from typing import Any

__all__ = [
    "add_anchor",
    "add_example",
    "delete_anchor",
    "move_anchor",
    "remove_example",
    "set_anchors",
    "set_example",
]

Doc = dict[str, Any]


def set_example(doc: Doc, k: int, **fields: Any) -> Doc:
    """``doc`` with example ``k``'s ``fields`` replaced (``before``, ``after``, ``drawing``, ``pose``, ``anchors``)."""
    examples = list(doc["examples"])
    examples[k] = {**examples[k], **copy.deepcopy(fields)}
    return {**doc, "examples": examples}


def add_example(doc: Doc, entry: dict[str, Any]) -> Doc:
    """``doc`` with example ``entry`` added, the examples in frame order."""
    examples = sorted([*doc["examples"], copy.deepcopy(entry)], key=lambda e: e["frame"])
    return {**doc, "examples": examples}


def remove_example(doc: Doc, k: int) -> Doc:
    """``doc`` without example ``k``."""
    return {**doc, "examples": [e for i, e in enumerate(doc["examples"]) if i != k]}


def set_anchors(doc: Doc, k: int, anchors: list[dict[str, Any]] | str) -> Doc:
    """Example ``k``'s anchors replaced: a list of anchor entries, or ``"auto"``."""
    return set_example(doc, k, anchors=anchors)


def _placed(doc: Doc, k: int) -> list[dict[str, Any]]:
    anchors = doc["examples"][k].get("anchors", [])
    return [] if anchors == "auto" else list(anchors)


def add_anchor(doc: Doc, k: int, entry: dict[str, Any]) -> Doc:
    """Anchor ``entry`` (a mesh point and its ``xy``) added to example ``k`` (ending ``"auto"``)."""
    return set_anchors(doc, k, [*_placed(doc, k), entry])


def move_anchor(doc: Doc, k: int, i: int, new: dict[str, Any]) -> Doc:
    """Anchor ``i`` of example ``k`` with ``new`` ends: a mesh point (``vertex``, or ``edge`` and ``t``), ``xy``."""
    anchors = _placed(doc, k)
    a = dict(anchors[i])
    if "vertex" in new or "edge" in new:
        for f in ("vertex", "edge", "t"):
            a.pop(f, None)
    a.update(new)
    anchors[i] = {f: a[f] for f in ("vertex", "edge", "t", "xy") if f in a}
    return set_anchors(doc, k, anchors)


def delete_anchor(doc: Doc, k: int, i: int) -> Doc:
    """Example ``k`` without its anchor ``i``."""
    return set_anchors(doc, k, [a for j, a in enumerate(_placed(doc, k)) if j != i])
