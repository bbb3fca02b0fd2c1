"""Pose-fit timing: ``python benchmarks/bench_pose_fit.py``.

The demo creature at frame 30, 640x480, a known pose offset on six joints (20–30° each) drawn as a synthetic
drawing (:func:`drawover.demo.ground_truth.case_drawing`, written as a PNG and read back). Times
:func:`~drawover.stylize.pose_fit.fit_pose` over every skin joint from the unedited pose (the issue asks for
≤ 2 s), median over 5 runs after a warm-up, and prints the chamfer before and after. Not a test.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from drawover.demo.creature import build_creature
from drawover.demo.dance import dance_animation
from drawover.demo.ground_truth import case_drawing, make_case
from drawover.geometry.mesh import weld_by_position
from drawover.io.drawing import load_drawing
from drawover.rig.skinning import pose_clip
from drawover.stylize.chamfer import chamfer, segment_points, visible_line_segments
from drawover.stylize.motion_edit import MotionEdit, apply_motion_edits
from drawover.stylize.pose_fit import fit_pose
from drawover.view.sequence import clip_camera

W, H, FRAME, RUNS = 640, 480, 30, 5
JOINTS_DEG = {"hips": (-10, -25, 12), "neck": (12, 8, -25), "upper_arm_L": (-30, -8, 0), "forearm_L": (0, 18, -26),
              "thigh_R": (20, 0, 22), "antenna2_R": (-12, 14, 8)}  # fmt: skip


def main() -> None:
    c = build_creature()
    c = dataclasses.replace(c, animations=(dance_animation(c.skeleton),))
    clip = c.clip(0, 24)
    cam = clip_camera(c, clip, "auto", W, H)
    joints = {k: tuple(np.radians(v)) for k, v in JOINTS_DEG.items()}
    case = make_case(c, clip, cam, FRAME, 0, 0, joints, field=lambda p: np.zeros_like(p))
    syn = case_drawing(c, case, seed=5)
    with tempfile.TemporaryDirectory() as tmp:
        drawing = load_drawing(syn.write(Path(tmp), "f")["png"], (W, H))
    weld = weld_by_position(c.mesh.positions)

    def cham(cl) -> float:
        V = pose_clip(c, cl, [FRAME])[0]
        return chamfer(
            segment_points(visible_line_segments(cam, V, c.mesh.faces, weld=weld)), syn.line_points()
        ).symmetric

    fit_pose(c, clip, FRAME, cam, drawing)  # warm-up (numba caches, imports)
    times, fit = [], None
    for _ in range(RUNS):
        t0 = time.perf_counter()
        fit = fit_pose(c, clip, FRAME, cam, drawing)
        times.append(time.perf_counter() - t0)
    t = np.asarray(times)
    print(f"pose fit, creature {W}x{H}, {len(c.skeleton.joint_indices)} joints: median {np.median(t):.2f} s "
          f"(min {t.min():.2f}, max {t.max():.2f}; target <= 2 s)")  # fmt: skip
    print(f"  {fit.message}")
    after = apply_motion_edits(clip, [MotionEdit(FRAME, 0, 0, fit.offset)])
    print(f"  chamfer to the drawing: unedited {cham(clip):.2f} px, fitted {cham(after):.2f} px, "
          f"true pose {cham(case.edited):.2f} px")  # fmt: skip


if __name__ == "__main__":
    main()
