"""Draw-overs as ink: an ink-strength map and a thinned stroke skeleton from a PNG, JPEG or SVG drawing.

A drawing is whatever an animator hands over: a layer exported from a drawing app (strokes on
transparency), a flat PNG/JPEG on white, a phone photo or scan of paper (off-white or grey, unevenly lit,
noisy), in any stroke colour, or an SVG. :func:`load_drawing` turns all of them into the same thing:

1. **Composite** the RGBA image over white, so a transparent layer becomes strokes on white paper and
   its ink strength is its alpha times the stroke's contrast.
2. **Estimate the paper**: a large-scale background of each colour channel, a grey closing (which
   removes every dark feature narrower than the window, i.e. the strokes) smoothed by a Gaussian.
   Uneven light and tinted paper end up in this estimate.
3. **Contrast** of each pixel against its paper: the largest relative darkening over the three
   channels, ``max_c (paper_c - image_c) / paper_c``. Black, blue, red or yellow ink on white all darken
   some channel; only a stroke the colour of the paper is invisible.
4. **Threshold**: Otsu's threshold of the contrast, kept above the paper's own noise (a robust
   median + 6 MAD of the contrast) and an absolute floor. The ink map is the contrast scaled so that the
   threshold maps to 0.5 (``ink >= 0.5`` is the stroke mask) and clipped to [0, 1]; specks smaller than
   a few pixels are dropped. The skeleton is :func:`skimage.morphology.skeletonize` of the mask.

SVG drawings are rasterised with `resvg <https://github.com/linebender/resvg>`_ (the ``resvg-py`` wheel
ships it compiled, no system libraries), at their own size, or at the camera's with ``scale_to_camera``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drawover.errors import BadFileError, BadShotError

__all__ = ["MAX_DRAWING_SIDE", "Drawing", "EmptyDrawingError", "ink_from_rgba", "load_drawing"]

RASTER_SUFFIXES = (".png", ".jpg", ".jpeg")
VECTOR_SUFFIXES = (".svg",)

_MIN_CONTRAST = 0.08  # a stroke must darken its paper by at least this fraction in some channel
_NOISE_MADS = 6.0  # ... and stand this many robust deviations above the paper's noise
_MIN_SPECK_PX = 4  # connected ink blobs smaller than this are dust, not strokes
#: Largest drawing side, pixels: the largest camera image (``drawover.io.shot.MAX_IMAGE_SIDE``).
MAX_DRAWING_SIDE = 8192


class EmptyDrawingError(BadFileError):
    """A drawing in which no ink was found."""


@dataclass(frozen=True, eq=False)
class Drawing:
    """A drawing and the ink found in it.

    Attributes
    ----------
    path : pathlib.Path
        The file it was read from.
    rgba : (H, W, 4) uint8
        The source pixels, straight alpha (an SVG rasterised; a drawing resized when ``scale_to_camera``).
    ink : (H, W) float32
        Ink strength in [0, 1]: the pixel's contrast against the estimated paper, scaled so that the
        stroke threshold is 0.5 (``ink >= 0.5`` is :attr:`mask`).
    mask : (H, W) bool
        Stroke pixels.
    skeleton : (H, W) bool
        The strokes thinned to one-pixel-wide centre lines.
    threshold : float
        The contrast (relative darkening of the paper) at which a pixel counts as ink.
    source_size : (2,) tuple of int
        ``(width, height)`` of the file before any scaling.
    """

    path: Path
    rgba: np.ndarray
    ink: np.ndarray
    mask: np.ndarray
    skeleton: np.ndarray
    threshold: float
    source_size: tuple[int, int]

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return self.ink.shape  # type: ignore[return-value]

    @property
    def size(self) -> tuple[int, int]:
        """``(W, H)``."""
        return self.ink.shape[1], self.ink.shape[0]

    @property
    def skeleton_xy(self) -> np.ndarray:
        """Pixel centres of the skeleton, ``(K, 2)`` float64 in image space (x right, y down)."""
        r, c = np.nonzero(self.skeleton)
        return np.stack([c + 0.5, r + 0.5], axis=1).astype(np.float64)


def load_drawing(
    path: str | Path,
    size: tuple[int, int] | None = None,
    scale_to_camera: bool = False,
    *,
    allow_empty: bool = False,
) -> Drawing:
    """Read a drawing and find its ink.

    Parameters
    ----------
    path : str or pathlib.Path
        A ``.png``, ``.jpg``/``.jpeg`` (grey, RGB or RGBA, any bit depth Pillow reads) or ``.svg`` file.
    size : (W, H) tuple of int, optional
        The camera's image size. A drawing of another size is an error unless ``scale_to_camera``.
        None: keep the file's size.
    scale_to_camera : bool
        Resize (raster: Lanczos; SVG: rasterise at) ``size`` instead of refusing a different size.
    allow_empty : bool
        Return a drawing without ink instead of raising :class:`EmptyDrawingError`.

    Returns
    -------
    Drawing

    Raises
    ------
    BadShotError
        If the drawing's size differs from ``size`` (naming the file and both sizes).
    BadFileError
        If the file is missing or cannot be decoded; :class:`EmptyDrawingError` if it has no ink.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.is_file():
        raise BadFileError(f"{p}: drawing not found; check the path")
    if suffix in VECTOR_SUFFIXES:
        rgba = _rasterise_svg(p, size if scale_to_camera else None)
    elif suffix in RASTER_SUFFIXES:
        rgba = _read_raster(p)
    else:
        raise BadFileError(f"{p}: unsupported drawing type {suffix or '(none)'}; give a .png, .jpg or .svg file")
    source_size = (int(rgba.shape[1]), int(rgba.shape[0]))
    if size is not None and source_size != (int(size[0]), int(size[1])):
        if not scale_to_camera:
            raise BadShotError(
                f"{p}: the drawing is {source_size[0]}x{source_size[1]} pixels but the camera image is "
                f"{size[0]}x{size[1]}; draw over a frame rendered at the camera's size, or scale it to the camera"
            )
        rgba = _resize(rgba, (int(size[0]), int(size[1])))
    ink, threshold = ink_from_rgba(rgba)
    mask = ink >= 0.5
    if not mask.any():
        if not allow_empty:
            raise EmptyDrawingError(
                f"{p}: no ink found in the drawing (nothing darker or more coloured than its paper); "
                "check that the right file is given and that the strokes are not white or fully transparent"
            )
        skeleton = mask.copy()
    else:
        from skimage.morphology import skeletonize

        skeleton = skeletonize(mask)
    return Drawing(p, rgba, ink, mask, skeleton, threshold, source_size)


def ink_from_rgba(rgba: np.ndarray, background_px: int = 21) -> tuple[np.ndarray, float]:
    """Ink strength of an image against its estimated paper.

    Parameters
    ----------
    rgba : (H, W, 4) or (H, W, 3) uint8 or float in [0, 1]
        Straight alpha; transparent pixels are paper.
    background_px : int
        Width of the window over which the paper is estimated; strokes must be thinner than about half
        of it (a 21 px window suits 1–8 px strokes).

    Returns
    -------
    ink : (H, W) float32
        In [0, 1], 0.5 at the threshold; specks under a few pixels zeroed.
    threshold : float
        Contrast (relative darkening) of the threshold; ``inf`` when the image has no ink.
    """
    a = np.asarray(rgba)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise BadFileError(f"ink_from_rgba: expected an (H, W, 3|4) image, got shape {a.shape}")
    contrast = _contrast(a, background_px)
    H, W = contrast.shape
    threshold = _threshold(contrast)
    if not np.isfinite(threshold):
        return np.zeros((H, W), np.float32), float("inf")
    ink = contrast  # scaled in place: at 8192 x 8192 each float32 image is 256 MiB
    ink *= np.float32(0.5 / threshold)
    np.clip(ink, 0.0, 1.0, out=ink)
    mask = ink >= 0.5
    if mask.any():
        from scipy import ndimage
        from skimage.morphology import remove_small_objects

        keep = remove_small_objects(mask, max_size=_MIN_SPECK_PX - 1, connectivity=2)
        specks = mask & ~keep
        if specks.any():
            # zero the specks and the faint halo around them
            ink[ndimage.binary_dilation(specks, np.ones((3, 3), bool)) & ~keep] = 0.0
    return ink, float(threshold)


def _channel(a: np.ndarray, c: int, alpha: np.ndarray | None) -> np.ndarray:
    """Channel ``c`` of ``a`` as float32 in [0, 1], composited over white when ``alpha`` is given."""
    ch = a[..., c].astype(np.float32)
    if a.dtype == np.uint8:
        ch *= np.float32(1.0 / 255.0)
    if alpha is not None:  # over white: ch * alpha + (1 - alpha), without a (1 - alpha) temporary
        ch -= 1.0
        ch *= alpha
        ch += 1.0
    return ch


def _contrast(a: np.ndarray, background_px: int) -> np.ndarray:
    """The largest relative darkening of the paper over the channels, ``(H, W)`` float32.

    One channel at a time, in place, so an 8192 x 8192 drawing needs about five float32 images (1.3 GB)
    rather than a dozen RGB ones.
    """
    from scipy import ndimage

    H, W = a.shape[:2]
    alpha = None
    if a.shape[2] == 4:
        alpha = a[..., 3].astype(np.float32)
        if a.dtype == np.uint8:
            alpha *= np.float32(1.0 / 255.0)
    # paper: a closing (max then min) removes the dark strokes; done at half resolution, then smoothed
    f = 2 if min(H, W) >= 64 else 1  # 2 or 1: the block maximum below assumes it
    h2, w2 = H // f, W // f
    win = max(3, int(round(background_px / f)) | 1)
    contrast = np.zeros((H, W), np.float32)
    paper = np.empty((H, W), np.float32)
    for c in range(3):  # three channels, each vectorised over the image
        ch = _channel(a, c, alpha)
        if f > 1:  # the 2 x 2 block maximum, from four strided views (a reduce over axes (1, 3) is slower)
            e = ch[: h2 * f, : w2 * f]
            small = np.maximum(e[0::2, 0::2], e[0::2, 1::2])
            np.maximum(small, e[1::2, 0::2], out=small)
            np.maximum(small, e[1::2, 1::2], out=small)
        else:
            small = ch
        small = ndimage.grey_closing(small, size=(win, win))
        small = ndimage.gaussian_filter(small, sigma=win / 2.0, mode="nearest")
        if f > 1:  # back to full size by repeating each value f x f, the odd last row/column as the edge
            paper[: h2 * f, : w2 * f].reshape(h2, f, w2, f)[...] = small[:, None, :, None]
            paper[h2 * f :, : w2 * f] = paper[h2 * f - 1 : h2 * f, : w2 * f]
            paper[:, w2 * f :] = paper[:, w2 * f - 1 : w2 * f]
        else:
            paper[...] = small
        np.maximum(paper, ch, out=paper)  # the paper is never darker than what is on it
        np.subtract(paper, ch, out=ch)  # ch: the darkening
        np.maximum(paper, 0.05, out=paper)
        ch /= paper
        np.maximum(contrast, ch, out=contrast)
        del ch
    return contrast


def _threshold(contrast: np.ndarray) -> float:
    """Otsu's threshold of the contrast, above the paper's noise and an absolute floor (inf: no ink)."""
    flat = contrast.reshape(-1)
    if flat.size > 200_000:  # a regular subsample is plenty for the statistics
        flat = flat[:: flat.size // 200_000 + 1]
    med = float(np.median(flat))
    mad = float(np.median(np.abs(flat - med))) * 1.4826
    floor = max(_MIN_CONTRAST, med + _NOISE_MADS * mad)
    above = flat[flat > floor]
    if above.size == 0:
        return float("inf")
    from skimage.filters import threshold_otsu

    # Otsu over the whole image splits paper from strokes; the stroke boundary is then put at half the
    # strokes' typical darkness (where an anti-aliased edge covers half a pixel), unless Otsu is lower
    t_otsu = float(threshold_otsu(flat)) if np.ptp(flat) > 1e-6 else floor
    core = float(np.percentile(flat[flat > max(t_otsu, floor)], 90)) if (flat > max(t_otsu, floor)).any() else floor
    t = max(floor, min(t_otsu, 0.5 * core))
    if not (contrast > t).any():
        return float("inf")
    return t


def _check_size(p: Path, width: int, height: int, what: str) -> None:
    """Refuse a drawing whose declared size is empty or over :data:`MAX_DRAWING_SIDE`, before decoding it."""
    if not (1 <= width <= MAX_DRAWING_SIDE and 1 <= height <= MAX_DRAWING_SIDE):
        raise BadFileError(
            f"{p}: the {what} is {width}x{height} pixels; a drawing is 1 to {MAX_DRAWING_SIDE} pixels a side "
            "(the largest camera image); export it at the camera's size"
        )


def _read_raster(p: Path) -> np.ndarray:
    import struct
    import zlib

    from PIL import Image, ImageOps, UnidentifiedImageError

    broken = (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError, IndexError, TypeError,
              struct.error, zlib.error, Image.DecompressionBombError)  # what a damaged file raises inside Pillow
    try:
        with warnings.catch_warnings():  # Pillow's bomb warning: the size is checked here, before decoding
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(p)  # lazy: only the header is read here
    except Image.DecompressionBombError:  # the header declares over twice Pillow's limit
        raise BadFileError(
            f"{p}: the image declares over {2 * (Image.MAX_IMAGE_PIXELS or 0) / 1e6:.0f} million pixels; a drawing "
            f"is at most {MAX_DRAWING_SIDE} pixels a side (the largest camera image); export it at the camera's size"
        ) from None
    except broken as e:
        raise _unreadable(p, e) from None
    try:
        with im:
            _check_size(p, *im.size, what="image")
            im = ImageOps.exif_transpose(im)
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                arr = np.asarray(im, dtype=np.float64)
                scale = 65535.0 if float(arr.max(initial=0.0)) > 255.0 else 255.0
                arr = np.round(np.clip(arr / scale, 0.0, 1.0) * 255.0)
                im = Image.fromarray(arr.astype(np.uint8), "L")
            rgba = np.asarray(im.convert("RGBA"), dtype=np.uint8)
    except broken as e:
        raise _unreadable(p, e) from None
    return np.ascontiguousarray(rgba)


def _unreadable(p: Path, e: BaseException) -> BadFileError:
    msg = str(e).splitlines()[0][:200] if str(e) else type(e).__name__
    return BadFileError(f"{p}: cannot be read as an image ({msg}); export it again as PNG or JPEG")


def _rasterise_svg(p: Path, size: tuple[int, int] | None) -> np.ndarray:
    from drawover.io.drawing_svg import rasterise_svg  # checked as XML first, rasterised in a child process

    rgba = rasterise_svg(p, size)
    _check_size(p, rgba.shape[1], rgba.shape[0], what="rasterised SVG")
    if size is not None and (rgba.shape[1], rgba.shape[0]) != (int(size[0]), int(size[1])):
        rgba = _resize(rgba, size)  # resvg keeps the aspect ratio; stretch the rest
    return np.ascontiguousarray(rgba)


def _resize(rgba: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    from PIL import Image

    im = Image.fromarray(rgba, "RGBA").resize((int(size[0]), int(size[1])), Image.Resampling.LANCZOS)
    return np.asarray(im, dtype=np.uint8)
