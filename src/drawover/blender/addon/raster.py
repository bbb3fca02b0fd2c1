"""Grease Pencil strokes as a drawing: round-capped thick polylines rasterised with numpy, written as a PNG.

Ink is dark (the layer's strokes are black at full coverage) on a transparent background, anti-aliased by the
pixel's coverage, the way drawover reads an RGBA drawing (composited over white paper).
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np


def stroke_coverage(
    points_xy: np.ndarray, radius_px: np.ndarray, stroke_id: np.ndarray, width: int, height: int
) -> np.ndarray:
    """Ink coverage of strokes drawn as round-capped segments.

    Parameters
    ----------
    points_xy : (N, 2) float, pixels (x right, y down, origin top-left)
    radius_px : (N,) float, pixels; NaN for points behind the camera (their segments are dropped)
    stroke_id : (N,) int
        Which stroke each point belongs to; consecutive points of one stroke are joined.
    width, height : int

    Returns
    -------
    (height, width) float32 in [0, 1]
    """
    cov = np.zeros((height, width), np.float32)
    p = np.asarray(points_xy, dtype=np.float64)
    r = np.asarray(radius_px, dtype=np.float64)
    sid = np.asarray(stroke_id)
    if len(p) == 0:
        return cov
    # A one-point stroke is a dot: a segment from the point to itself.
    a_idx = np.arange(len(p))
    joined = np.r_[sid[1:] == sid[:-1], False]
    lone = ~joined & np.r_[True, ~joined[:-1]]
    seg_a = np.r_[a_idx[joined], a_idx[lone]]
    seg_b = np.r_[a_idx[joined] + 1, a_idx[lone]]
    A, B = p[seg_a], p[seg_b]
    R = np.maximum(r[seg_a], r[seg_b])
    ok = np.isfinite(A).all(1) & np.isfinite(B).all(1) & np.isfinite(R)
    A, B, R = A[ok], B[ok], R[ok]
    lo = np.floor(np.minimum(A, B) - R[:, None] - 1).astype(np.int64)
    hi = np.ceil(np.maximum(A, B) + R[:, None] + 1).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [width, height])
    for i in np.flatnonzero((hi > lo).all(1)):  # one small box per segment (strokes, not vertices)
        x0, y0 = lo[i]
        x1, y1 = hi[i]
        gx, gy = np.meshgrid(np.arange(x0, x1) + 0.5, np.arange(y0, y1) + 0.5)
        d = B[i] - A[i]
        dd = float(d @ d)
        u = np.clip(((gx - A[i, 0]) * d[0] + (gy - A[i, 1]) * d[1]) / dd, 0, 1) if dd > 0 else 0.0
        dist = np.hypot(gx - A[i, 0] - u * d[0], gy - A[i, 1] - u * d[1])
        c = np.clip(R[i] + 0.5 - dist, 0.0, 1.0).astype(np.float32)
        np.maximum(cov[y0:y1, x0:x1], c, out=cov[y0:y1, x0:x1])
    return cov


def ink_rgba(coverage: np.ndarray) -> np.ndarray:
    """Black ink whose alpha is the coverage, on a transparent background. ``(H, W) -> (H, W, 4) uint8``."""
    out = np.zeros(coverage.shape + (4,), np.uint8)
    out[..., 3] = np.round(np.clip(coverage, 0, 1) * 255).astype(np.uint8)
    return out


def png_bytes(rgba: np.ndarray) -> bytes:
    """An 8-bit RGBA PNG of ``(H, W, 4) uint8`` pixels (first row at the top)."""
    h, w = rgba.shape[:2]
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rgba.reshape(h, w * 4)], axis=1).tobytes()

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")


def write_png(path: str | Path, rgba: np.ndarray) -> None:
    """Write ``rgba`` to ``path`` through a temporary file renamed into place (an interrupted write leaves nothing)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(png_bytes(rgba))
    tmp.replace(path)
