"""Line-chain timings: ``python benchmarks/bench_lines.py``.

A bumpy torus of 102,400 triangles (smooth bumps make inner silhouettes and hidden contours) filling most of
the frame; after warm-up, times :func:`~drawover.view.silhouettes.extract_chains` (smooth silhouettes,
creases, boundaries, visibility against the raster buffers, resampling every pixel) at 640x480 and 1024x1024,
with the welded topology computed once beforehand (it depends on the faces only, as when rendering a clip).
Also times the face-pair ``extract_lines`` for comparison. Prints median / min / max milliseconds over
20 runs. Target (issue 4): lines for a 100,000-face mesh in <= 20 ms. Not a test.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from drawover.view.camera import look_at_camera
from drawover.view.lines import extract_lines, line_topology
from drawover.view.raster import rasterize
from drawover.view.silhouettes import extract_chains


def bumpy_torus(nu: int = 320, nv: int = 160, R: float = 1.0, r: float = 0.42) -> tuple[np.ndarray, np.ndarray]:
    """Torus around +Y with smooth bumps: ``2 nu nv`` counter-clockwise triangles."""
    u, w = np.meshgrid(np.linspace(0, 2 * np.pi, nu, endpoint=False), np.linspace(0, 2 * np.pi, nv, endpoint=False),
                       indexing="ij")  # fmt: skip
    rr = r * (1.0 + 0.08 * np.sin(7 * u) * np.cos(3 * w) + 0.04 * np.sin(13 * u + 2 * w))
    v = np.stack([(R + rr * np.cos(w)) * np.cos(u), rr * np.sin(w), (R + rr * np.cos(w)) * np.sin(u)], -1)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return v.reshape(-1, 3), f


def _time(fn, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall and process-CPU milliseconds of ``n`` calls (CPU time sums the threads; on a shared, loaded
    machine it is the steadier of the two)."""
    wall, cpu = [], []
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return np.array(wall), np.array(cpu)


def _report(name: str, times: tuple[np.ndarray, np.ndarray]) -> None:
    ms, cpu = times
    print(f"{name:44s} median {np.median(ms):7.2f} ms   min {ms.min():7.2f}   max {ms.max():7.2f}   "
          f"cpu median {np.median(cpu):7.2f} ms   (n={len(ms)})")  # fmt: skip


def main() -> None:
    v, f = bumpy_torus()
    print(f"mesh: {len(v)} vertices, {len(f)} triangles; numba threads: {numba.get_num_threads()}")
    t0 = time.perf_counter()
    topo = line_topology(v, f)
    print(f"line_topology (once per mesh): {(time.perf_counter() - t0) * 1e3:.1f} ms")
    for W, H in [(640, 480), (1024, 1024)]:
        cam = look_at_camera([0.4, 1.6, 2.6], [0.0, 0.0, 0.0], yfov_deg=50.0, width=W, height=H)
        rb = rasterize(cam, v, f)
        for _ in range(3):
            ch = extract_chains(cam, v, f, rb, topology=topo)
        print(f"  {W}x{H}: covers {rb.coverage.mean() * 100:.0f}%, {ch.n_chains} chains, {ch.n_points} points, "
              f"kinds {np.bincount(ch.kind, minlength=3).tolist()}")  # fmt: skip
        _report(
            f"extract_chains {W}x{H}", _time(lambda cam=cam, rb=rb: extract_chains(cam, v, f, rb, topology=topo), 20)
        )
        for _ in range(2):
            extract_lines(cam, v, f, rb, topo)
        _report(
            f"extract_lines (face-pair) {W}x{H}", _time(lambda cam=cam, rb=rb: extract_lines(cam, v, f, rb, topo), 20)
        )


if __name__ == "__main__":
    main()
