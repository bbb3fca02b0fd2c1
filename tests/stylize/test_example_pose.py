"""Where a pose fit starts: the same clip and start for the pipeline, ``drawover fit-pose`` and the editor's Fit.

The truth is built by hand in the test: the shot's other example's pose edit eased by the motion edit, plus this
example's lengths (its rotations are where the fit starts). Each caller's call of ``fit_pose`` is intercepted and
the clip it was given is compared with that at the example frame.
"""

from __future__ import annotations

import json
import types

import numpy as np
import pytest

from drawover.rig.fk import forward_kinematics
from drawover.stylize.motion_edit import MotionEdit, apply_motion_edits, pose_offset


class _Stop(Exception):
    """Raised by the intercepted fit once it has recorded its arguments."""


@pytest.fixture
def calls(monkeypatch):
    got: list[dict] = []

    def fake(character, clip, frame, camera, drawing, **kw):
        got.append({"clip": clip, "frame": frame, **kw})
        raise _Stop

    monkeypatch.setattr("drawover.stylize.pose_fit.fit_pose", fake)
    return got


@pytest.fixture
def two_drawing_shot(tmp_path):
    """The demo shot (creature): drawing 0 with a hand-made pose (a turned thigh, a longer shin), drawing 1's
    posed range reaching drawing 0's frame."""
    import dataclasses

    from drawover.demo.creature import build_creature
    from drawover.demo.dance import dance_animation
    from drawover.demo.run import make_demo_shot
    from drawover.io.gltf_read import load_gltf
    from drawover.io.gltf_write import write_glb

    c = build_creature()
    c = dataclasses.replace(c, animations=(dance_animation(c.skeleton),))
    write_glb(c, tmp_path / "creature.glb")
    shot_path = make_demo_shot(load_gltf(tmp_path / "creature.glb"), tmp_path / "creature.glb", tmp_path, (320, 240))
    data = json.loads(shot_path.read_text())
    e0, e1 = data["examples"][:2]
    e0["pose"] = {"joints": {"thigh_L": {"rotvec": [0.3, 0.0, 0.1]}, "shin_L": {"translation": [0.0, 0.05, 0.0]}},
                  "root_offset": [0.0, 0.0, 0.0]}  # fmt: skip
    e1["before"] = e1["after"] = abs(e1["frame"] - e0["frame"]) + 3
    e1["pose"] = {"joints": {"upper_arm_R": {"rotvec": [0.0, 0.0, 0.5]}}, "root_offset": [0.0, 0.0, 0.0]}
    for e in (e0, e1):
        e.pop("pairs", None)
    shot_path.write_text(json.dumps(data))
    return shot_path


def _truth(shot_path):
    """By hand: drawing 1's edit eased by the motion edit, and drawing 0's shin length, at drawing 0's frame."""
    from drawover.shot import open_shot

    shot, character, clip = open_shot(shot_path, check_drawings=False)
    e0, e1 = shot.examples[:2]
    sk = character.skeleton
    shin = {"shin_L": types.SimpleNamespace(translation=(0.0, 0.05, 0.0))}
    edits = [MotionEdit(e1.frame, e1.before, e1.after, pose_offset(sk, clip, e1.frame, e1.pose.joints)),
             MotionEdit(e0.frame, e0.before, e0.after, pose_offset(sk, clip, e0.frame, shin))]  # fmt: skip
    return character, forward_kinematics(sk, apply_motion_edits(clip, edits).frames([e0.frame]))[0], e0.frame


def _check(character, call, G_truth, frame):
    assert call["frame"] == frame
    G = forward_kinematics(character.skeleton, call["clip"].frames([frame]))[0]
    assert np.abs(G - G_truth).max() <= 1e-9
    assert {n: list(v) for n, v in call["start"].items()} == {"thigh_L": [0.3, 0.0, 0.1]}


def test_the_cli_and_the_editor_start_the_fit_from_the_same_clip(two_drawing_shot, calls):
    from drawover.cli import main
    from drawover.editor.session import Session

    character, G_truth, te = _truth(two_drawing_shot)
    with pytest.raises(_Stop):
        main(["fit-pose", str(two_drawing_shot), "--example", "0"])
    s = Session(two_drawing_shot)
    with pytest.raises(_Stop):
        s.fit_pose(te)
    s.close()
    assert len(calls) == 2
    for call in calls:
        _check(character, call, G_truth, te)
    # negative control: without drawing 1's edit the clip at te is not the same
    from drawover.shot import open_shot

    _, _, clip = open_shot(two_drawing_shot, check_drawings=False)
    G_raw = forward_kinematics(character.skeleton, clip.frames([te]))[0]
    assert np.abs(G_raw - G_truth).max() > 1e-3


def test_the_pipeline_starts_an_automatic_pose_from_the_same_clip(two_drawing_shot, calls):
    from drawover.shot import open_shot
    from drawover.stylize.example_pose import edited_clip

    data = json.loads(two_drawing_shot.read_text())
    data["examples"][0]["pose"] = "auto"  # no hand-made pose: the fit starts from the capture plus drawing 1
    two_drawing_shot.write_text(json.dumps(data))
    shot, character, clip = open_shot(two_drawing_shot, check_drawings=False)
    with pytest.raises(_Stop):
        edited_clip(shot, character, clip)
    e0, e1 = shot.examples[:2]
    G_truth = forward_kinematics(character.skeleton, apply_motion_edits(clip, [MotionEdit(
        e1.frame, e1.before, e1.after, pose_offset(character.skeleton, clip, e1.frame, e1.pose.joints))]).frames(
        [e0.frame]))[0]  # fmt: skip
    G = forward_kinematics(character.skeleton, calls[0]["clip"].frames([e0.frame]))[0]
    assert np.abs(G - G_truth).max() <= 1e-9 and not calls[0]["start"]
