"""Automatic correspondence timings: ``python benchmarks/bench_auto_correspond.py``.

The demo creature at frame 30 rendered at 640x480 with the true pose of a ground-truth case
(:func:`drawover.demo.ground_truth.make_case`: a pose offset on three joints plus a 12 px bulge and a 6 px
shear), drawn as the end-to-end tests draw it (:func:`~drawover.demo.ground_truth.case_drawing`) and read back
from a PNG. Times :func:`~drawover.stylize.correspond.correspond_auto` (``anchors: "auto"``: the ink's centre
line, the global alignment, four coarse-to-fine snapping passes and the pairs), which issue 7 asks to keep
≤ 1 s, median of 5 runs after a warm-up; for reference, the line chains and reading the drawing, which come
before it once per example. Prints median / min / max milliseconds and the pairs' mean distance from the
drawing's true centrelines. Not a test.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: make `benchmarks` importable
from benchmarks._util import creature_clip_camera, stats
from drawover.demo.ground_truth import case_drawing, case_frames, make_case
from drawover.geometry.mesh import weld_by_position
from drawover.io.drawing import load_drawing
from drawover.stylize.chamfer import chamfer
from drawover.stylize.correspond import correspond_auto
from drawover.view.lines import line_topology
from drawover.view.render import RenderStyle, render_buffers
from drawover.view.silhouettes import extract_chains

W, H, FRAME, RUNS = 640, 480, 30, 5
TARGET_S = 1.0


def main() -> None:
    """Build the case, time the stages, print the table."""
    c, clip, cam = creature_clip_camera(W, H)
    joints = {"antenna1_L": (0.0, 0.0, 0.5), "antenna2_R": (0.0, 0.0, -0.4), "thigh_L": (0.6, 0.0, 0.2)}
    case = make_case(c, clip, cam, FRAME, 8, 10, joints)
    d = case_drawing(c, case, seed=7)
    V_te, _ = case_frames(c, case)
    mesh = c.mesh
    weld = weld_by_position(mesh.positions)
    topo = line_topology(mesh.positions, mesh.faces, weld)
    fr = render_buffers(cam, V_te, mesh.faces, mesh.colors, RenderStyle(), weld=weld, topology=topo)
    with tempfile.TemporaryDirectory() as tmp:
        png = d.write(Path(tmp), "bench")["png"]
        t_chain, t_read, t_auto = [], [], []
        for run in range(RUNS + 1):
            t0 = time.perf_counter()
            chains = extract_chains(cam, V_te, mesh.faces, fr.buffers, topology=topo)
            t1 = time.perf_counter()
            drawing = load_drawing(png, (W, H))
            t2 = time.perf_counter()
            corr = correspond_auto(chains, drawing)
            t3 = time.perf_counter()
            if run:  # the first run compiles and warms caches
                t_chain.append(1e3 * (t1 - t0))
                t_read.append(1e3 * (t2 - t1))
                t_auto.append(1e3 * (t3 - t2))
    off = chamfer(corr.xy, d.line_points()).a_to_b
    med = float(np.median(t_auto)) / 1e3
    print(f"auto correspondence, demo creature {W}x{H}, {len(chains.xy)} line points, {corr.n_pairs} pairs "
          f"(mean {off:.2f} px from the drawn lines), {len(corr.warnings)} warning(s)")  # fmt: skip
    print(f"  line chains          {stats(t_chain)}")
    print(f"  read drawing         {stats(t_read)}")
    print(f"  correspond_auto      {stats(t_auto)}   target <= {1e3 * TARGET_S:.0f} ms: "
          f"{'ok' if med <= TARGET_S else 'OVER'}")  # fmt: skip


if __name__ == "__main__":
    main()
