"""``drawover stylize`` on a fully automatic shot (``pose: "auto"``, ``anchors: "auto"``) that cannot be fitted.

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
