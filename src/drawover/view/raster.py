"""Z-buffer rasteriser (numba): depth, face id and perspective-correct barycentrics per pixel.

Every triangle is rasterised, front- and back-facing alike; the nearest surface wins. Coverage is
sampled at pixel centres ``(x + 0.5, y + 0.5)`` with the top-left fill rule on vertices snapped to a
1/256-pixel grid, with exact integer edge functions, so triangles that share an edge neither leave cracks
nor cover a pixel twice. Triangles that cross the near plane (or reach far outside the image) are clipped
in camera space before projection; their pieces keep the face id of the original triangle.

Depth is the distance along the viewing axis (``-Z`` in camera space, the same as
:meth:`~drawover.view.camera.Camera.project`). A perspective camera interpolates ``1/depth`` linearly in
screen space, an orthographic one ``depth`` itself. Barycentrics are found in a second pass, per covered
pixel, by intersecting the pixel's ray with the plane of the face seen there, so they are exact (and
perspective-correct) whatever clipping happened.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from drawover.view.camera import Camera

__all__ = ["RasterBuffers", "rasterize"]

_SUB = 256  # sub-pixel grid: vertices snap to 1/256 pixel
_HALF = 128
_GUARD = 131072.0  # pixels beyond the image that a vertex may reach before the triangle is clipped
_ROW_GROUP = 8  # rows are dealt to threads in interleaved groups of this many


@dataclass(frozen=True, eq=False)
class RasterBuffers:
    """What the rasteriser saw at each pixel centre.

    Attributes
    ----------
    depth : (H, W) float32
        Camera depth along the viewing axis (world units) of the nearest surface; ``+inf`` on background.
    face_id : (H, W) int32
        Index into ``faces`` of the nearest triangle; ``-1`` on background.
    bary : (H, W, 3) float32 or None
        Perspective-correct barycentric weights of the triangle's three vertices (in ``faces`` order) at
        the pixel centre; they sum to 1 on covered pixels and are 0 on background. None when rasterised
        with ``barycentrics=False``.
    """

    depth: np.ndarray
    face_id: np.ndarray
    bary: np.ndarray | None

    @property
    def coverage(self) -> np.ndarray:
        """Pixels showing some triangle. ``(H, W) bool``."""
        return self.face_id >= 0

    @property
    def shape(self) -> tuple[int, int]:
        """Image size ``(H, W)``."""
        return self.face_id.shape


def rasterize(
    camera: Camera, vertices_world: np.ndarray, faces: np.ndarray, barycentrics: bool = True
) -> RasterBuffers:
    """Rasterise a triangle mesh with a z-buffer.

    Parameters
    ----------
    camera : Camera
        Perspective or orthographic; its ``width``/``height`` set the image size and ``znear``/``zfar``
        the depth range kept.
    vertices_world : (V, 3) float
        Vertex positions in world space.
    faces : (F, 3) int
        Vertex indices of each triangle. Both windings are drawn.
    barycentrics : bool
        Also compute ``bary``; visibility tests (lines, anchors) need only depth and face id.

    Returns
    -------
    RasterBuffers
        ``depth (H, W) float32``, ``face_id (H, W) int32`` and ``bary (H, W, 3) float32`` (or None).

    Raises
    ------
    DrawoverError
        If the arrays have the wrong shape or faces index missing vertices.
    """
    v, f = _check_mesh(vertices_world, faces)
    H, W = int(camera.height), int(camera.width)
    pc = camera.to_camera(v) if len(v) else np.zeros((0, 3))
    cam = np.ascontiguousarray(np.stack([pc[:, 0], pc[:, 1], -pc[:, 2]], axis=1), dtype=np.float64)
    intr = np.array([camera.fx, camera.fy, camera.cx, camera.cy, camera.znear, camera.zfar], np.float64)
    ortho = bool(camera.orthographic)
    planes = _clip_planes(intr, W, H, ortho)

    fx3, fy3, key3, bbox, valid, needs_clip = _setup(cam, f, intr, ortho, W, H)
    clip_ids = np.flatnonzero(needs_clip)
    if len(clip_ids):
        cfx, cfy, ckey, cbbox, cface = _setup_clipped(cam, f, clip_ids, planes, intr, ortho, W, H)
        keep = np.flatnonzero(valid)
        fx3 = np.concatenate([fx3[keep], cfx])
        fy3 = np.concatenate([fy3[keep], cfy])
        key3 = np.concatenate([key3[keep], ckey])
        bbox = np.concatenate([bbox[keep], cbbox])
        face = np.concatenate([keep.astype(np.int32), cface])
    else:  # records stay in face order; those that cover nothing are skipped (face -1), not copied out
        face = np.where(valid, np.arange(len(valid), dtype=np.int32), np.int32(-1))

    # the kernel is compiled serial (parallel=True cost 5.6 s of first-run compile and was slower on 2 shared
    # cores: docs/performance.md): one row-group owner; the split stays for a parallel build
    n_threads = 1
    depth = np.empty((H, W), np.float32)  # the interpolation key while drawing, the depth at the end
    face_id = np.empty((H, W), np.int32)
    _raster(fx3, fy3, key3, bbox, face, depth, face_id, n_threads, ortho)

    if not barycentrics:
        return RasterBuffers(depth=depth, face_id=face_id, bary=None)
    coeff = _bary_planes(cam, f, intr, ortho)
    bary = np.empty((H, W, 3), np.float32)
    _resolve_bary(face_id, coeff, bary)
    return RasterBuffers(depth=depth, face_id=face_id, bary=bary)


def _check_mesh(vertices_world: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices_world, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"rasterize: vertices must have shape (V, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or (f.size and not np.issubdtype(f.dtype, np.integer)):
        raise ValueError(f"rasterize: faces must be an integer array of shape (F, 3), got {f.shape} {f.dtype}")
    f = np.ascontiguousarray(f, dtype=np.int64)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"rasterize: faces index vertices 0..{len(v) - 1} only, found {f.min()}..{f.max()}")
    return np.ascontiguousarray(v), f


def _clip_planes(intr: np.ndarray, W: int, H: int, ortho: bool) -> np.ndarray:
    """Half-spaces ``a X + b Y + c z + d >= 0`` (camera X, Y and depth z) kept before projection."""
    fx, fy, cx, cy, znear, zfar = intr
    xlo, xhi, ylo, yhi = -_GUARD, W + _GUARD, -_GUARD, H + _GUARD
    if ortho:  # x = cx + fx X, y = cy - fy Y
        rows = [
            [0.0, 0.0, 1.0, -znear],
            [0.0, 0.0, -1.0, zfar],
            [fx, 0.0, 0.0, cx - xlo],
            [-fx, 0.0, 0.0, xhi - cx],
            [0.0, -fy, 0.0, cy - ylo],
            [0.0, fy, 0.0, yhi - cy],
        ]
    else:  # x = cx + fx X / z, y = cy - fy Y / z, with z > 0
        rows = [
            [0.0, 0.0, 1.0, -znear],
            [0.0, 0.0, -1.0, zfar],
            [fx, 0.0, cx - xlo, 0.0],
            [-fx, 0.0, xhi - cx, 0.0],
            [0.0, -fy, cy - ylo, 0.0],
            [0.0, fy, yhi - cy, 0.0],
        ]
    return np.array(rows, np.float64)


@numba.njit(cache=True)
def _bary_planes(cam: np.ndarray, f: np.ndarray, intr: np.ndarray, ortho: bool) -> np.ndarray:
    """Per face, affine functions of the pixel position proportional to the barycentrics.

    ``b_i(x, y) ∝ P[f, i, 0] x + P[f, i, 1] y + P[f, i, 2]``. For a ray ``o + t d`` the barycentric of
    vertex ``i`` is proportional to ``d · ((v_j - o) × (v_k - o))``, ``j, k`` the other two vertices in
    order; with camera coordinates ``(X, Y, Z = -z)`` this is affine in the pixel position for both camera
    kinds. ``(F, 3, 3) float64``.
    """
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    F = f.shape[0]
    P = np.empty((F, 3, 3), np.float64)
    for t in numba.prange(F):
        for i in range(3):
            j, k = f[t, (i + 1) % 3], f[t, (i + 2) % 3]
            jx, jy, jz = cam[j, 0], cam[j, 1], -cam[j, 2]
            kx, ky, kz = cam[k, 0], cam[k, 1], -cam[k, 2]
            if ortho:  # o = (X, Y, 0), d = (0, 0, -1)
                dx, dy = kx - jx, ky - jy
                cz = jx * ky - jy * kx
                P[t, i, 0] = dy / fx
                P[t, i, 1] = dx / fy
                P[t, i, 2] = -cz - cx * dy / fx - cy * dx / fy
            else:  # o = 0, d = ((x - cx) / fx, -(y - cy) / fy, -1)
                c0 = jy * kz - jz * ky
                c1 = jz * kx - jx * kz
                c2 = jx * ky - jy * kx
                P[t, i, 0] = c0 / fx
                P[t, i, 1] = -c1 / fy
                P[t, i, 2] = -c0 * cx / fx + c1 * cy / fy - c2
    return P


@numba.njit(cache=True, inline="always")
def _project(X: float, Y: float, z: float, intr: np.ndarray, ortho: bool) -> tuple[float, float, float]:
    """Pixel position and interpolation key (``-1/z`` or ``z``: smaller is nearer) of a camera point."""
    if ortho:
        return intr[2] + intr[0] * X, intr[3] - intr[1] * Y, z
    inv = 1.0 / z
    return intr[2] + intr[0] * X * inv, intr[3] - intr[1] * Y * inv, -inv


@numba.njit(cache=True)
def _snap(v: float) -> np.int64:
    return np.int64(np.floor(v * _SUB + 0.5))


@numba.njit(cache=True)
def _ceil_div(a: np.int64, b: np.int64) -> np.int64:
    return -((-a) // b)


@numba.njit(cache=True, inline="always")
def _span_lo(R: np.int64, S: np.int64, inv_S: float) -> np.int64:
    """Smallest ``i`` with ``S i + R >= 0`` for ``S > 0`` (float guess, exact integer fix-up)."""
    i = np.int64(np.ceil(-R * inv_S))
    while S * i + R < 0:
        i += 1
    while S * (i - 1) + R >= 0:
        i -= 1
    return i


@numba.njit(cache=True, inline="always")
def _clip_span(lo: np.int64, hi: np.int64, R: np.int64, S: np.int64, inv_S: float) -> tuple[np.int64, np.int64]:
    """Narrow the column span ``lo..hi`` to the ``i`` with ``S i + R >= 0`` (empty: ``lo > hi``)."""
    if S > 0:
        return max(lo, _span_lo(R, S, inv_S)), hi
    if S < 0:
        return lo, min(hi, _span_hi(R, S, inv_S))
    if R < 0:
        return np.int64(1), np.int64(0)
    return lo, hi


@numba.njit(cache=True, inline="always")
def _span_hi(R: np.int64, S: np.int64, inv_S: float) -> np.int64:
    """Largest ``i`` with ``S i + R >= 0`` for ``S < 0``."""
    i = np.int64(np.floor(-R * inv_S))
    while S * i + R < 0:
        i -= 1
    while S * (i + 1) + R >= 0:
        i += 1
    return i


@numba.njit(cache=True)
def _emit(sx0, sy0, k0, sx1, sy1, k1, sx2, sy2, k2, W, H, fx3, fy3, key3, bbox, i) -> bool:
    """Snap, orient and bound one screen triangle (corners ``(sx, sy)`` with keys ``k``) into record ``i``;
    False if it covers nothing."""
    x0, y0, x1, y1, x2, y2 = _snap(sx0), _snap(sy0), _snap(sx1), _snap(sy1), _snap(sx2), _snap(sy2)
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    if area == 0:
        return False
    # the depth plane comes from the unsnapped positions, so snapping moves edges, never depths
    ex1, ey1, ex2, ey2 = sx1 - sx0, sy1 - sy0, sx2 - sx0, sy2 - sy0
    det = ex1 * ey2 - ey1 * ex2
    if det == 0.0:
        return False
    gx = ((k1 - k0) * ey2 - (k2 - k0) * ey1) / det
    gy = (ex1 * (k2 - k0) - ex2 * (k1 - k0)) / det
    if area < 0:
        x1, x2 = x2, x1
        y1, y2 = y2, y1
    lo_x = min(x0, min(x1, x2))
    hi_x = max(x0, max(x1, x2))
    lo_y = min(y0, min(y1, y2))
    hi_y = max(y0, max(y1, y2))
    px0 = max(_ceil_div(lo_x - _HALF, _SUB), 0)
    px1 = min((hi_x - _HALF) // _SUB, W - 1)
    py0 = max(_ceil_div(lo_y - _HALF, _SUB), 0)
    py1 = min((hi_y - _HALF) // _SUB, H - 1)
    if px0 > px1 or py0 > py1:
        return False
    fx3[i, 0], fx3[i, 1], fx3[i, 2] = x0, x1, x2
    fy3[i, 0], fy3[i, 1], fy3[i, 2] = y0, y1, y2
    # key plane: k(x, y) = k0 + gx (x - xs[0]) + gy (y - ys[0]) in pixels
    key3[i, 0], key3[i, 1], key3[i, 2] = k0 - gx * sx0 - gy * sy0, gx, gy
    bbox[i, 0], bbox[i, 1], bbox[i, 2], bbox[i, 3] = px0, px1, py0, py1
    return True


@numba.njit(cache=True)
def _setup(cam, faces, intr, ortho, W, H):
    """Project every triangle that needs no clipping; flag the others."""
    F = faces.shape[0]
    fx3 = np.empty((F, 3), np.int64)
    fy3 = np.empty((F, 3), np.int64)
    key3 = np.empty((F, 3), np.float64)
    bbox = np.empty((F, 4), np.int64)
    valid = np.zeros(F, np.bool_)
    needs_clip = np.zeros(F, np.bool_)
    znear, zfar = intr[4], intr[5]
    for t in numba.prange(F):
        a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
        za, zb, zc = cam[a, 2], cam[b, 2], cam[c, 2]
        if not (znear < za < zfar and znear < zb < zfar and znear < zc < zfar):
            needs_clip[t] = True
            continue
        x0, y0, k0 = _project(cam[a, 0], cam[a, 1], za, intr, ortho)
        x1, y1, k1 = _project(cam[b, 0], cam[b, 1], zb, intr, ortho)
        x2, y2, k2 = _project(cam[c, 0], cam[c, 1], zc, intr, ortho)
        gx, gy = W + _GUARD, H + _GUARD  # (written out per corner so that a NaN fails too)
        if not (-_GUARD <= x0 <= gx and -_GUARD <= x1 <= gx and -_GUARD <= x2 <= gx and -_GUARD <= y0 <= gy
                and -_GUARD <= y1 <= gy and -_GUARD <= y2 <= gy):  # fmt: skip
            needs_clip[t] = True
            continue
        valid[t] = _emit(x0, y0, k0, x1, y1, k1, x2, y2, k2, W, H, fx3, fy3, key3, bbox, t)
    return fx3, fy3, key3, bbox, valid, needs_clip


@numba.njit(cache=True)
def _setup_clipped(cam, faces, ids, planes, intr, ortho, W, H):
    """Clip flagged triangles against the near plane and guard band; fan the pieces into records."""
    n_max = ids.shape[0] * 7
    fx3 = np.empty((n_max, 3), np.int64)
    fy3 = np.empty((n_max, 3), np.int64)
    key3 = np.empty((n_max, 3), np.float64)
    bbox = np.empty((n_max, 4), np.int64)
    face = np.empty(n_max, np.int32)
    poly = np.empty((12, 3))
    tmp = np.empty((12, 3))
    px = np.empty(12)
    py = np.empty(12)
    pk = np.empty(12)
    n_out = 0
    for ii in range(ids.shape[0]):
        t = ids[ii]
        n = 3
        for j in range(3):
            for c in range(3):
                poly[j, c] = cam[faces[t, j], c]
        for p in range(planes.shape[0]):
            a, b, c, d = planes[p, 0], planes[p, 1], planes[p, 2], planes[p, 3]
            m = 0
            for j in range(n):
                q = (j + 1) % n
                dj = a * poly[j, 0] + b * poly[j, 1] + c * poly[j, 2] + d
                dq = a * poly[q, 0] + b * poly[q, 1] + c * poly[q, 2] + d
                if dj >= 0:
                    tmp[m, 0], tmp[m, 1], tmp[m, 2] = poly[j, 0], poly[j, 1], poly[j, 2]
                    m += 1
                if (dj >= 0) != (dq >= 0):  # crossing: interpolate from the inside end, the same for both faces
                    if dj >= 0:
                        i_in, i_out, d_in, d_out = j, q, dj, dq
                    else:
                        i_in, i_out, d_in, d_out = q, j, dq, dj
                    s = d_in / (d_in - d_out)
                    for cc in range(3):
                        tmp[m, cc] = poly[i_in, cc] + s * (poly[i_out, cc] - poly[i_in, cc])
                    m += 1
            n = m
            for j in range(n):
                poly[j, 0], poly[j, 1], poly[j, 2] = tmp[j, 0], tmp[j, 1], tmp[j, 2]
            if n < 3:
                break
        if n < 3:
            continue
        ok = True
        for j in range(n):
            if not poly[j, 2] > 0.0:
                ok = False
            px[j], py[j], pk[j] = _project(poly[j, 0], poly[j, 1], max(poly[j, 2], intr[4]), intr, ortho)
        if not ok:
            continue
        for j in range(1, n - 1):
            if _emit(px[0], py[0], pk[0], px[j], py[j], pk[j], px[j + 1], py[j + 1], pk[j + 1], W, H, fx3, fy3, key3,
                     bbox, n_out):  # fmt: skip
                face[n_out] = t
                n_out += 1
    return fx3[:n_out], fy3[:n_out], key3[:n_out], bbox[:n_out], face[:n_out]


@numba.njit(cache=True)
def _raster(fx3, fy3, key3, bbox, face, key, face_id, n_threads, ortho):
    """Scan-convert every record (``face < 0``: none); thread ``tid`` owns the row groups ``g`` with
    ``g % n_threads == tid``. ``key`` holds the interpolation key while drawing and the depth at the end."""
    H, W = key.shape
    N = fx3.shape[0]
    owner = np.empty(H, np.int64)
    for y in range(H):
        owner[y] = (y // _ROW_GROUP) % n_threads
    for tid in numba.prange(n_threads):
        for y in range(H):
            if owner[y] == tid:
                for x in range(W):
                    key[y, x] = np.inf
                    face_id[y, x] = -1
        for t in range(N):
            ft = face[t]
            if ft < 0:
                continue
            py0, py1 = bbox[t, 2], bbox[t, 3]
            # this thread's first row group of the triangle's rows; none: the other threads draw it
            g0 = py0 // _ROW_GROUP
            g = g0 + (tid - g0) % n_threads
            if g * _ROW_GROUP > py1:
                continue
            x0, x1, x2 = fx3[t, 0], fx3[t, 1], fx3[t, 2]
            y0, y1, y2 = fy3[t, 0], fy3[t, 1], fy3[t, 2]
            # inward edge normals (A, B) of edges v1->v2, v2->v0, v0->v1
            A0, B0 = y1 - y2, x2 - x1
            A1, B1 = y2 - y0, x0 - x2
            A2, B2 = y0 - y1, x1 - x0
            # top-left rule: an edge (dx, dy) owns the pixel centres on it if dy < 0 or (dy == 0, dx > 0)
            b0 = 0 if (-A0 < 0 or (A0 == 0 and B0 > 0)) else -1
            b1 = 0 if (-A1 < 0 or (A1 == 0 and B1 > 0)) else -1
            b2 = 0 if (-A2 < 0 or (A2 == 0 and B2 > 0)) else -1
            kc, gx, gy = key3[t, 0], key3[t, 1], key3[t, 2]
            px0, px1 = bbox[t, 0], bbox[t, 1]
            S0, S1, S2 = A0 * _SUB, A1 * _SUB, A2 * _SUB
            iS0 = 1.0 / S0 if S0 != 0 else 0.0
            iS1 = 1.0 / S1 if S1 != 0 else 0.0
            iS2 = 1.0 / S2 if S2 != 0 else 0.0
            # edge values at column px0 of row py0; each row adds B * _SUB
            X = px0 * _SUB + _HALF
            Y = py0 * _SUB + _HALF
            Q0 = A0 * (X - x1) + B0 * (Y - y1) + b0
            Q1 = A1 * (X - x2) + B1 * (Y - y2) + b1
            Q2 = A2 * (X - x0) + B2 * (Y - y0) + b2
            T0, T1, T2 = B0 * _SUB, B1 * _SUB, B2 * _SUB
            # visit only this thread's row groups of the triangle's rows
            while g * _ROW_GROUP <= py1:
                ya = max(py0, g * _ROW_GROUP)
                yb = min(py1, g * _ROW_GROUP + _ROW_GROUP - 1)
                g += n_threads
                dy = ya - py0
                R0 = Q0 + dy * T0 - T0
                R1 = Q1 + dy * T1 - T1
                R2 = Q2 + dy * T2 - T2
                for y in range(ya, yb + 1):
                    R0 += T0
                    R1 += T1
                    R2 += T2
                    # columns px0 + i with S i + R >= 0 for all three edges
                    lo, hi = _clip_span(np.int64(0), px1 - px0, R0, S0, iS0)
                    lo, hi = _clip_span(lo, hi, R1, S1, iS1)
                    lo, hi = _clip_span(lo, hi, R2, S2, iS2)
                    if lo > hi:
                        continue
                    krow = kc + gy * (y + 0.5) + gx * (px0 + 0.5)
                    for i in range(lo, hi + 1):
                        k = krow + gx * i
                        x = px0 + i
                        if k < key[y, x]:
                            key[y, x] = k
                            face_id[y, x] = ft
        # keys to depth on this thread's own rows (the background keeps inf)
        if not ortho:
            for y in range(H):
                if owner[y] == tid:
                    for x in range(W):
                        if face_id[y, x] >= 0:
                            key[y, x] = -1.0 / key[y, x]
    return


@numba.njit(cache=True)
def _resolve_bary(face_id, coeff, bary):
    """Barycentrics of the face seen at each pixel centre (0 on background)."""
    H, W = face_id.shape
    for y in numba.prange(H):
        yc = y + 0.5
        for x in range(W):
            f = face_id[y, x]
            if f < 0:
                bary[y, x, 0] = 0.0
                bary[y, x, 1] = 0.0
                bary[y, x, 2] = 0.0
                continue
            xc = x + 0.5
            b0 = coeff[f, 0, 0] * xc + coeff[f, 0, 1] * yc + coeff[f, 0, 2]
            b1 = coeff[f, 1, 0] * xc + coeff[f, 1, 1] * yc + coeff[f, 1, 2]
            b2 = coeff[f, 2, 0] * xc + coeff[f, 2, 1] * yc + coeff[f, 2, 2]
            s = b0 + b1 + b2
            if s != 0.0:
                b0, b1, b2 = b0 / s, b1 / s, b2 / s
            b0 = min(max(b0, 0.0), 1.0)
            b1 = min(max(b1, 0.0), 1.0)
            b2 = min(max(b2, 0.0), 1.0)
            s = b0 + b1 + b2
            if s > 0.0:
                b0, b1, b2 = b0 / s, b1 / s, b2 / s
            else:
                b0, b1, b2 = 1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0
            bary[y, x, 0] = b0
            bary[y, x, 1] = b1
            bary[y, x, 2] = b2
    return
