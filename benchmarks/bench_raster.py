"""Rasteriser and renderer timings: ``python benchmarks/bench_raster.py``.

Builds a ~20,000-triangle icosphere filling most of the frame, warms up, then times

* ``rasterize`` (fill + depth + face id + barycentrics) at 1024x1024, 30 frames;
* ``render_frame`` (rasterise, cel shading, line extraction with visibility, stroke drawing) at
  640x480 and 1024x1024.

Prints median / min / max milliseconds. Not a test.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from drawover.view.camera import look_at_camera
from drawover.view.raster import rasterize
from drawover.view.render import RenderStyle, render_frame


def icosphere(subdivisions: int = 5, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: ``20 * 4**subdivisions`` triangles, counter-clockwise seen from outside."""
    t = (1.0 + 5.0**0.5) / 2.0
    v = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float,
    )  # fmt: skip
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], np.int64,
    )  # fmt: skip
    for _ in range(subdivisions):
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        edges, inv = np.unique(e, axis=0, return_inverse=True)
        mid = len(v) + inv.reshape(3, -1).T  # midpoints of (v0 v1), (v1 v2), (v2 v0)
        v = np.concatenate([v, 0.5 * (v[edges[:, 0]] + v[edges[:, 1]])])
        a, b, c = f.T
        ab, bc, ca = mid.T
        f = np.concatenate([np.stack(s, 1) for s in ([a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca])])
    v = radius * v / np.linalg.norm(v, axis=1, keepdims=True)
    return v, f


def _time(fn, n: int) -> np.ndarray:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
    return np.array(out)


def _report(name: str, ms: np.ndarray) -> None:
    print(f"{name:48s} median {np.median(ms):7.2f} ms   min {ms.min():7.2f}   max {ms.max():7.2f}   (n={len(ms)})")


def main() -> None:
    v, f = icosphere(5)
    colors = np.tile([0.85, 0.55, 0.35, 1.0], (len(v), 1))
    print(f"mesh: {len(v)} vertices, {len(f)} triangles; numba threads: {numba.get_num_threads()}")
    for size in [(1024, 1024)]:
        cam = look_at_camera([0.3, 0.4, 3.0], [0.0, 0.0, 0.0], yfov_deg=42.0, width=size[0], height=size[1])
        for _ in range(3):
            rb = rasterize(cam, v, f)
        print(f"  sphere covers {rb.coverage.mean() * 100:.0f}% of {size[0]}x{size[1]}")
        _report(f"rasterize {size[0]}x{size[1]} (depth+id+bary)", _time(lambda cam=cam: rasterize(cam, v, f), 30))
    for size in [(640, 480), (1024, 1024)]:
        cam = look_at_camera([0.3, 0.4, 3.0], [0.0, 0.0, 0.0], yfov_deg=42.0, width=size[0], height=size[1])
        for style in (RenderStyle(), RenderStyle(lines_only=True)):
            for _ in range(2):
                render_frame(cam, v, f, colors, style)
            label = f"render_frame {size[0]}x{size[1]}" + (" lines_only" if style.lines_only else "")
            _report(label, _time(lambda cam=cam, style=style: render_frame(cam, v, f, colors, style), 10))


if __name__ == "__main__":
    main()
