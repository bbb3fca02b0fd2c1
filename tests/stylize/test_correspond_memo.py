"""The correspondence stage remembers per drawing what depends only on it: after one anchor moves, only the curves
touching it are traced again, and the result is the one a fresh run gives."""

from __future__ import annotations

import dataclasses

import numpy as np

import drawover.stylize.correspond as correspond_module
from drawover.shot import Anchor
from tests.stylize.test_correspond import _run, _spread_anchors, scene  # noqa: F401 - scene is a fixture

FIELDS = ("vertex", "bary", "xy", "mesh_xy", "curve", "anchor")


def _moved(anchors: list[Anchor], i: int, dxy=(4.0, -3.0)) -> list[Anchor]:
    a = anchors[i]
    return [*anchors[:i], dataclasses.replace(a, xy=(a.xy[0] + dxy[0], a.xy[1] + dxy[1])), *anchors[i + 1 :]]


def _same(a, b) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    facts = lambda r: [(c.id, c.anchors, c.used, c.pairs) for c in r.curves]  # noqa: E731
    assert facts(a) == facts(b)
    for ca, cb in zip(a.curves, b.curves, strict=True):
        np.testing.assert_array_equal(ca.drawing_curve, cb.drawing_curve)


def test_after_one_anchor_moves_only_its_curves_are_traced_again(scene, monkeypatch):  # noqa: F811
    anchors = _spread_anchors(scene, 10)
    first = _run(scene, anchors)
    traced = []
    real = correspond_module._drawing_curve

    def counting(cid, ij, *args, **kw):
        traced.append(ij)
        return real(cid, ij, *args, **kw)

    monkeypatch.setattr(correspond_module, "_drawing_curve", counting)
    again = _run(scene, anchors)
    assert traced == []  # nothing changed: nothing traced
    _same(again, first)
    moved = _moved(anchors, 3)
    after = _run(scene, moved)
    touching = [c.anchors for c in after.curves if 3 in c.anchors]
    assert touching and sorted(traced) == sorted(touching)  # only the curves that end at anchor 3
    assert len(traced) < len(after.curves)
    # the same as a run with nothing remembered (a new Drawing object: nothing remembered for it)
    fresh = _run({**scene, "drawing": dataclasses.replace(scene["drawing"])}, moved)
    _same(after, fresh)
    assert not np.array_equal(after.xy, first.xy)  # negative control: the move did change the pairs
