"""Pipeline timings on the demo creature: ``python benchmarks/bench_pipeline.py``.

* The warp of one example as the pipeline runs it — all layers fitted (with the coarse base warp) from
  ~500 correspondences along the creature's visible lines, and every vertex (13,582, hidden ones too)
  evaluated — median / min / max over 20 runs after a warm-up (the issue asks ≤ 30 ms median).
* One whole ``stylize`` call (stages 1, 3–6) for that example.
* ``drawover demo`` end to end in a fresh process (the issue asks ≤ 60 s).

Not a test: timings belong here.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: make `benchmarks` importable
from benchmarks._util import creature_clip_camera, stats
from drawover.demo.ground_truth import make_case
from drawover.rig.fk import forward_kinematics
from drawover.stylize.example import shown_vertices
from drawover.stylize.example_warp import mesh_points
from drawover.stylize.layered_warp import fit_layers
from drawover.stylize.pipeline import stylize


def main() -> None:
    c, clip, cam = creature_clip_camera(640, 480)
    joints = {"antenna1_L": (0.0, 0.0, 0.5), "thigh_L": (0.6, 0.0, 0.2)}
    case = make_case(c, clip, cam, 30, 8, 10, joints, n_anchors=0)
    ex = case.shot.examples[0]
    pick = np.random.default_rng(0).choice(len(ex.pairs), size=min(500, len(ex.pairs)), replace=False)
    corr = [ex.pairs[i] for i in np.sort(pick)]
    case = dataclasses.replace(
        case, shot=dataclasses.replace(case.shot, examples=(dataclasses.replace(ex, pairs=tuple(corr)),))
    )
    print(f"demo creature: {c.mesh.n_vertices} vertices, {c.mesh.n_bones} bones, {len(corr)} correspondences")

    G = forward_kinematics(c.skeleton, case.edited.frames(30))[0]
    V = shown_vertices(c, G, c.mesh.positions)
    W = c.mesh.dense_weights()
    p, _ = cam.project(V)
    r = cam.project(mesh_points(corr, V))[0]
    x = np.array([q.xy for q in corr])
    cw = mesh_points(corr, W)
    diag = float(np.hypot(640, 480))

    def warp_once() -> None:
        warp = fit_layers(r, x, cw, (640, 480), finest_spacing=4.0, coarsest_spacing=0.1 * diag,
                          base_spacing=0.05 * diag)  # fmt: skip
        warp.disparity(p, W)

    warp_once()
    ms = []
    for _ in range(20):
        t0 = time.perf_counter()
        warp_once()
        ms.append(1e3 * (time.perf_counter() - t0))
    print(f"warp of one example (fit all layers + all vertices): {stats(ms, 2, count=True)}   target <= 30 ms median")

    stylize(case.shot, c, clip, cam)
    ms = []
    for _ in range(5):
        t0 = time.perf_counter()
        stylize(case.shot, c, clip, cam)
        ms.append(1e3 * (time.perf_counter() - t0))
    print(f"stylize() for that example (stages 1, 3-6):      {stats(ms, 2, count=True)}")

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "drawover", "demo", "--out", tmp, "--no-progress"], check=True,
                       capture_output=True)  # fmt: skip
        print(f"drawover demo end to end: {time.perf_counter() - t0:.1f} s   target <= 60 s")


if __name__ == "__main__":
    main()
