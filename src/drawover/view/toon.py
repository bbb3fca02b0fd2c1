"""Cel shading of rasterised meshes: per-pixel base colour, a few flat tone bands, no black shadows."""

from __future__ import annotations

import numba
import numpy as np

from drawover.geometry.mesh import face_normals
from drawover.view.camera import Camera
from drawover.view.raster import RasterBuffers

__all__ = ["default_light_dir", "shade"]

# Toward the key light in camera space: from the upper left, in front of the subject (camera looks down -Z).
_KEY_LIGHT_CAMERA = np.array([-0.5, 0.6, 0.62])


def default_light_dir(camera: Camera) -> np.ndarray:
    """World direction toward the default key light: upper front-left as seen from ``camera``. ``(3,)``."""
    d = camera.T_world_camera[:3, :3] @ _KEY_LIGHT_CAMERA
    return d / np.linalg.norm(d)


def shade(
    buffers: RasterBuffers,
    camera: Camera,
    vertices_world: np.ndarray,
    faces: np.ndarray,
    colors: np.ndarray,
    normals_world: np.ndarray,
    light_dir: np.ndarray | None = None,
    bands: int = 3,
    ambient: float = 0.45,
) -> np.ndarray:
    """Cel-shade the pixels a rasteriser saw.

    The base colour is the per-vertex colour interpolated with the pixel's barycentrics. The tone is
    ``n · l`` of the interpolated (unit) normal, cut into ``bands`` flat steps from ``ambient`` (the
    shadow tone, so shadows are never black) to 1. Back faces seen through holes or open boundaries are
    lit with their normal turned toward the viewer.

    Parameters
    ----------
    buffers : RasterBuffers
        From :func:`~drawover.view.raster.rasterize` with the same camera, vertices and faces.
    camera : Camera
    vertices_world : (V, 3) float
    faces : (F, 3) int
    colors : (V, 4) or (V, 3) or (4,) float in [0, 1]
        Straight (not premultiplied) RGBA per vertex, or one colour for the whole mesh.
    normals_world : (V, 3) float
        Shading normals (unit or not; they are normalised per pixel after interpolation).
    light_dir : (3,) float, optional
        World direction *toward* the light; default :func:`default_light_dir` (camera-relative key light).
    bands : int
        Number of tone steps, at least 1 (1 = flat colour).
    ambient : float
        Tone of the darkest band, in (0, 1].

    Returns
    -------
    (H, W, 4) float32
        **Straight** (not premultiplied) RGBA in [0, 1]; alpha is the interpolated vertex alpha on covered
        pixels and 0 on background, where RGB is 0 too.
    """
    v = np.asarray(vertices_world, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    n = np.ascontiguousarray(normals_world, dtype=np.float64)
    if n.shape != v.shape:
        raise ValueError(f"shade: normals_world must have the shape of the vertices {v.shape}, got {n.shape}")
    if int(bands) < 1:
        raise ValueError(f"shade: bands must be at least 1, got {bands}")
    if not 0.0 < ambient <= 1.0:
        raise ValueError(f"shade: ambient must be in (0, 1], got {ambient}")
    c = _vertex_colors(colors, len(v))
    light = default_light_dir(camera) if light_dir is None else np.asarray(light_dir, np.float64).reshape(3)
    ln = float(np.linalg.norm(light))
    if not ln > 0:
        raise ValueError("shade: light_dir must be a non-zero vector")
    light = light / ln
    # which faces are seen from behind: their interpolated normals are flipped toward the viewer
    fn = face_normals(v, f, unit=False)
    if camera.orthographic:
        back = fn @ (-camera.forward) < 0.0
    else:
        back = np.einsum("ij,ij->i", fn, camera.eye - v[f[:, 0]]) < 0.0
    tones = ambient + (1.0 - ambient) * (np.arange(bands) / max(bands - 1, 1))
    if bands == 1:
        tones = np.ones(1)
    out = np.zeros(buffers.shape + (4,), np.float32)
    _shade(buffers.face_id, buffers.bary, f, c, n, back, light, tones, out)
    return out


def _vertex_colors(colors: np.ndarray, n_vertices: int) -> np.ndarray:
    c = np.asarray(colors, dtype=np.float64)
    if c.ndim == 1:
        c = np.broadcast_to(c, (n_vertices, c.shape[0]))
    if c.ndim != 2 or c.shape[0] != n_vertices or c.shape[1] not in (3, 4):
        raise ValueError(f"colors must be (V, 4), (V, 3) or (4,) with V = {n_vertices}, got {np.shape(colors)}")
    if c.shape[1] == 3:
        c = np.concatenate([c, np.ones((n_vertices, 1))], axis=1)
    return np.ascontiguousarray(np.clip(c, 0.0, 1.0))


@numba.njit(cache=True)
def _shade(face_id, bary, faces, colors, normals, back, light, tones, out):
    H, W = face_id.shape
    nb = tones.shape[0]
    for y in numba.prange(H):
        for x in range(W):
            f = face_id[y, x]
            if f < 0:
                continue
            b0, b1, b2 = bary[y, x, 0], bary[y, x, 1], bary[y, x, 2]
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            nx = b0 * normals[i0, 0] + b1 * normals[i1, 0] + b2 * normals[i2, 0]
            ny = b0 * normals[i0, 1] + b1 * normals[i1, 1] + b2 * normals[i2, 1]
            nz = b0 * normals[i0, 2] + b1 * normals[i1, 2] + b2 * normals[i2, 2]
            nn = np.sqrt(nx * nx + ny * ny + nz * nz)
            ndl = 0.0
            if nn > 0.0:
                ndl = (nx * light[0] + ny * light[1] + nz * light[2]) / nn
            if back[f]:
                ndl = -ndl
            band = int(max(ndl, 0.0) * nb)
            if band > nb - 1:
                band = nb - 1
            if ndl <= 0.0:
                band = 0
            tone = tones[band]
            for ch in range(3):
                out[y, x, ch] = tone * (b0 * colors[i0, ch] + b1 * colors[i1, ch] + b2 * colors[i2, ch])
            out[y, x, 3] = b0 * colors[i0, 3] + b1 * colors[i1, 3] + b2 * colors[i2, 3]
    return
