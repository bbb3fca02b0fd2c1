"""The snapping adapter: chain points as shot-file mesh points, and ink snapping."""

from __future__ import annotations

import types

import numpy as np
import pytest

from drawover.editor.snap import InkMap, load_ink, snap_to_chains


def test_snap_to_chains_writes_vertices_and_edges():
    chains = types.SimpleNamespace(
        xy=np.array([[5.0, 5.0], [20.0, 5.0], [40.0, 5.0]]),
        vertex=np.array([[3, 4, 5], [3, 4, 5], [3, 4, 5]]),
        bary=np.array([[1.0, 0.0, 0.0], [0.3, 0.7, 0.0], [0.5, 0.3, 0.2]]),
    )
    assert snap_to_chains(chains, np.array([6.0, 5.0])).anchor == {"vertex": 3}
    assert snap_to_chains(chains, np.array([21.0, 6.0])).anchor == {"edge": [4, 3], "t": 0.3}
    inside = snap_to_chains(chains, np.array([40.0, 6.0])).anchor  # inside a face: its two main corners
    assert inside["edge"] == [3, 4] and inside["t"] == pytest.approx(0.375)
    assert snap_to_chains(chains, np.array([200.0, 6.0])) is None


def test_ink_map_snaps_to_the_middle_of_the_nearest_stroke():
    mask = np.zeros((60, 80), bool)
    mask[20:25, 10:70] = True  # a 5 px stroke, rows 20..24: its middle is row 22
    ink = InkMap(mask)
    x, y = ink.snap(np.array([30.2, 35.0]))
    assert 19 <= y - 0.5 <= 25 and ink.on_ink((x, y)) and y == pytest.approx(22.5)
    assert ink.snap(np.array([30.0, 58.0]), radius_px=10) is None
    assert not InkMap(np.zeros((10, 10), bool)).has_ink and InkMap(np.zeros((10, 10), bool)).snap([3, 3]) is None
    # a given centre line wins over the stroke's own middle
    centre = np.zeros((60, 80), bool)
    centre[21, 10:70] = True
    ink2 = InkMap(ink.ink, centre=centre)
    assert ink2.snap(np.array([30.2, 35.0]))[1] == pytest.approx(21.5)


def test_load_ink_reads_the_drawing_as_the_pipeline_does(tmp_path):
    from PIL import Image

    img = np.full((40, 60, 3), 250, np.uint8)
    img[18:22, 5:55] = 30
    Image.fromarray(img).save(tmp_path / "d.png")
    ink, drawing = load_ink(tmp_path / "d.png", (60, 40))
    assert drawing is not None and ink.has_ink and ink.on_ink(ink.snap([30.0, 10.0]))
    Image.fromarray(np.full((40, 60, 3), 250, np.uint8)).save(tmp_path / "blank.png")
    ink, drawing = load_ink(tmp_path / "blank.png", (60, 40))
    assert drawing is None and not ink.has_ink


def test_carry_over_keeps_the_curves_between_unchanged_anchors():
    from drawover.editor.preview import carry_over
    from drawover.shot import Anchor
    from drawover.stylize.correspond import Correspondences

    curve = types.SimpleNamespace  # the fields carry_over reads
    old = [{"vertex": 1, "xy": [1, 1]}, {"vertex": 2, "xy": [2, 2]}, {"vertex": 3, "xy": [3, 3]}]
    rows = 3 + 4 + 5  # three anchors, then the pairs of curve 0 (anchors 0-1) and curve 1 (anchors 1-2)
    prev = Correspondences(
        vertex=np.tile([[7, 8, 9]], (rows, 1)), bary=np.tile([[1.0, 0, 0]], (rows, 1)),
        xy=np.arange(rows * 2, dtype=float).reshape(rows, 2), mesh_xy=np.zeros((rows, 2)),
        curve=np.array([-1] * 3 + [0] * 4 + [1] * 5), anchor=np.array([0, 1, 2] + [-1] * 9),
        curves=(curve(id=0, anchors=(0, 1), used=True), curve(id=1, anchors=(1, 2), used=True)),
    )  # fmt: skip
    new = [old[0], old[1], {"vertex": 3, "xy": [9, 9]}]  # the third anchor dragged
    parsed = [Anchor(a["vertex"], None, 0.0, tuple(a["xy"])) for a in new]
    q = carry_over(prev, old, parsed, new)
    assert len(q.xy) == 3 + 4 and list(q.curve) == [-1] * 3 + [0] * 4  # curve 1 touches the moved anchor
    assert q.xy[2].tolist() == [9, 9] and np.array_equal(q.xy[3:], prev.xy[3:7])
    # an anchor deleted in the middle: both of its curves go
    q = carry_over(prev, old, [parsed[0], parsed[2]], [new[0], old[2]])
    assert len(q.xy) == 2
