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
ships it compiled, no system libraries), at their own size, or at the camera's with ``scale_to_camera``;
:mod:`drawover.io.drawing_svg` checks them as XML first (depth, size, entities, references outside the
file) and runs resvg in a child process with time and memory limits.

Hostile files are refused with one :class:`~drawover.errors.BadFileError` line: a raster's size is read
from its header and checked against :data:`MAX_DRAWING_SIDE` before any pixel is decoded (a 160 KB PNG
can decode to 13000 x 13000), and whatever a damaged PNG or JPEG makes Pillow raise becomes that line. The
ink is computed one channel and one band of rows at a time in float32, so the largest drawing (8192 x
8192) needs about 0.6 GB beyond its pixels.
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
#: Largest drawing side, pixels: the largest camera image (``drawover.shot.model.MAX_IMAGE_SIDE``).
MAX_DRAWING_SIDE = 8192
# what a .png/.jpg may hold (JPEG includes phone cameras' MPO); not every format Pillow knows (EPS runs Ghostscript)
_RASTER_FORMATS = ("PNG", "JPEG")
_BAND = 512  # rows per band of the full-size ink work (even: whole 2 x 2 blocks)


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

        # specks: 8-connected blobs of under _MIN_SPECK_PX pixels (int32 labels: half of skimage's int64)
        labels, _ = ndimage.label(mask, structure=np.ones((3, 3), bool), output=np.int32)
        small = np.bincount(labels.ravel()) < _MIN_SPECK_PX
        small[0] = False  # the background
        specks = small[labels]
        del labels
        if specks.any():
            keep = mask & ~specks
            # zero the specks and the faint halo around them
            ink[ndimage.binary_dilation(specks, np.ones((3, 3), bool)) & ~keep] = 0.0
    return ink, float(threshold)


def _channel(a: np.ndarray, c: int) -> np.ndarray:
    """Channel ``c`` of the rows ``a`` as float32 in [0, 1], composited over white when ``a`` has alpha."""
    ch = a[..., c].astype(np.float32)
    if a.dtype == np.uint8:
        ch *= np.float32(1.0 / 255.0)
    if a.shape[2] == 4:  # over white: ch * alpha + (1 - alpha) = (ch - 1) * alpha + 1, without temporaries
        alpha = a[..., 3].astype(np.float32)
        if a.dtype == np.uint8:
            alpha *= np.float32(1.0 / 255.0)
        ch -= 1.0
        ch *= alpha
        ch += 1.0
    return ch


def _paper(a: np.ndarray, c: int, f: int, win: int) -> np.ndarray:
    """Channel ``c``'s paper at ``1/f`` resolution: a closing (max then min) that removes the dark strokes,
    smoothed; the ``f x f`` block maximum is taken band by band. ``(H // f, W // f)`` float32."""
    from scipy import ndimage

    H, W = a.shape[:2]
    if f == 1:
        small = _channel(a, c)
    else:  # f == 2: the block maximum of four strided views (a reduce over axes (1, 3) is slower)
        h2, w2 = H // 2, W // 2
        small = np.empty((h2, w2), np.float32)
        for r0 in range(0, 2 * h2, _BAND):  # bands of rows bound the full-size temporaries
            e = _channel(a[r0 : min(r0 + _BAND, 2 * h2), : 2 * w2], c)
            s = small[r0 // 2 : r0 // 2 + len(e) // 2]
            np.maximum(e[0::2, 0::2], e[0::2, 1::2], out=s)
            np.maximum(s, e[1::2, 0::2], out=s)
            np.maximum(s, e[1::2, 1::2], out=s)
    small = ndimage.grey_closing(small, size=(win, win))
    return ndimage.gaussian_filter(small, sigma=win / 2.0, mode="nearest")


def _contrast(a: np.ndarray, background_px: int) -> np.ndarray:
    """The largest relative darkening of the paper over the channels, ``(H, W)`` float32.

    One channel at a time and the full-size work in bands of rows, so an 8192 x 8192 drawing needs the
    result, the quarter-size paper and a band (about two float32 images, 0.5 GB) beyond its pixels.
    """
    H, W = a.shape[:2]
    f = 2 if min(H, W) >= 64 else 1  # 2 or 1: _paper's block maximum assumes it
    win = max(3, int(round(background_px / f)) | 1)
    contrast = np.zeros((H, W), np.float32)
    cols = np.minimum(np.arange(W) // f, W // f - 1)  # full-size column -> paper column (odd last one: the edge)
    for c in range(3):  # three channels, each vectorised over the image
        small = _paper(a, c, f, win)
        for r0 in range(0, H, _BAND):
            r1 = min(r0 + _BAND, H)
            ch = _channel(a[r0:r1], c)
            paper = small[np.minimum(np.arange(r0, r1) // f, H // f - 1)][:, cols]  # back to full size
            np.maximum(paper, ch, out=paper)  # the paper is never darker than what is on it
            np.subtract(paper, ch, out=ch)  # ch: the darkening
            np.maximum(paper, 0.05, out=paper)
            ch /= paper
            np.maximum(contrast[r0:r1], ch, out=contrast[r0:r1])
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

    # what a damaged file makes Pillow raise
    broken = (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError, IndexError, TypeError,
              struct.error, zlib.error, Image.DecompressionBombError)  # fmt: skip
    try:
        with warnings.catch_warnings():  # Pillow's bomb warning: the size is checked here, before decoding
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(p, formats=_RASTER_FORMATS)  # lazy: only the header is read here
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
