"""Stage 4, interpretation (paper §3.5): pixel disparities become 3D offsets parallel to the image plane."""

from __future__ import annotations

import numpy as np

from drawover.view.camera import Camera


def disparity_to_world(camera: Camera, vertices_world: np.ndarray, disparity_px: np.ndarray) -> np.ndarray:
    """3D offsets, parallel to the image plane, whose projection is exactly the given disparity.

    For a perspective camera a vertex at depth ``z`` moves by ``(dx z / fx) right + (dy z / fy) down``;
    at that same depth its image then moves by exactly ``(dx, dy)`` pixels. For an orthographic camera
    the offset is the disparity times the pixel size.

    Parameters
    ----------
    camera : Camera
    vertices_world : (V, 3) float
        Vertex positions at the example frame.
    disparity_px : (V, 2) float
        Wanted image displacement (x right, y down), pixels.

    Returns
    -------
    (V, 3) float64
        World-space offsets.
    """
    d = np.asarray(disparity_px, dtype=np.float64)
    _, depth = camera.project(vertices_world)
    size = camera.pixel_size_at(depth)  # (V, 2) world units per pixel
    right = camera.T_world_camera[:3, 0]
    down = -camera.T_world_camera[:3, 1]
    return (d[:, 0] * size[:, 0])[:, None] * right + (d[:, 1] * size[:, 1])[:, None] * down
