"""The shot document's history and its edits, without a session: states are never changed, undo gives them back."""

from __future__ import annotations

import copy

import pytest

from drawover.editor import edits
from drawover.editor.document import History


def _doc() -> dict:
    return {"format": "drawover.shot/1", "frames": [0, 40],
            "examples": [{"frame": 10, "drawing": "drawings/f0010.png", "before": 4, "after": 4,
                          "pose": {"joints": {}, "root_offset": [0, 0, 0]},
                          "anchors": [{"vertex": 3, "xy": [1.0, 2.0]}, {"edge": [4, 5], "t": 0.5, "xy": [3.0, 4.0]}]},
                         {"frame": 30, "drawing": "drawings/f0030.png", "before": 4, "after": 4, "pose": "auto",
                          "anchors": "auto", "pairs": [{"vertex": 1, "xy": [0.0, 0.0]}]}]}  # fmt: skip


EDITS = [
    lambda d: edits.set_example(d, 0, before=7, pose={"joints": {"a": {"rotvec": [0, 0, 1]}}, "root_offset": [0] * 3}),
    lambda d: edits.add_example(d, {"frame": 20, "drawing": "x.png", "before": 1, "after": 1, "anchors": []}),
    lambda d: edits.remove_example(d, 0),
    lambda d: edits.add_anchor(d, 0, {"vertex": 9, "xy": [5.0, 5.0]}),
    lambda d: edits.add_anchor(d, 1, {"vertex": 9, "xy": [5.0, 5.0]}),  # on "auto": the first anchor
    lambda d: edits.move_anchor(d, 0, 1, {"vertex": 8}),
    lambda d: edits.move_anchor(d, 0, 0, {"xy": [9.0, 9.0]}),
    lambda d: edits.delete_anchor(d, 0, 0),
    lambda d: edits.set_anchors(d, 0, "auto"),
]


@pytest.mark.parametrize("edit", EDITS)
def test_an_edit_leaves_its_input_as_it_was_and_shares_what_it_did_not_change(edit):
    d = _doc()
    before = copy.deepcopy(d)
    new = edit(d)
    assert d == before
    assert new != d
    untouched = [e for e in d["examples"] if any(e is f for f in new["examples"])]
    assert untouched, "an edit of one example copies the others"
    assert new["examples"][-1]["pairs"] is d["examples"][-1]["pairs"] or len(new["examples"]) < 2


def test_the_edits_do_what_they_say():
    d = _doc()
    assert [e["frame"] for e in edits.add_example(d, {**d["examples"][0], "frame": 20})["examples"]] == [10, 20, 30]
    assert edits.add_anchor(d, 1, {"vertex": 9, "xy": [5.0, 5.0]})["examples"][1]["anchors"] == [
        {"vertex": 9, "xy": [5.0, 5.0]}]
    moved = edits.move_anchor(d, 0, 1, {"vertex": 8})["examples"][0]["anchors"][1]
    assert moved == {"vertex": 8, "xy": [3.0, 4.0]}  # the edge and t went with the new mesh point
    assert edits.delete_anchor(d, 0, 0)["examples"][0]["anchors"] == [d["examples"][0]["anchors"][1]]


def test_undo_and_redo_give_back_the_states_themselves():
    d0 = _doc()
    h = History(d0)
    d1 = edits.set_example(d0, 0, before=2)
    d2 = edits.set_example(d1, 0, after=9)
    h.commit(d1)
    h.commit(d2)
    assert h.dirty and h.can_undo and not h.can_redo
    assert h.undo() and h.doc is d1
    assert h.undo() and h.doc is d0 and not h.dirty
    assert not h.undo()
    assert h.redo() and h.doc is d1
    h.commit(edits.set_example(d1, 0, after=1))
    assert not h.can_redo  # a new edit ends the redo


def test_a_gesture_is_one_step_and_each_update_starts_from_before_it():
    d0 = _doc()
    h = History(d0)
    for v in (1, 2, 3):
        base = h.gesture_base("drag")
        assert base is d0  # totals since the drag began apply to the state before it
        h.commit(edits.set_example(base, 0, before=v), "drag")
    assert h.doc["examples"][0]["before"] == 3
    assert h.undo() and h.doc is d0 and not h.can_undo


def test_a_step_groups_commits_and_an_error_puts_the_state_back():
    d0 = _doc()
    h = History(d0)
    with h.step():
        h.commit(edits.set_example(d0, 0, before=1))
        h.commit(edits.set_example(h.doc, 0, after=1))
    assert h.undo() and h.doc is d0 and not h.can_undo
    h.redo()
    done = h.doc
    v = h.version
    with pytest.raises(RuntimeError), h.step():
        h.commit(edits.remove_example(done, 0))
        raise RuntimeError("the drawing was refused")
    assert h.doc is done and h.version > v
    assert h.undo() and h.doc is d0  # nothing of the refused step is left in the history


def test_a_step_is_one_step_with_the_undo_list_full():
    from drawover.editor.document import UNDO_STEPS

    h = History(_doc())
    for v in range(UNDO_STEPS + 5):
        h.commit(edits.set_example(h.doc, 0, before=v % 7, after=v))
    full = h.doc
    with h.step():
        h.commit(edits.set_example(h.doc, 0, before=1))
        h.commit(edits.set_example(h.doc, 0, after=1))
    assert h.undo() and h.doc is full  # the two commits are one step
    h.redo()
    kept = len(h._undo)
    with pytest.raises(RuntimeError), h.step():
        h.commit(edits.remove_example(h.doc, 0))
        raise RuntimeError("refused")
    assert len(h._undo) == kept == UNDO_STEPS  # nothing of the refused step, and no older step lost
    oldest = h._undo[0][0]  # a step is (doc, files)
    for _ in range(UNDO_STEPS):
        h.undo()
    assert h.doc is oldest


def test_saved_state():
    h = History(_doc(), saved=False)
    assert h.dirty  # a new shot is not written yet
    h.mark_saved()
    assert not h.dirty
    h.commit(edits.set_example(h.doc, 0, before=0))
    assert h.dirty
    h.undo()
    assert not h.dirty
