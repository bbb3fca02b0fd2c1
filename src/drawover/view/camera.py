"""Pinhole and orthographic cameras: projection of world points to pixels and depth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drawover.geometry.transforms import invert_affine, look_at, transform_points


@dataclass(frozen=True, eq=False)
class Camera:
    """A camera looking down its local -Z with +Y up.

    Attributes
    ----------
    T_world_camera : (4, 4) float64
        Camera-to-world transform (rigid).
    width, height : int
        Image size in pixels.
    fx, fy : float
        Focal lengths in pixels (perspective) or pixels per world unit (orthographic).
    cx, cy : float
        Principal point in pixels (image convention: origin at the top-left corner of the top-left
        pixel, y down).
    orthographic : bool
    znear, zfar : float
        Clip distances along the viewing axis (world units).
    """

    T_world_camera: np.ndarray
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    orthographic: bool = False
    znear: float = 0.01
    zfar: float = 1e5

    @property
    def T_camera_world(self) -> np.ndarray:
        """World-to-camera transform. ``(4, 4)``."""
        return invert_affine(self.T_world_camera)

    @property
    def eye(self) -> np.ndarray:
        """Camera centre in world space. ``(3,)``."""
        return self.T_world_camera[:3, 3].copy()

    @property
    def forward(self) -> np.ndarray:
        """Unit viewing direction in world space. ``(3,)``."""
        return -self.T_world_camera[:3, 2]

    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """Points in camera space. ``(..., N, 3) -> (..., N, 3)``."""
        return transform_points(self.T_camera_world, points_world)

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixels.

        Parameters
        ----------
        points_world : (..., N, 3) float

        Returns
        -------
        xy : (..., N, 2) float64
            Pixel coordinates (x right, y down).
        depth : (..., N) float64
            Distance in front of the camera along the viewing axis (``-Z`` in camera space); points
            behind a perspective camera have depth <= 0 and meaningless ``xy``.
        """
        pc = self.to_camera(points_world)
        depth = -pc[..., 2]
        if self.orthographic:
            X, Y = pc[..., 0], pc[..., 1]
        else:
            inv = 1.0 / np.where(np.abs(depth) > 1e-12, depth, 1e-12)
            X, Y = pc[..., 0] * inv, pc[..., 1] * inv
        xy = np.stack([self.cx + self.fx * X, self.cy - self.fy * Y], axis=-1)
        return xy, depth

    def unproject(self, xy: np.ndarray, depth: float) -> np.ndarray:
        """The world point seen at pixel ``xy (2,)`` at ``depth`` in front of the camera (``project``'s inverse)."""
        X = (xy[0] - self.cx) / self.fx
        Y = -(xy[1] - self.cy) / self.fy
        if not self.orthographic:
            X, Y = X * depth, Y * depth
        return self.T_world_camera[:3, :3] @ np.array([X, Y, -depth]) + self.T_world_camera[:3, 3]

    def pixel_size_at(self, depth: np.ndarray) -> np.ndarray:
        """World size of one pixel (x, y) at the given depth. ``(...) -> (..., 2)``."""
        d = np.asarray(depth, dtype=np.float64)
        if self.orthographic:
            d = np.ones_like(d)
        return np.stack([d / self.fx, d / self.fy], axis=-1)

    def with_size(self, width: int, height: int) -> Camera:
        """The same view at another image size (scales intrinsics with the width)."""
        s = width / self.width
        return Camera(
            self.T_world_camera, width, height, self.fx * s, self.fy * s,
            self.cx * s, self.cy * height / self.height, self.orthographic, self.znear, self.zfar,
        )  # fmt: skip


def perspective(
    T_world_camera: np.ndarray,
    width: int,
    height: int,
    yfov_deg: float,
    znear: float = 0.01,
    zfar: float = 1e5,
) -> Camera:
    """Perspective camera with square pixels and a centred principal point (DESIGN §2)."""
    if not (0.0 < yfov_deg < 180.0):
        raise ValueError(f"camera yfov_deg {yfov_deg} is not between 0 and 180 degrees")
    _check_size(width, height)
    f = (height / 2.0) / np.tan(np.radians(yfov_deg) / 2.0)
    return Camera(np.asarray(T_world_camera, np.float64), int(width), int(height), f, f,
                  width / 2.0, height / 2.0, False, znear, zfar)  # fmt: skip


def orthographic(
    T_world_camera: np.ndarray,
    width: int,
    height: int,
    ymag: float,
    znear: float = 0.01,
    zfar: float = 1e5,
) -> Camera:
    """Orthographic camera whose view spans ``2 * ymag`` world units vertically."""
    if not ymag > 0:
        raise ValueError(f"orthographic camera ymag {ymag} must be positive")
    _check_size(width, height)
    f = (height / 2.0) / ymag
    return Camera(np.asarray(T_world_camera, np.float64), int(width), int(height), f, f,
                  width / 2.0, height / 2.0, True, znear, zfar)  # fmt: skip


def look_at_camera(
    eye, target, up=(0.0, 1.0, 0.0), yfov_deg: float = 35.0, width: int = 640, height: int = 480
) -> Camera:
    """Perspective camera at ``eye`` looking at ``target`` (gluLookAt conventions)."""
    try:
        T = look_at(eye, target, up)
    except ValueError as e:
        raise ValueError(f"camera: {e}; move the eye or change 'up'") from None
    return perspective(T, width, height, yfov_deg)


def from_gltf_camera(gltf_camera, T_world_node: np.ndarray, width: int, height: int) -> Camera:
    """A :class:`Camera` from a glTF camera on a node with world transform ``T_world_node``.

    The node's scale is removed (glTF cameras ignore it). A perspective camera keeps its vertical
    field of view; the image size is the caller's.
    """
    T = np.asarray(T_world_node, dtype=np.float64).copy()
    T[:3, :3] /= np.linalg.norm(T[:3, :3], axis=0, keepdims=True)
    zfar = gltf_camera.zfar if gltf_camera.zfar else 1e5
    if gltf_camera.orthographic:
        return orthographic(T, width, height, gltf_camera.ymag, gltf_camera.znear, zfar)
    return perspective(T, width, height, np.degrees(gltf_camera.yfov), gltf_camera.znear, zfar)


def auto_camera(
    points_world: np.ndarray,
    width: int = 640,
    height: int = 480,
    yfov_deg: float = 30.0,
    azimuth_deg: float = 35.0,
    elevation_deg: float = 12.0,
    margin: float = 0.08,
    up=(0.0, 1.0, 0.0),
) -> Camera:
    """A three-quarter front view that keeps every given point in the image.

    glTF characters face +Z, so the eye sits in front (+Z) of the points, turned ``azimuth_deg`` about
    +Y towards +X and raised ``elevation_deg``. The distance is the smallest that keeps all points
    inside the image with ``margin`` (a fraction of each half-size) to spare.

    Parameters
    ----------
    points_world : (N, 3) float
        Every vertex position of every frame to keep in view (e.g. a subsample of the posed clip).
    """
    p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) == 0:
        raise ValueError("auto camera: there are no finite points to frame")
    _check_size(width, height)
    lo, hi = p.min(axis=0), p.max(axis=0)
    target = 0.5 * (lo + hi)
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    back = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    T = look_at(target + back, target, up)
    R = T[:3, :3]
    rel = (p - target) @ R  # coordinates along camera right, up, back
    tan_y = np.tan(np.radians(yfov_deg) / 2.0) * (1.0 - margin)
    tan_x = tan_y * width / height
    # a point at (x, y, z) relative to the target is seen at x / (d - z): need |x| <= tan * (d - z)
    d = max(
        float(np.max(np.abs(rel[:, 0]) / tan_x + rel[:, 2])),
        float(np.max(np.abs(rel[:, 1]) / tan_y + rel[:, 2])),
        float(np.max(rel[:, 2])) + 1e-3,
    )
    extent = float(np.linalg.norm(hi - lo)) or 1.0
    eye = target + back * d
    cam = perspective(look_at(eye, target, up), width, height, yfov_deg,
                      znear=max(1e-3, 0.01 * extent), zfar=d + 10.0 * extent)  # fmt: skip
    return cam


def _check_size(width: int, height: int) -> None:
    if int(width) != width or int(height) != height or width < 1 or height < 1:
        raise ValueError(f"image size {width}x{height} must be positive whole pixels")
    if width * height > 8192 * 8192:
        raise ValueError(f"image size {width}x{height} is too large; use at most 8192x8192")
