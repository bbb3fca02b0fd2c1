"""``drawover stylize`` on fully automatic shots (``pose: "auto"``, ``anchors: "auto"``): one that fits, one that
cannot be fitted.

The first is CesiumMan's own ground-truth drawing (a known pose offset): the run succeeds, says what it found and
writes the fitted pose into report.json in the shot's ``pose`` form, which a shot accepts as it is.

The shot names CesiumMan, but its drawing shows the Fox (a ground-truth drawing of the Fox, framed by its own auto
camera so that it fills the image as CesiumMan does).
The pose fit must refuse rather than contort CesiumMan onto it: one line on stderr saying "could not fit" and
naming the residual, exit status 2, and no stylized.glb written.
"""

from __future__ import annotations

import json

import numpy as np

from drawover.cli import main
from drawover.demo.ground_truth import case_drawing, make_case, write_case
from drawover.io.load import load_character
from drawover.view.sequence import clip_camera


def _no_change(p: np.ndarray) -> np.ndarray:
    return np.zeros_like(p)


def test_stylize_fully_automatic_reports_the_fitted_pose(assets, tmp_path, capsys):
    from drawover.io.shot import open_shot

    man = load_character(assets / "CesiumMan/CesiumMan.glb")
    clip = man.clip(0, 24)
    cam = clip_camera(man, clip, "auto", 320, 240)
    joints = {"Skeleton_torso_joint_2": (0.0, 0.35, 0.2), "Skeleton_arm_joint_L__4_": (0.0, 0.35, 0.45),
              "Skeleton_arm_joint_R__2_": (-0.45, 0.0, 0.25), "leg_joint_L_2": (0.5, 0.0, 0.17)}  # fmt: skip
    case = make_case(man, clip, cam, clip.n_frames // 2, 4, 4, joints, field=_no_change)
    shot_path = write_case(man, case, case_drawing(man, case, seed=3), tmp_path / "shot", anchors=())
    shot = json.loads(shot_path.read_text())
    shot["examples"][0].update(pose="auto", anchors="auto")
    shot_path.write_text(json.dumps(shot))
    out = tmp_path / "out"
    code = main(["stylize", str(shot_path), "--out", str(out), "--no-render", "--no-progress"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "automatic correspondence (" in printed and "pose fitted to the drawing: fitted" in printed
    ex = json.loads((out / "report.json").read_text())["examples"][0]
    assert ex["auto_anchors"] is True and ex["traced_pairs"] >= 100
    fit = ex["pose_fit"]
    assert fit["residual_px_after"] < 0.5 * fit["residual_px_before"]
    assert len(fit["pose"]["joints"]) >= 3
    # the fitted pose, pasted into the shot in place of "auto", is a valid pose
    shot["examples"][0]["pose"] = fit["pose"]
    shot_path.write_text(json.dumps(shot))
    parsed, _, _ = open_shot(shot_path)
    assert set(parsed.examples[0].pose.joints) == set(fit["pose"]["joints"])


def test_stylize_refuses_a_drawing_of_something_else(assets, tmp_path, capsys):
    man = load_character(assets / "CesiumMan/CesiumMan.glb")
    clip = man.clip(0, 24)
    cam = clip_camera(man, clip, "auto", 320, 240)
    case = make_case(man, clip, cam, clip.n_frames // 2, 4, 4, {}, field=_no_change)
    fox = load_character(assets / "Fox/Fox.glb")
    fclip = fox.clip(0, 24)
    fcam = clip_camera(fox, fclip, "auto", 320, 240)  # the Fox framed as CesiumMan is: a figure of the same size
    fox_case = make_case(fox, fclip, fcam, fclip.n_frames // 2, 0, 0, {}, field=_no_change)
    shot_path = write_case(man, case, case_drawing(fox, fox_case, seed=2), tmp_path / "shot", anchors=())
    shot = json.loads(shot_path.read_text())
    shot["examples"][0].update(pose="auto", anchors="auto")
    shot_path.write_text(json.dumps(shot))
    out = tmp_path / "out"
    code = main(["stylize", str(shot_path), "--out", str(out), "--no-render", "--no-progress"])
    err = capsys.readouterr().err
    print(err)
    assert code == 2, err
    assert err.count("\n") == 1 and "could not fit" in err and "residual" in err and "px" in err
    assert "examples[0].pose = 'auto'" in err
    assert not (out / "stylized.glb").exists()
