"""Pose-fit timing: ``python benchmarks/bench_pose_fit.py``.

The demo creature at frame 30, 640x480, a known pose offset on six joints (20–30° each) drawn as a synthetic
drawing (:func:`drawover.demo.ground_truth.case_drawing`, written as a PNG and read back). Times
:func:`~drawover.stylize.pose_fit.fit_pose` over every skin joint from the unedited pose (issue 12 asks for
≤ 3 s with its 3D stages), median over 5 runs after a warm-up, and prints the chamfer before and after.

Then a robustness sweep the tests do not cover: for each of the demo creature, CesiumMan, the Fox and the two
Quaternius characters, five random cases (seeded) of six joints turned 20–35° about random axes, drawn the same way
at 320x240 and again at 640x480 (the size of the issue's timing case: the drawing's wobble is then a smaller share
of a limb, and the coarse levels see more of it). A joint is a candidate when its subtree carries 3–60 % of the skin
weight (visible, not the whole body). Reported per case: the chamfer of the unedited pose, of the fitted pose and of
the true pose, the reduction from the unedited pose (issue 7 asks ≥ 70 %), and the share of the reachable reduction
``(before - fitted) / (before - true)``. A case where even the true pose is not 70 % below the unedited one cannot
pass (the drawing's own wobble is most of what is left), so it is listed but not counted. A counted case short of
70 % is fitted again with corrective anchors, as an animator would add them
(:func:`~drawover.demo.ground_truth.corrective_anchors`: a vertex on the visible lines, at its true ink, where the
fitted pose is furthest off, then the next on another part), one more at a time up to four, and the number that
reaches 70 % is printed. Each drawing is also mirrored left to right and fitted: the fit must refuse it (issue 7's
fail-safe).
Not a test.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from drawover.demo.creature import build_creature
from drawover.demo.dance import dance_animation
from drawover.demo.ground_truth import case_drawing, corrective_anchors, make_case
from drawover.geometry.mesh import weld_by_position
from drawover.io.drawing import load_drawing
from drawover.io.images import write_png
from drawover.io.load import load_character
from drawover.rig.skinning import pose_clip
from drawover.stylize.chamfer import chamfer, segment_points, visible_line_segments
from drawover.stylize.motion_edit import MotionEdit, apply_motion_edits
from drawover.stylize.pose_fit import fit_pose
from drawover.view.sequence import clip_camera

W, H, FRAME, RUNS = 640, 480, 30, 5
ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "assets"
SWEEP = {"creature": None, "CesiumMan": "CesiumMan/CesiumMan.glb", "Fox": "Fox/Fox.glb",
         "Knight": "Quaternius_Knight/KnightCharacter.glb",
         "PlatformerCharacter": "Quaternius_PlatformerCharacter/Character.glb"}  # fmt: skip
SWEEP_SIZES, SWEEP_SEEDS = ((320, 240), (640, 480)), 5
MAX_CORRECTIVE = 4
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
          f"(min {t.min():.2f}, max {t.max():.2f}; target <= 3 s)")  # fmt: skip
    print(f"  {fit.message}")
    after = apply_motion_edits(clip, [MotionEdit(FRAME, 0, 0, fit.offset)])
    print(f"  chamfer to the drawing: unedited {cham(clip):.2f} px, fitted {cham(after):.2f} px, "
          f"true pose {cham(case.edited):.2f} px")  # fmt: skip


def _creature():
    c = build_creature()
    return dataclasses.replace(c, animations=(dance_animation(c.skeleton),))


def _candidates(c) -> list[int]:
    """Skin joints whose subtree carries 3–60 % of the skin weight."""
    sk, mesh = c.skeleton, c.mesh
    below = np.eye(sk.n_nodes, dtype=bool)  # below[j, n]: n is j or under it (parents come first)
    for n in range(sk.n_nodes):
        if sk.parents[n] >= 0:
            below[:, n] |= below[:, sk.parents[n]]
    share = (mesh.dense_weights() @ below[:, mesh.bone_node].T.astype(float)).mean(axis=0)
    return [int(j) for j in sk.joint_indices if 0.03 <= share[j] <= 0.6]


def sweep(w: int, h: int) -> None:
    counted, reached, shown, rescued, flipped, other_refusal, ratio_drawn, ratio_flipped = [], [], 0, [], [], 0, [], []
    print(f"\nrobustness sweep, {w}x{h}, {SWEEP_SEEDS} random cases per character (6 joints, 20-35 deg):")
    print("  character            seed  unedited  fitted   true  reduction  of reachable  time")
    with tempfile.TemporaryDirectory() as tmp:
        for name, rel in SWEEP.items():
            if rel is not None and not (ASSETS / rel).is_file():
                print(f"  {name}: skipped, {ASSETS / rel} is absent")
                continue
            c = _creature() if rel is None else load_character(ASSETS / rel)
            clip = c.clip(0, 24)
            te = FRAME if rel is None else clip.n_frames // 2
            cam = clip_camera(c, clip, "auto", w, h)
            weld = weld_by_position(c.mesh.positions)
            cand = _candidates(c)
            for seed in range(SWEEP_SEEDS):
                rng = np.random.default_rng(100 + seed)
                joints = {}
                for j in rng.choice(cand, size=min(6, len(cand)), replace=False):
                    axis = rng.normal(size=3)
                    joints[c.skeleton.names[j]] = tuple(axis / np.linalg.norm(axis) * np.radians(rng.uniform(20, 35)))
                case = make_case(c, clip, cam, te, 0, 0, joints, field=lambda p: np.zeros_like(p))
                syn = case_drawing(c, case, seed=5 + seed)
                drawing = load_drawing(syn.write(Path(tmp), f"{name}{seed}")["png"], (w, h))

                def cham(cl, c=c, te=te, cam=cam, weld=weld, syn=syn) -> float:
                    V = pose_clip(c, cl, [te])[0]
                    seg = visible_line_segments(cam, V, c.mesh.faces, weld=weld)
                    return chamfer(segment_points(seg), syn.line_points()).symmetric

                t0 = time.perf_counter()
                fit = fit_pose(c, clip, te, cam, drawing)
                dt = time.perf_counter() - t0
                off = fit.offset if fit.converged else fit.attempted
                before, true = cham(clip), cham(case.edited)
                after = cham(apply_motion_edits(clip, [MotionEdit(te, 0, 0, off)]))
                red, reach = 1 - after / before, (before - after) / max(before - true, 1e-9)
                ok = true <= 0.3 * before  # the true pose itself reaches 70 %
                if ok:
                    counted.append(red)
                shown += 1
                reached.append(reach)
                note = "" if ok else "  (not counted: the true pose is not 70 % below the unedited one)"
                refused = "" if fit.converged else "  refused: " + fit.message[:60]
                mirrored = Path(tmp) / f"{name}{seed}_mirrored.png"
                write_png(mirrored, syn.rgb[:, ::-1].copy())
                fit_m = fit_pose(c, clip, te, cam, load_drawing(mirrored, (w, h)))
                flipped.append("mirrored" in fit_m.message)  # refused by the mirror check itself
                other_refusal += int(not fit_m.converged and not flipped[-1])
                ratio_drawn.append(fit.mirror_residual_px / fit.residual_px_after)
                ratio_flipped.append(fit_m.mirror_residual_px / fit_m.residual_px_after)
                if fit_m.converged:
                    note += "  MIRRORED DRAWING ACCEPTED"
                if ok and red < 0.7:  # what an animator would do: anchor the part the fit left furthest off
                    V_fit = pose_clip(c, apply_motion_edits(clip, [MotionEdit(te, 0, 0, off)]), [te])[0]
                    worst_first = corrective_anchors(c, case, syn, V_fit, MAX_CORRECTIVE)  # the first k are k's set
                    for n_anchor in range(1, len(worst_first) + 1):
                        fit_a = fit_pose(c, clip, te, cam, drawing, anchors=worst_first[:n_anchor])
                        off_a = fit_a.offset if fit_a.converged else fit_a.attempted
                        red_a = 1 - cham(apply_motion_edits(clip, [MotionEdit(te, 0, 0, off_a)])) / before
                        if red_a >= 0.7:
                            break
                    rescued.append(n_anchor if red_a >= 0.7 else None)
                    note += f"  with {n_anchor} corrective anchor(s): {100 * red_a:.0f} %"
                print(f"  {name:20s} {seed:4d}  {before:6.2f}  {after:6.2f}  {true:5.2f}  {100 * red:7.0f} %"
                      f"  {100 * reach:10.0f} %  {dt:4.2f} s{note}{refused}")  # fmt: skip
    r = np.asarray(counted)
    if len(r):
        print(f"  {np.sum(r >= 0.7)} of {len(r)} counted cases reach a 70 % reduction "
              f"(median {100 * np.median(r):.0f} %, worst {100 * r.min():.0f} %); {shown - len(r)} not counted; "
              f"share of the reachable reduction over all {shown}: median {100 * np.median(reached):.0f} %, "
              f"{np.sum(np.asarray(reached) >= 0.9)} at 90 % or more")
    rd, rf = np.asarray(ratio_drawn), np.asarray(ratio_flipped)
    print(f"  the same drawings mirrored left to right: {sum(flipped)} of {len(flipped)} refused as mirrored, "
          f"{other_refusal} refused otherwise (a residual too high to be a fit: the mirror check does not run), "
          f"{len(flipped) - sum(flipped) - other_refusal} accepted; residual of the fit to the mirror image / "
          f"residual of the fit: at least {np.nanmin(rd):.2f} on the drawings as drawn, at most {np.nanmax(rf):.2f} on "
          f"the mirrored ones that reached the check (refused below 0.9)")  # fmt: skip
    if rescued:
        got = [k for k in rescued if k is not None]
        print(f"  of the {len(rescued)} counted case(s) short of 70 %, {len(got)} reach it with corrective anchors "
              f"(anchors needed: {', '.join(str(k) for k in got) or 'none'}; at most {MAX_CORRECTIVE} tried)")


if __name__ == "__main__":
    main()
    for size in SWEEP_SIZES:
        sweep(*size)
