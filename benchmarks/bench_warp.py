"""Multi-layer warp timings: ``python benchmarks/bench_warp.py``.

A synthetic example shaped like a character's: 16 bones laid out as a stick figure over a 640x480 image,
500 correspondences along one side of the bones' outlines (each on 1–3 bones, weights like a character's skin), 120
zero-disparity support points on the other side, and 6,000 vertices scattered around the bones (1–3 bones each). Times

* ``fit_layers`` (all 16 layers fitted) and
* ``LayeredWarp.disparity`` on all 6,000 vertices,

and their sum ("the warp of one example", which the issue asks to keep ≤ 30 ms median), over 20 runs after
a warm-up. Prints median / min / max milliseconds. Not a test.
"""

from __future__ import annotations

import time

import numpy as np

from drawover.stylize.layered_warp import fit_layers

WIDTH, HEIGHT, N_BONES = 640, 480, 16

# A stick figure: (start, end) of each bone in pixels, parent order.
_BONES = np.array(
    [[320, 260, 320, 200], [320, 200, 320, 140], [320, 140, 320, 110], [320, 110, 320, 70],  # spine, neck, head
     [320, 140, 260, 150], [260, 150, 200, 200], [200, 200, 160, 250],  # left arm
     [320, 140, 380, 150], [380, 150, 440, 200], [440, 200, 480, 250],  # right arm
     [320, 260, 290, 270], [290, 270, 280, 350], [280, 350, 275, 430],  # left leg
     [320, 260, 350, 270], [350, 270, 360, 350], [360, 350, 365, 430]],  # right leg
    float,
)  # fmt: skip
_PARENT = np.array([-1, 0, 1, 2, 1, 4, 5, 1, 7, 8, 0, 10, 11, 0, 13, 14])


def _samples(rng: np.random.Generator, n: int, spread: float, side: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points beside the bones (``side`` +1 / -1: one side only, 0: both), with dense (n, 16) weights
    on 1–3 bones (own, parent near the start, a sibling at some joints, a child near the end)."""
    bone = rng.integers(0, N_BONES, n)
    t = rng.uniform(0, 1, n)
    a, b = _BONES[bone, :2], _BONES[bone, 2:]
    d = b - a
    normal = np.stack([-d[:, 1], d[:, 0]], 1) / np.linalg.norm(d, axis=1, keepdims=True)
    sign = rng.choice([-1.0, 1.0], n) if side == 0.0 else np.full(n, side)
    side = sign * rng.uniform(0.6, 1.0, n) * spread
    p = a + t[:, None] * d + side[:, None] * normal
    w = np.zeros((n, N_BONES))
    rows = np.arange(n)
    w[rows, bone] = 1.0
    parent = _PARENT[bone]
    near_start = (t < 0.3) & (parent >= 0)
    w[rows[near_start], parent[near_start]] = (0.3 - t[near_start]) / 0.3 * rng.uniform(0.3, 0.6, near_start.sum())
    sibling = np.array([next((k for k in np.flatnonzero(_PARENT == _PARENT[i]) if k != i), -1) for i in range(N_BONES)])
    third = near_start & (sibling[bone] >= 0) & (rng.uniform(0, 1, n) < 0.4)
    w[rows[third], sibling[bone][third]] = 0.2
    child = np.array([np.flatnonzero(_PARENT == i)[0] if np.any(_PARENT == i) else -1 for i in range(N_BONES)])
    near_end = (t > 0.7) & (child[bone] >= 0) & (rng.uniform(0, 1, n) < 0.5)
    w[rows[near_end], child[bone][near_end]] = (t[near_end] - 0.7) / 0.3 * 0.5
    return np.clip(p, 1, [WIDTH - 1, HEIGHT - 1]), w / w.sum(1, keepdims=True)


def make_example(seed: int = 0) -> dict:
    """The arrays of one synthetic example (see the module docstring)."""
    rng = np.random.default_rng(seed)
    r, w = _samples(rng, 500, 14.0, side=1.0)
    # A smooth per-bone drawing change: each bone turns a little about its start and stretches.
    bone = np.argmax(w, axis=1)
    ang = rng.uniform(-0.15, 0.15, N_BONES)[bone]
    c = _BONES[bone, :2]
    d = r - c
    rot = np.stack([np.cos(ang) * d[:, 0] - np.sin(ang) * d[:, 1], np.sin(ang) * d[:, 0] + np.cos(ang) * d[:, 1]], 1)
    x = np.clip(c + rot * rng.uniform(0.95, 1.1, N_BONES)[bone][:, None] + rng.normal(0, 0.7, r.shape), 0, 639)
    support, sw = _samples(rng, 120, 14.0, side=-1.0)
    verts, vw = _samples(rng, 6000, 16.0)
    return {"r": r, "x": x, "weights": w, "support": support, "support_weights": sw, "verts": verts, "vw": vw}


def main(runs: int = 20) -> None:
    ex = make_example()
    n_on = (ex["weights"] > 0.01).sum(1)
    print(f"{len(ex['r'])} correspondences on {np.bincount(n_on)[1:]} (1, 2, 3 bones), "
          f"{len(ex['support'])} support points, {len(ex['verts'])} vertices, {N_BONES} bones")  # fmt: skip

    def one() -> tuple[float, float]:
        t0 = time.perf_counter()
        warp = fit_layers(ex["r"], ex["x"], ex["weights"], (WIDTH, HEIGHT), ex["support"], ex["support_weights"])
        t1 = time.perf_counter()
        warp.disparity(ex["verts"], ex["vw"])
        t2 = time.perf_counter()
        return (t1 - t0) * 1e3, (t2 - t1) * 1e3

    one()  # warm-up
    times = np.array([one() for _ in range(runs)])
    total = times.sum(1)
    for name, col in (("fit_layers (16 layers)", times[:, 0]), ("disparity (6000 vertices)", times[:, 1]),
                      ("whole warp of one example", total)):  # fmt: skip
        print(f"{name:28s} median {np.median(col):7.2f} ms   min {col.min():7.2f}   max {col.max():7.2f}")
    warp = fit_layers(ex["r"], ex["x"], ex["weights"], (WIDTH, HEIGHT), ex["support"], ex["support_weights"])
    res = np.linalg.norm(warp.apply(ex["r"], ex["weights"]) - ex["x"], axis=1)
    levels = [len(layer.levels) if layer is not None else 0 for layer in warp.layers]
    print(f"residual at correspondences: mean {res.mean():.3f} px, max {res.max():.3f} px; levels per layer {levels}")


if __name__ == "__main__":
    main()
