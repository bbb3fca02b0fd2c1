"""SVG drawings: checked as XML before the rasteriser sees them, then rasterised in a separate process.

An SVG is a program as much as a picture. Before `resvg <https://github.com/linebender/resvg>`_ runs,
:func:`check_svg` parses the file with the standard library's expat parser (no entity expansion, no
external DTD) and refuses, with one :class:`~drawover.errors.BadFileError` line:

- a file over :data:`MAX_SVG_BYTES`, nesting deeper than :data:`MAX_SVG_DEPTH` elements (resvg recurses
  and overflows its stack past a few hundred) or more than :data:`MAX_SVG_ELEMENTS` elements;
- a declared size (``width``/``height``, in any unit, or the ``viewBox`` they default to) over
  :data:`~drawover.io.drawing.MAX_DRAWING_SIDE` pixels a side, or of no size;
- entity declarations (``<!ENTITY``: the "billion laughs" expansion, and external entities that read files);
- any reference that is not a fragment (``#id``) or a ``data:`` URI of a PNG, JPEG, GIF or WebP no larger
  than the limit: ``href``/``xlink:href`` of ``<image>``, ``<use>``, gradients, patterns or filters, and
  CSS ``url()``/``@import``, so a drawing cannot make drawover read ``/etc/passwd`` or a private image
  beside it; ``<a>`` links are never followed and stay allowed.

A file that passes can still make resvg work for minutes or crash (a chain of a thousand patterns or masks
referring to the next, ``numOctaves="1000000"``, a dashed stroke a million pixels wide), so
:func:`rasterise_svg` runs resvg in a child process with a time limit (:data:`SVG_TIMEOUT_S`) and an
address-space limit (:data:`SVG_MEMORY_BYTES`); a crash, a timeout or running out of memory there is a
clean refusal here.
"""

from __future__ import annotations

import base64
import binascii
import io
import re
import subprocess
import sys
from pathlib import Path
from xml.parsers import expat

import numpy as np

from drawover.errors import BadFileError

__all__ = ["MAX_SVG_BYTES", "MAX_SVG_DEPTH", "MAX_SVG_ELEMENTS", "SVG_MEMORY_BYTES", "SVG_TIMEOUT_S",
           "check_svg", "rasterise_svg"]  # fmt: skip

#: Largest SVG file read.
MAX_SVG_BYTES = 64 * 2**20
#: Deepest element nesting (drawing apps write a few levels of groups and layers).
MAX_SVG_DEPTH = 64
#: Most elements in one drawing.
MAX_SVG_ELEMENTS = 200_000
#: Seconds the rasteriser may take (an 8192 x 8192 drawing takes a second or two).
SVG_TIMEOUT_S = 20.0
#: Address space of the rasteriser's process (an 8192 x 8192 canvas is 256 MiB; filters copy it).
SVG_MEMORY_BYTES = 3 * 2**30

_SVG_NS = "http://www.w3.org/2000/svg"
_PX_PER_UNIT = {"": 1.0, "px": 1.0, "in": 96.0, "cm": 96.0 / 2.54, "mm": 96.0 / 25.4, "pt": 96.0 / 72.0,
                "pc": 16.0, "em": 16.0, "ex": 8.0, "q": 96.0 / 101.6}  # fmt: skip
_LENGTH_RE = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*([a-zA-Z]*|%)\s*")
_URL_RE = re.compile(r"url\(\s*(['\"]?)(.*?)\1\s*\)", re.IGNORECASE | re.DOTALL)
_RASTER_DATA = ("image/png", "image/jpeg", "image/jpg", "image/gif", "image/webp")
_EMBED_FIX = "embed images as data: URIs (PNG or JPEG) and refer to other elements only by '#id'"


class _Refused(Exception):
    """Raised inside an expat handler; carries the problem and the fix."""

    def __init__(self, problem: str, fix: str) -> None:
        super().__init__(problem)
        self.problem, self.fix = problem, fix


def _length(text: str | None, reference: float) -> float | None:
    """Pixels of an SVG length (``"12.5mm"``, ``"100%"`` of ``reference``); None when absent or unreadable."""
    if text is None:
        return None
    m = _LENGTH_RE.fullmatch(text)
    if m is None:
        return None
    value, unit = float(m.group(1)), m.group(2).lower()
    if unit == "%":
        return value / 100.0 * reference
    return value * _PX_PER_UNIT[unit] if unit in _PX_PER_UNIT else None


def _declared_size(attrs: dict[str, str]) -> tuple[float, float]:
    """The root ``<svg>``'s size in pixels as resvg computes it: width/height, else the viewBox, else 100."""
    vb_w = vb_h = 100.0
    if "viewBox" in attrs:
        parts = re.split(r"[\s,]+", attrs["viewBox"].strip())
        try:
            nums = [float(v) for v in parts]
        except ValueError:
            nums = []
        if len(nums) != 4 or not all(np.isfinite(nums)):
            raise _Refused(f"the root <svg> has a viewBox {attrs['viewBox'][:60]!r} that is not four numbers",
                           "save it again as plain SVG")  # fmt: skip
        vb_w, vb_h = nums[2], nums[3]
    w = _length(attrs.get("width"), vb_w)
    h = _length(attrs.get("height"), vb_h)
    return (vb_w if w is None else w), (vb_h if h is None else h)


def _check_size(width: float, height: float) -> None:
    from drawover.io.drawing import MAX_DRAWING_SIDE

    if not (np.isfinite(width) and np.isfinite(height) and 0 < width and 0 < height):
        raise _Refused(f"the root <svg> declares a size of {width:g}x{height:g} pixels",
                       "give it a positive width and height (or viewBox)")  # fmt: skip
    if max(width, height) > MAX_DRAWING_SIDE + 0.5:  # resvg rounds the size to whole pixels
        raise _Refused(
            f"the root <svg> declares {width:.6g}x{height:.6g} pixels; a drawing is at most {MAX_DRAWING_SIDE} "
            "pixels a side (the largest camera image)",
            "set its width and height (or viewBox) to the camera's size",
        )


def _check_data_uri(uri: str) -> None:
    """A ``data:`` image: a PNG/JPEG/GIF/WebP whose header declares at most the largest drawing."""
    from PIL import Image

    from drawover.io.drawing import MAX_DRAWING_SIDE

    head, _, payload = uri[5:].partition(",")
    kind = head.split(";")[0].strip().lower()
    if kind not in _RASTER_DATA:
        raise _Refused(f"it embeds a data: URI of type {kind or '(none)'!r}", _EMBED_FIX)
    try:
        raw = base64.b64decode(re.sub(r"\s+", "", payload), validate=True) if ";base64" in head.lower() else b""
        with Image.open(io.BytesIO(raw)) as im:
            w, h = im.size
    except Image.DecompressionBombError:
        raise _Refused(f"it embeds an image of over {2 * (Image.MAX_IMAGE_PIXELS or 0) / 1e6:.0f} million pixels; "
                       f"at most {MAX_DRAWING_SIDE} a side", "embed a smaller one") from None  # fmt: skip
    except (binascii.Error, ValueError, OSError, SyntaxError):
        raise _Refused("it embeds an image that cannot be read (not base64 PNG, JPEG, GIF or WebP)",
                       _EMBED_FIX) from None  # fmt: skip
    if not (1 <= w <= MAX_DRAWING_SIDE and 1 <= h <= MAX_DRAWING_SIDE):
        raise _Refused(f"it embeds a {w}x{h} pixel image; at most {MAX_DRAWING_SIDE} a side", "embed a smaller one")


def _check_reference(where: str, target: str) -> None:
    t = target.strip()
    if t.startswith("#"):
        return
    if t[:5].lower() == "data:":
        _check_data_uri(t)
        return
    raise _Refused(f"{where} refers to {t[:80]!r}, outside the drawing; only '#id' and data: URIs are read",
                   _EMBED_FIX)  # fmt: skip


def _check_css(where: str, text: str) -> None:
    if re.search(r"@import", text, re.IGNORECASE):
        raise _Refused(f"{where} has a CSS @import", _EMBED_FIX)
    for m in _URL_RE.finditer(text):
        _check_reference(where, m.group(2))


class _Checker:
    """Expat handlers that count, measure and refuse as the document streams by."""

    def __init__(self) -> None:
        self.depth = 0
        self.elements = 0
        self.size: tuple[float, float] | None = None
        self.in_style = 0

    def start(self, name: str, attrs: dict[str, str]) -> None:
        ns, _, local = name.rpartition(" ")
        self.depth += 1
        self.elements += 1
        if self.depth > MAX_SVG_DEPTH:
            raise _Refused(f"elements are nested more than {MAX_SVG_DEPTH} deep",
                           "flatten the groups (fewer nested layers)")  # fmt: skip
        if self.elements > MAX_SVG_ELEMENTS:
            raise _Refused(f"it has more than {MAX_SVG_ELEMENTS} elements", "simplify the drawing or export a PNG")
        if self.elements == 1:
            if local != "svg" or ns not in ("", _SVG_NS):
                raise _Refused(f"the root element is <{local}>, not <svg>", "give an SVG drawing")
            plain = {k.rpartition(" ")[2]: v for k, v in attrs.items()}
            self.size = _declared_size(plain)
            _check_size(*self.size)
        if local == "style":
            self.in_style += 1
        for key, value in attrs.items():
            attr = key.rpartition(" ")[2]
            if attr == "href" and local != "a":  # <a> links are never followed
                _check_reference(f"<{local} {attr}>", value)
            elif "url(" in value.lower() or attr == "style":
                _check_css(f"<{local} {attr}>", value)

    def end(self, name: str) -> None:
        self.depth -= 1
        if name.rpartition(" ")[2] == "style":
            self.in_style -= 1

    def text(self, data: str) -> None:
        if self.in_style:
            _check_css("<style>", data)

    def entity(self, name, *_args) -> None:
        raise _Refused(f"it declares the entity {name!r} (<!ENTITY>)",
                       "save it again as plain SVG, without a DOCTYPE that defines entities")  # fmt: skip

    def instruction(self, target: str, data: str) -> None:
        if target.lower() == "xml-stylesheet":
            raise _Refused("it links an external style sheet (<?xml-stylesheet?>)", _EMBED_FIX)

    def external(self, *_args) -> int:
        raise _Refused("it refers to an external entity", _EMBED_FIX)


def _read(p: Path) -> bytes:
    try:
        n = p.stat().st_size
        if n > MAX_SVG_BYTES:
            raise BadFileError(f"{p}: the SVG is {n / 2**20:.0f} MiB, over {MAX_SVG_BYTES // 2**20} MiB; "
                               "simplify the drawing or export it as PNG")  # fmt: skip
        return p.read_bytes()
    except OSError as e:
        raise BadFileError(f"{p}: cannot read the drawing ({e.strerror or e}); check the path") from None


def check_svg(p: Path, data: bytes | None = None) -> tuple[float, float]:
    """Check an SVG file (see the module notes); returns its declared size in pixels.

    Parameters
    ----------
    p : pathlib.Path
        The file, read unless ``data`` is given (then only named in messages).
    data : bytes, optional
        Its content.

    Raises
    ------
    BadFileError
        The file is missing, too large, not well-formed XML, or refused; the message says why and what to do.
    """
    data = _read(p) if data is None else data
    c = _Checker()
    parser = expat.ParserCreate(namespace_separator=" ")
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    parser.StartElementHandler = c.start
    parser.EndElementHandler = c.end
    parser.CharacterDataHandler = c.text
    parser.EntityDeclHandler = c.entity
    parser.UnparsedEntityDeclHandler = c.entity
    parser.ProcessingInstructionHandler = c.instruction
    parser.ExternalEntityRefHandler = c.external
    try:
        parser.Parse(data, True)
    except _Refused as e:
        raise BadFileError(f"{p}: SVG refused: {e.problem}; {e.fix}") from None
    except expat.ExpatError as e:
        raise BadFileError(f"{p}: not a well-formed SVG (line {e.lineno}, column {e.offset}: "
                           f"{expat.ErrorString(e.code)}); save it again as plain SVG") from None  # fmt: skip
    except RecursionError:  # expat itself is iterative; a handler is not expected to recurse
        raise BadFileError(f"{p}: SVG refused: nested too deeply; flatten the groups") from None
    except LookupError as e:  # an XML declaration naming an encoding Python does not know
        raise BadFileError(f"{p}: not a readable SVG ({e}); save it again as UTF-8 SVG") from None
    if c.size is None:
        raise BadFileError(f"{p}: the SVG has no <svg> element; save it again as plain SVG")
    return c.size


# The child process: resvg on the SVG text from stdin, the PNG on stdout. Limits are set first, so a runaway allocation
# fails there (an abort) instead of taking this process or the machine with it, and a runaway computation ends
# even when the parent was killed before its timeout.
_CHILD = """
import sys
try:
    import resource
    lim, cpu = int(sys.argv[3]), int(sys.argv[4])
    resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu))  # ends it even if its parent is gone
except (ImportError, ValueError, OSError):
    pass
import resvg_py
kw = {"width": int(sys.argv[1]), "height": int(sys.argv[2])} if sys.argv[1] != "-" else {}
try:
    png = resvg_py.svg_to_bytes(svg_string=sys.stdin.buffer.read().decode("utf-8"), **kw)
except BaseException as e:
    sys.stderr.write(str(e).splitlines()[0][:300] if str(e) else type(e).__name__)
    sys.exit(3)
sys.stdout.buffer.write(bytes(png))
"""


def rasterise_svg(p: Path, size: tuple[int, int] | None) -> np.ndarray:
    """Check an SVG (:func:`check_svg`) and rasterise it with resvg in a child process.

    Parameters
    ----------
    p : pathlib.Path
    size : (W, H) or None
        Rasterise at this size (resvg keeps the aspect ratio; the caller stretches the rest); None: the
        drawing's own size.

    Returns
    -------
    (H, W, 4) uint8
        Straight alpha.

    Raises
    ------
    BadFileError
        Refused by :func:`check_svg`, or resvg failed, crashed, ran out of time or memory.
    """
    from PIL import Image

    data = _read(p)
    check_svg(p, data)
    try:  # the text checked is the text rendered (not the path: no second read, no .svgz decompression)
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadFileError(f"{p}: the SVG is not UTF-8 text (byte {e.start}); save it again as UTF-8") from None
    args = [str(int(size[0])), str(int(size[1]))] if size is not None else ["-", "-"]
    cmd = [sys.executable, "-I", "-c", _CHILD, *args, str(SVG_MEMORY_BYTES), str(int(SVG_TIMEOUT_S) + 5)]
    fix = "simplify the drawing (fewer nested references, patterns, masks and filters) or export it as PNG"
    try:
        run = subprocess.run(cmd, input=text.encode("utf-8"), capture_output=True, timeout=SVG_TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        raise BadFileError(f"{p}: rasterising the SVG took more than {SVG_TIMEOUT_S:g} s; {fix}") from None
    if run.returncode != 0:
        why = run.stderr.decode(errors="replace").strip().splitlines()
        if run.returncode == 3 and why:
            problem = f"the SVG renderer refused it ({why[-1][:200]})"
        elif run.returncode < 0:
            problem = f"the SVG renderer crashed on it (signal {-run.returncode}) or ran out of memory"
        else:
            problem = f"the SVG renderer failed on it (exit {run.returncode}, probably out of memory)"
        raise BadFileError(f"{p}: {problem}; {fix}")
    from drawover.io.drawing import MAX_DRAWING_SIDE

    try:
        with Image.open(io.BytesIO(run.stdout)) as im:
            if max(im.size) > MAX_DRAWING_SIDE + 1:  # the declared size was checked; resvg rounds it
                raise BadFileError(f"{p}: the SVG rasterised to {im.size[0]}x{im.size[1]} pixels; {fix}")
            rgba = np.asarray(im.convert("RGBA"), dtype=np.uint8)
    except (OSError, ValueError, SyntaxError) as e:
        raise BadFileError(f"{p}: the SVG renderer gave no image ({e}); {fix}") from None
    return np.ascontiguousarray(rgba)
