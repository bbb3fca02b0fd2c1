"""Correspondence timings: ``python benchmarks/bench_correspond.py``.

The demo creature at frame 30 rendered at 640x480, and a drawing of its own visible lines moved by a smooth
warp (a 10 px bulge and a gentle wave) drawn as 3 px ink. Ten anchors spread over the lines (farthest-point
order), each at the warp of its mesh point. Times :func:`~drawover.stylize.correspond.correspond` — snapping
(visibility, chains, ink), ordering, the drawing-side minimal-cost paths and the pairing, i.e. "dense pairs for
10 anchors", which the issue asks to keep ≤ 100 ms — median over 10 runs after a warm-up; and, for reference,
what comes before it once per example: the line chains (here the face-pair stand-in) and reading the drawing's
ink. Prints median / min / max milliseconds and the pairs' accuracy. Not a test.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from skimage.morphology import skeletonize

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: make `benchmarks` importable
from benchmarks._util import creature_clip_camera, stats
from drawover.geometry.mesh import weld_by_position
from drawover.io.drawing import Drawing, ink_from_rgba
from drawover.rig.skinning import pose_clip
from drawover.shot import Anchor
from drawover.stylize.correspond import chains_from_lines, correspond
from drawover.view.lines import draw_lines, line_topology
from drawover.view.render import RenderStyle, render_buffers

W, H, FRAME, N_ANCHORS, RUNS = 640, 480, 30, 10, 10


def warp(p: np.ndarray) -> np.ndarray:
    c = np.array([320.0, 200.0])
    d = p - c
    g = np.exp(-np.sum(d * d, axis=1) / (2 * 120.0**2))
    return p + 10.0 * g[:, None] * d / 120.0 + np.stack([6 * np.sin(p[:, 1] / 90), 4 * np.cos(p[:, 0] / 110)], 1)


def main() -> None:
    c, clip, cam = creature_clip_camera(W, H)
    V = pose_clip(c, clip, [FRAME])[0]
    weld = weld_by_position(c.mesh.positions)
    topo = line_topology(c.mesh.positions, c.mesh.faces, weld)
    fr = render_buffers(cam, V, c.mesh.faces, c.mesh.colors, RenderStyle(), weld=weld, topology=topo)
    seg = fr.lines.segments
    n = np.maximum(1, np.ceil(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1) / 2.0).astype(int))
    sid = np.repeat(np.arange(len(seg)), n)
    u0 = (np.arange(n.sum()) - (np.cumsum(n) - n)[sid]) / n[sid]
    a = seg[sid, 0] + u0[:, None] * (seg[sid, 1] - seg[sid, 0])
    b = seg[sid, 0] + (u0 + 1.0 / n[sid])[:, None] * (seg[sid, 1] - seg[sid, 0])
    cov = draw_lines(np.stack([warp(a), warp(b)], axis=1), (H, W), 3.0)
    rgb = np.repeat(np.round((1.0 - 0.9 * cov[..., None]) * 255).astype(np.uint8), 3, axis=2)

    t_chain, t_ink, t_corr = [], [], []
    for run in range(RUNS + 1):
        t0 = time.perf_counter()
        chains = chains_from_lines(fr.lines, cam, V)
        t1 = time.perf_counter()
        ink, th = ink_from_rgba(rgb)
        mask = ink >= 0.5
        drawing = Drawing(Path("bench.png"), np.dstack([rgb, np.full((H, W), 255, np.uint8)]), ink, mask,
                          skeletonize(mask), th, (W, H))  # fmt: skip
        t2 = time.perf_counter()
        if run == 0:
            cand = np.flatnonzero(chains.bary[:, 0] > 1 - 1e-9)
            chosen = [cand[0]]
            d = np.linalg.norm(chains.xy[cand] - chains.xy[cand[0]], axis=1)
            while len(chosen) < N_ANCHORS:
                k = int(np.argmax(d))
                chosen.append(cand[k])
                d = np.minimum(d, np.linalg.norm(chains.xy[cand] - chains.xy[cand[k]], axis=1))
            anchors = [Anchor(int(chains.vertex[p, 0]), None, 0.0, tuple(map(float, warp(chains.xy[p : p + 1])[0])))
                       for p in chosen]  # fmt: skip
        t3 = time.perf_counter()
        corr = correspond(anchors, chains, drawing, cam, V, fr.buffers, topology=topo, weld=weld)
        t4 = time.perf_counter()
        if run:  # the first run compiles and warms caches
            t_chain.append(1e3 * (t1 - t0))
            t_ink.append(1e3 * (t2 - t1))
            t_corr.append(1e3 * (t4 - t3))
    err = np.linalg.norm(corr.xy - warp(corr.mesh_xy), axis=1)[corr.curve >= 0]
    print(f"creature frame {FRAME}, {W}x{H}, {len(fr.lines)} line segments, {chains.n_chains} chains, "
          f"{N_ANCHORS} anchors -> {sum(c.used for c in corr.curves)} curves, {corr.n_pairs} pairs")  # fmt: skip
    print(f"dense pairs (correspond)   {stats(t_corr)}   (target <= 100 ms)")
    print(f"chains (face-pair stand-in){stats(t_chain)}")
    print(f"ink + skeleton             {stats(t_ink)}")
    print(f"pair error vs the known warp: mean {err.mean():.2f} px, median {np.median(err):.2f}, max {err.max():.2f}")


if __name__ == "__main__":
    main()
