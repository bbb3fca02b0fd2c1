"""A drawing that moves the whole character: the shift search (:func:`~drawover.stylize.pose_search.shift_search`)
and the root start it gives the pose fit.

- the search on an analytic case: ink that is a known shift of the lines is found at that shift (and no shift is
  found where there is none, the negative control);
- the fit on the Knight drawn moved 13 % of its height in the picture (the truth a root offset in the image plane,
  built with :func:`~drawover.demo.ground_truth.make_case`): the fitted root is within 15 % of the true one, and
  without the search (``search=False``, the control) the local fit stops far short on the same drawing.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from drawover.demo.ground_truth import case_drawing, make_case
from drawover.io.drawing import load_drawing
from drawover.io.load import load_character
from drawover.rig.skinning import pose_clip
from drawover.stylize.pose_fit import PoseFitSettings, fit_pose
from drawover.stylize.pose_search import shift_search
from drawover.view.sequence import clip_camera

W, H = 320, 240


def _curve(n: int = 400) -> np.ndarray:
    """A closed wobbly outline round the middle of the image (px)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = 60 + 15 * np.sin(3 * t) + 8 * np.cos(5 * t)
    return np.stack([160 + r * np.cos(t), 120 + 1.3 * r * np.sin(t)], axis=1)


def _ink(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    skel = np.zeros((H, W), bool)
    ij = np.clip(np.floor(points[:, ::-1]).astype(int), 0, [H - 1, W - 1])
    skel[ij[:, 0], ij[:, 1]] = True
    r, c = np.nonzero(skel)
    return distance_transform_edt(~skel), np.stack([c + 0.5, r + 0.5], axis=1)


@pytest.mark.parametrize("true_shift", [(23.0, -17.0), (-41.0, 9.0), (0.0, 0.0)])
def test_the_shift_search_finds_a_known_shift(true_shift):
    lines = _curve()
    edt, ink_xy = _ink(lines + np.array(true_shift))
    shift, score, zero = shift_search(edt, lines, ink_xy, 60.0)
    assert np.linalg.norm(shift - np.array(true_shift)) <= 1.5, shift
    assert score <= 2.0  # the lines lie on the ink there (the finest grid step is 2 px)
    if true_shift == (0.0, 0.0):
        assert zero == pytest.approx(score, abs=0.5)
    else:
        assert zero > 5.0 * score


@pytest.fixture(scope="module")
def knight(assets):
    c = load_character(assets / "Quaternius_Knight/KnightCharacter.glb")
    clip = c.clip("HumanArmature|Walking", 24)
    return c, clip, clip_camera(c, clip, "auto", 640, 480)


def test_a_character_drawn_moved_far_is_fitted_by_its_root(knight, tmp_path):
    c, clip, cam = knight
    te = clip.n_frames // 3
    height = float(np.ptp(pose_clip(c, clip, [te])[0][:, 1]))
    T = cam.T_world_camera
    root = (np.cos(2.5) * T[:3, 0] + np.sin(2.5) * T[:3, 1]) * 0.13 * height  # left and up, in the image plane
    truth = make_case(c, clip, cam, te, 0, 0, {}, root_offset=tuple(root), field=lambda p: np.zeros_like(p))
    drawing = load_drawing(case_drawing(c, truth, seed=7).write(tmp_path, "moved")["png"], (640, 480))

    fit = fit_pose(c, clip, te, cam, drawing)
    assert fit.converged, fit.message
    err = np.linalg.norm(fit.root_offset - root) / np.linalg.norm(root)
    print(f"root error {err:.2f} of the move; {fit.message}")
    assert err <= 0.15

    local = fit_pose(c, clip, te, cam, drawing, settings=PoseFitSettings(search=False))  # the control
    err_local = np.linalg.norm(local.root_offset - root) / np.linalg.norm(root)
    assert err_local > 0.5, "the control reaches the root without the search: the test no longer tests it"
