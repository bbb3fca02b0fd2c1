"""Blender's scene camera as a drawover shot camera, and the projection of world points through it.

Blender is +Z up; glTF and drawover are +Y up. The glTF exporter maps a Blender point ``(x, y, z)`` to
``(x, z, -y)``, so the same map takes the camera into the exported character's world.
"""

from __future__ import annotations

import math

import numpy as np

#: Blender world -> glTF world (+Y up), as the glTF exporter converts (a rotation of -90° about X).
GLTF_FROM_BLENDER = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])


class CameraError(Exception):
    """The camera cannot be written as a drawover camera; the message says what to change."""


def focal_px(
    lens_mm: float, sensor_width_mm: float, sensor_height_mm: float, fit: str, width: int, height: int
) -> float:
    """Focal length in pixels of a Blender perspective camera at a ``width`` × ``height`` render.

    ``fit`` is Blender's ``sensor_fit``: ``AUTO`` fits ``sensor_width`` to the larger side, ``HORIZONTAL`` to
    the width, ``VERTICAL`` fits ``sensor_height`` to the height.
    """
    if fit == "VERTICAL":
        return lens_mm / sensor_height_mm * height
    if fit == "HORIZONTAL":
        return lens_mm / sensor_width_mm * width
    return lens_mm / sensor_width_mm * max(width, height)


def ortho_ymag(ortho_scale: float, fit: str, width: int, height: int) -> float:
    """Half the view's height in world units of an orthographic camera (``ortho_scale`` spans the fitted side)."""
    if fit == "VERTICAL":
        return ortho_scale / 2
    if fit == "HORIZONTAL":
        return ortho_scale / 2 * height / width
    return ortho_scale / 2 * height / max(width, height)


def shot_camera(
    M_world_camera: np.ndarray,
    *,
    kind: str,
    lens_mm: float,
    sensor_width_mm: float,
    sensor_height_mm: float,
    sensor_fit: str,
    ortho_scale: float,
    shift: tuple[float, float],
    width: int,
    height: int,
    pixel_aspect: float,
) -> dict:
    """The shot file's ``camera`` object for a Blender camera.

    Parameters
    ----------
    M_world_camera : (4, 4) float
        The camera object's world matrix (Blender world, +Z up; the camera looks along its -Z, +Y up).
    kind : {"PERSP", "ORTHO"}
    width, height : int
        Render size in pixels (resolution × percentage).

    Returns
    -------
    dict
        ``eye``, ``target``, ``up`` in glTF world space, ``yfov_deg`` or ``ymag``, ``width``, ``height``.

    Raises
    ------
    CameraError
        For a panoramic camera, lens shift or non-square pixels (drawover's camera has its optical centre at
        the image centre and square pixels).
    """
    if kind not in ("PERSP", "ORTHO"):
        raise CameraError(f"the scene camera is {kind}; drawover needs a perspective or orthographic camera")
    if abs(shift[0]) > 1e-9 or abs(shift[1]) > 1e-9:
        raise CameraError("the scene camera has a lens shift; set Shift X and Y to 0 (drawover centres the view)")
    if abs(pixel_aspect - 1.0) > 1e-9:
        raise CameraError("the render's pixel aspect is not 1:1; set Aspect X and Y equal (Output Properties › Format)")
    M = GLTF_FROM_BLENDER @ np.asarray(M_world_camera, dtype=np.float64)
    axes = M[:3, :3] / np.linalg.norm(M[:3, :3], axis=0)  # a scaled camera object still looks the same way
    eye = M[:3, 3]
    out = {
        "eye": [float(x) for x in eye],
        "target": [float(x) for x in eye - axes[:, 2]],
        "up": [float(x) for x in axes[:, 1]],
    }
    if kind == "PERSP":
        f = focal_px(lens_mm, sensor_width_mm, sensor_height_mm, sensor_fit, width, height)
        out["yfov_deg"] = math.degrees(2 * math.atan(height / 2 / f))
    else:
        out["ymag"] = ortho_ymag(ortho_scale, sensor_fit, width, height)
    out["width"], out["height"] = int(width), int(height)
    return out


def project(camera: dict, points_gltf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel positions (x right, y down, origin top-left) and depths of world points, as drawover projects them.

    Parameters
    ----------
    camera : dict
        A shot camera from :func:`shot_camera`.
    points_gltf : (N, 3) float, glTF world space

    Returns
    -------
    xy : (N, 2) float64, pixels
    depth : (N,) float64, world units in front of the camera (negative: behind it)
    scale_px : (N,) float64
        Pixels per world unit at each point (for stroke widths).
    """
    eye = np.array(camera["eye"])
    forward = np.array(camera["target"]) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.array(camera["up"]))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = np.asarray(points_gltf, dtype=np.float64) - eye
    x, y, depth = rel @ right, rel @ up, rel @ forward
    w, h = camera["width"], camera["height"]
    if "ymag" in camera:
        scale = np.full(len(rel), h / 2 / camera["ymag"])
    else:
        f = h / 2 / math.tan(math.radians(camera["yfov_deg"]) / 2)
        scale = f / np.where(depth > 1e-9, depth, np.nan)
    xy = np.stack([w / 2 + x * scale, h / 2 - y * scale], axis=1)
    return xy, depth, scale
