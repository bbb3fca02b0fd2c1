"""Example drawings for the demo and the tests: a character's visible lines redrawn as wobbly ink."""

from __future__ import annotations

import numpy as np

from drawover.view.camera import Camera
from drawover.view.lines import draw_lines
from drawover.view.render import RenderStyle, render_buffers


def wobble(points: np.ndarray, amplitude_px: float, wavelength_px: float, seed: int) -> np.ndarray:
    """Displace image points by a smooth random field (a few random sine waves). ``(N, 2) -> (N, 2)``.

    Points close together move together, so a line stays one continuous stroke that wanders a little,
    like a hand-drawn one.
    """
    rng = np.random.default_rng(seed)
    p = np.asarray(points, dtype=np.float64)
    out = p.copy()
    n_waves = 4
    for axis in range(2):
        k = rng.normal(size=(n_waves, 2))
        k *= 2 * np.pi / wavelength_px * rng.uniform(0.6, 1.4, (n_waves, 1)) / np.linalg.norm(k, axis=1, keepdims=True)
        phase = rng.uniform(0, 2 * np.pi, n_waves)
        out[:, axis] += amplitude_px / np.sqrt(n_waves) * np.sin(p @ k.T + phase).sum(axis=1)
    return out


def ink_drawing(
    camera: Camera,
    vertices_world: np.ndarray,
    faces: np.ndarray,
    colors: np.ndarray,
    *,
    weld: np.ndarray | None = None,
    seed: int = 0,
    wobble_px: float = 1.2,
    width_px: float = 2.6,
    ink=(0.08, 0.08, 0.16),
) -> np.ndarray:
    """The visible lines of a posed mesh drawn as slightly wobbly ink on white. ``-> (H, W, 3) uint8``."""
    fr = render_buffers(camera, vertices_world, faces, colors, RenderStyle(lines_only=True), weld=weld)
    seg = fr.lines.segments
    moved = wobble(seg.reshape(-1, 2), wobble_px, 60.0, seed).reshape(seg.shape)
    cov = draw_lines(moved, (camera.height, camera.width), width_px)
    ink = np.asarray(ink, dtype=np.float64)
    rgb = 1.0 - cov[..., None] * (1.0 - ink)
    return np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8)
