"""The editor's one cache: entries by kind and key, the least recently used of a kind dropped past its size."""

from __future__ import annotations

import pytest

from drawover.editor.cache import Cache


def test_entries_are_kept_by_kind_and_key_and_the_least_recently_used_goes_first():
    c = Cache({"a": 2, "b": 1})
    made = []

    def make(v):
        made.append(v)
        return v

    assert c.get("a", 1, lambda: make("one")) == "one"
    assert c.get("a", 1, lambda: make("again")) == "one"  # kept: not made twice
    c.put("a", 2, "two")
    c.get("a", 1)  # 1 is now the most recently used
    c.put("a", 3, "three")
    assert ("a", 1) in c and ("a", 2) not in c and ("a", 3) in c
    c.put("b", 1, "other kind")  # kinds do not share keys or room
    assert c.get("a", 1) == "one" and c.get("b", 1) == "other kind" and c.count("a") == 2
    assert made == ["one"]
    assert c.get("a", 99) is None
    assert c.keep("a", 3, "late") == "three"  # made meanwhile by another request: that one stays


def test_an_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="cache kind 'nope'"):
        Cache().get("nope", 1)
