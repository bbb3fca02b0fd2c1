"""A character drawn moved so far that part of it leaves the picture: the warp's pairs whose mesh point the edited
pose puts outside the image are left out of the warp, and the shot is stylized instead of refused.

The case is issue 12's yardstick's fresh PlatformerCharacter root case (``benchmarks/bench_witness.py``, seed 2026),
which found it: the body moved 44 % of its height up and to the left in the image plane, its head leaving the frame,
``pose: "auto"`` and ``anchors: "auto"``; it was refused with "correspondence (mesh side) …: point (250.5, -1.4) px
lies outside the 640x480 image". The result's vertices over the eased range must be nearer the truth than the
unedited motion's by far (a plain mean distance written here).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from benchmarks import bench_witness as bw
from drawover.demo.ground_truth import anchored_shot, case_drawing, make_case, truth_vertices
from drawover.rig.skinning import pose_clip
from drawover.stylize.pipeline import stylize, stylized_vertices


def test_a_character_drawn_partly_outside_the_picture_is_stylized(assets, tmp_path):
    loaded: dict = {}
    spec = bw.case_spec("PlatformerCharacter", "root", bw.SETS["fresh"], loaded)
    c, clip, cam, _, _ = bw.load("PlatformerCharacter", loaded)
    te = spec["te"]
    room = min(8, te, clip.n_frames - 1 - te)
    case = make_case(c, clip, cam, te, room, room, {}, root_offset=tuple(spec["root_offset"]))
    drawing = case_drawing(c, case, seed=spec["drawing_seed"])
    shot = anchored_shot(case, drawing.write(tmp_path, "edge")["png"], ())
    shot = dataclasses.replace(shot, examples=(dataclasses.replace(shot.examples[0], pose="auto", anchors="auto"),))

    res = stylize(shot, c, clip, cam)

    frames = np.arange(te - room, te + room + 1)
    V_true = truth_vertices(c, case, frames)
    err = np.linalg.norm(stylized_vertices(c, res, frames) - V_true, axis=-1).mean()
    err0 = np.linalg.norm(pose_clip(c, clip, frames) - V_true, axis=-1).mean()
    print(f"mean vertex error {err:.4f} against {err0:.4f} unedited")
    assert err <= 0.3 * err0
