"""Writing rendered frames as PNG files."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image

from drawover.io.files import atomic_write_bytes


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an ``(H, W)``, ``(H, W, 3)`` or ``(H, W, 4)`` uint8 image (RGBA keeps its alpha)."""
    arr = np.ascontiguousarray(image)
    if arr.dtype != np.uint8:
        raise TypeError(f"encode_png expects uint8 pixels, got {arr.dtype}")
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG", optimize=False, compress_level=4)
    return buf.getvalue()


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Write an image as PNG atomically (see :func:`encode_png`)."""
    atomic_write_bytes(path, encode_png(image))


def over_background(rgba: np.ndarray, background=(255, 255, 255)) -> np.ndarray:
    """Composite straight-alpha RGBA ``(H, W, 4)`` uint8 over an opaque colour. Returns ``(H, W, 3)`` uint8."""
    a = rgba[..., 3:4].astype(np.float32) / 255.0
    bg = np.asarray(background, dtype=np.float32)[None, None, :3]
    out = rgba[..., :3].astype(np.float32) * a + bg * (1.0 - a)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)
