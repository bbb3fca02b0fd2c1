"""``drawover stylize`` on fully automatic shots (``pose: "auto"``, ``anchors: "auto"``): one that fits, one that
cannot be fitted.

The first is CesiumMan's own ground-truth drawing (a known pose offset): the run succeeds, says what it found and
writes the fitted pose into report.json in the shot's ``pose`` form, which a shot accepts as it is.

The shot names CesiumMan, but its drawing shows the Fox (a ground-truth drawing of the Fox, framed by its own auto
camera so that it fills the image as CesiumMan does).
The pose fit must refuse rather than contort CesiumMan onto it: one line on stderr saying "could not fit" and
naming the residual, exit status 2, and no stylized.glb written.

``drawover fit-pose`` on the same CesiumMan shot: the real fit prints its depth alternatives, and ``--alternative N
--write`` writes that one's pose; with a made-up partly fitted result (``tests/_fake_fit.py``) it names what is not
explained, exits 2 and writes nothing.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from drawover.cli import main
from drawover.demo.ground_truth import case_drawing, make_case, write_case
from drawover.io.load import load_character
from drawover.view.sequence import clip_camera


def _no_change(p: np.ndarray) -> np.ndarray:
    return np.zeros_like(p)


def _cesium_shot(assets, tmp_path, **example) -> Path:
    """CesiumMan's own ground-truth drawing (four joints offset) as a one-example shot; ``example`` overrides
    fields of the example (``pose="auto"``)."""
    man = load_character(assets / "CesiumMan/CesiumMan.glb")
    clip = man.clip(0, 24)
    cam = clip_camera(man, clip, "auto", 320, 240)
    joints = {"Skeleton_torso_joint_2": (0.0, 0.35, 0.2), "Skeleton_arm_joint_L__4_": (0.0, 0.35, 0.45),
              "Skeleton_arm_joint_R__2_": (-0.45, 0.0, 0.25), "leg_joint_L_2": (0.5, 0.0, 0.17)}  # fmt: skip
    case = make_case(man, clip, cam, clip.n_frames // 2, 4, 4, joints, field=_no_change)
    shot_path = write_case(man, case, case_drawing(man, case, seed=3), tmp_path / "shot", anchors=())
    shot = json.loads(shot_path.read_text())
    shot["examples"][0].update(example)
    shot_path.write_text(json.dumps(shot))
    return shot_path


def test_stylize_fully_automatic_reports_the_fitted_pose(assets, tmp_path, capsys):
    from drawover.shot import open_shot

    shot_path = _cesium_shot(assets, tmp_path, pose="auto", anchors="auto")
    shot = json.loads(shot_path.read_text())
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


def test_fit_pose_prints_the_alternatives_and_writes_the_one_chosen(assets, tmp_path, capsys, monkeypatch):
    """The real fit: CesiumMan's drawing is explained as well by depth-flipped poses (two, measured)."""
    import drawover.stylize.pose_fit as pf
    from drawover.shot import load_shot

    shot_path = _cesium_shot(assets, tmp_path, anchors=[])
    fits = []
    real = pf.fit_pose
    monkeypatch.setattr(pf, "fit_pose", lambda *a, **kw: fits.append(real(*a, **kw)) or fits[-1])
    code = main(["fit-pose", str(shot_path), "--example", "0", "--write", "--alternative", "0"])
    out, err = capsys.readouterr()
    assert code == 0, err
    fit = fits[0]
    assert fit.converged and not fit.partial and fit.alternatives, fit.message
    lines = out.splitlines()
    assert lines[0].startswith("examples[0] (frame ") and ": fitted " in lines[0]
    for i, a in enumerate(fit.alternatives):  # one line each: what was flipped, residual, prior cost
        line = next(x for x in lines if x.startswith(f"  alternative {i}: "))
        assert f"residual {a.residual_px:.2f} px" in line and f"prior cost {a.prior_cost:.4f}" in line, line
    assert sum(x.startswith("  alternative ") for x in lines) == len(fit.alternatives)
    assert f"wrote alternative 0's pose of examples[0] into {shot_path}" in out
    pose = load_shot(shot_path).examples[0].pose
    alt = fit.alternatives[0]
    assert set(pose.joints) == set(alt.joints)
    for name, rv in alt.joints.items():
        np.testing.assert_allclose(pose.joints[name].rotvec, rv, atol=1e-6)
    np.testing.assert_allclose(pose.root_offset, alt.root_offset, atol=1e-6)
    assert any(not np.allclose(fit.joints.get(n, 0.0), rv, atol=1e-3) for n, rv in alt.joints.items())


def test_fit_pose_partly_fitted_is_not_written(assets, tmp_path, capsys, monkeypatch):
    from drawover.stylize.pose_parts import PartFlag
    from tests._fake_fit import alternative, fake_pose_fit, patch_fit_pose

    shot_path = _cesium_shot(assets, tmp_path, anchors=[])
    before = shot_path.read_bytes()
    arm = PartFlag("unexplained", "Skeleton_arm_joint_L__4_", (200.0, 60.0, 240.0, 110.0), 14.2, 61.0)
    stray = PartFlag("stray", "leg_joint_L_2", (10.0, 200.0, 60.0, 230.0), 30.0, 40.0)
    flip = alternative("leg_joint_L_2", {"leg_joint_L_2": (-0.5, 0.0, 0.0)})
    patch_fit_pose(monkeypatch, fake_pose_fit({"leg_joint_L_2": (0.5, 0.0, 0.0)}, [arm, stray], [flip]))
    for extra in ([], ["--alternative", "0"]):
        code = main(["fit-pose", str(shot_path), "--example", "0", "--write", *extra])
        out, err = capsys.readouterr()
        assert code == 2, out
        assert err.count("\n") == 1 and "partly fitted, not explained: " + arm.describe() in err, err
        assert "nothing written" in err and "stray" not in err  # stray ink is not held against the fit
        assert f"  unexplained: {arm.describe()}" in out and f"  stray: {stray.describe()}" in out
        assert "  alternative 0: leg_joint_L_2 flipped in depth, residual 1.30 px, prior cost 0.8000" in out
        assert shot_path.read_bytes() == before
    # stray ink alone does not make a fit partial: it is written; an alternative it does not have is refused
    patch_fit_pose(monkeypatch, fake_pose_fit({"leg_joint_L_2": (0.5, 0.0, 0.0)}, [stray], [flip]))
    code = main(["fit-pose", str(shot_path), "--example", "0", "--write", "--alternative", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "--alternative 1: the fit found 1 depth alternative(s); give one of 0..0" in err, err
    assert shot_path.read_bytes() == before
    assert main(["fit-pose", str(shot_path), "--example", "0", "--write"]) == 0
    assert "wrote the pose of examples[0]" in capsys.readouterr().out
    written = json.loads(shot_path.read_text())["examples"][0]["pose"]
    assert written["joints"] == {"leg_joint_L_2": {"rotvec": [0.5, 0.0, 0.0]}}
