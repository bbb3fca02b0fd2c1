"""Fuzz kind ``drawing``: mutated PNG, JPEG and SVG drawings read as the pipeline reads a draw-over.

Seeds: the real pen drawing of the shared assets (``drawing_animdrawings_char2/texture.png``) and small
drawings made here with Pillow (RGB, RGBA layer, grey, 16-bit, palette PNGs; colour and grey JPEGs) and
hand-written SVG. Mutations: truncations, byte flips, PNG chunk damage (bad CRC, lengths, zlib garbage,
declared sizes), JPEG frame sizes, and the hostile structures seen in issue 14: a PNG header declaring
60000x60000, a small PNG that decodes to 13000x13000, the documented maximum (an 8192x8192 drawing, which
must be accepted), SVGs nested thousands deep, declaring 100000 px or inches, with entity expansions,
external references (``/etc/passwd``, ``file:`` images, CSS ``url()``), many elements, huge filters and
stroke widths, gradients with many stops, chains of ``<use>``, masks, clip paths and patterns, and (rarely,
each costs the rasteriser's time limit) the runaways that pass every static check.

The target is :func:`drawover.io.drawing.load_drawing` with the camera's size and ``allow_empty=True``, as
``drawover fit`` and the editor's ink snapping call it. The camera is the seed's size unless the case
carries a ``camera`` side file (``b"WxH"``).
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Callable, Iterator
from functools import lru_cache
from pathlib import Path

import numpy as np

from benchmarks.fuzz import ASSETS, Case, Crash, flip_bytes, truncate

KIND = "drawing"
W, H = 256, 192  # the generated seeds' size (and the camera's)


def _strokes(size: tuple[int, int] = (W, H), mode: str = "RGB", ink=(20, 20, 20), paper=(255, 255, 255)):
    from PIL import Image, ImageDraw

    im = Image.new(mode, size, paper)
    d = ImageDraw.Draw(im)
    w, h = size
    d.ellipse((w * 0.2, h * 0.2, w * 0.8, h * 0.8), outline=ink, width=max(2, w // 100))
    d.line((w * 0.1, h * 0.1, w * 0.9, h * 0.9), fill=ink, width=max(2, w // 120))
    d.line((w * 0.1, h * 0.9, w * 0.9, h * 0.1), fill=ink, width=max(2, w // 120))
    return im


def _png(im, **kw) -> bytes:
    buf = io.BytesIO()
    im.save(buf, format="PNG", **kw)
    return buf.getvalue()


def _jpeg(im, **kw) -> bytes:
    buf = io.BytesIO()
    im.save(buf, format="JPEG", quality=85, **kw)
    return buf.getvalue()


SVG_SEED = f"""<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="{W}" height="{H}"
     viewBox="0 0 {W} {H}">
  <rect width="{W}" height="{H}" fill="white"/>
  <g id="lines" stroke="black" stroke-width="3" fill="none">
    <path d="M 30 30 C 80 10, 120 180, 220 160"/>
    <polyline points="20,170 60,120 100,150 140,90 180,120"/>
    <circle cx="128" cy="96" r="50"/>
  </g>
  <use href="#lines" transform="translate(4 2)" opacity="0.3"/>
</svg>
"""


@lru_cache(maxsize=1)
def seeds() -> tuple[tuple[str, bytes, str, tuple[int, int]], ...]:
    """(name, bytes, suffix, camera size) of each seed drawing."""
    from PIL import Image

    out = []
    tex = ASSETS / "drawing_animdrawings_char2" / "texture.png"
    if tex.is_file():
        out.append(("char2", tex.read_bytes(), ".png", Image.open(tex).size))
    rgb = _strokes()
    layer = _strokes(mode="RGBA", ink=(30, 60, 200, 255), paper=(255, 255, 255, 0))
    grey = rgb.convert("L")
    wide = Image.fromarray((np.asarray(grey, dtype=np.uint16) * 257).astype(np.uint16))
    out += [
        ("png-rgb", _png(rgb), ".png", (W, H)),
        ("png-rgba", _png(layer), ".png", (W, H)),
        ("png-grey", _png(grey), ".png", (W, H)),
        ("png-16bit", _png(wide), ".png", (W, H)),
        ("png-palette", _png(rgb.convert("P", palette=Image.Palette.ADAPTIVE, colors=16)), ".png", (W, H)),
        ("jpeg-rgb", _jpeg(rgb), ".jpg", (W, H)),
        ("jpeg-grey", _jpeg(grey, progressive=True), ".jpeg", (W, H)),
        ("svg", SVG_SEED.encode(), ".svg", (W, H)),
    ]
    return tuple(out)


# ----------------------------------------------------------------------------------------------------------------------
# byte-level mutations (any seed)




# ----------------------------------------------------------------------------------------------------------------------
# PNG chunks


def _chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    out, i = [], 8
    while i + 8 <= len(data):
        n, kind = struct.unpack(">I4s", data[i : i + 8])
        out.append((kind, data[i + 8 : i + 8 + n]))
        i += 12 + n
    return out


def _chunk(kind: bytes, body: bytes, crc: int | None = None) -> bytes:
    c = zlib.crc32(kind + body) if crc is None else crc
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", c & 0xFFFFFFFF)


def _assemble(chunks) -> bytes:
    return b"\x89PNG\r\n\x1a\n" + b"".join(_chunk(k, b) for k, b in chunks)


def _png_size(w: int, h: int, data: bytes) -> bytes:
    ch = _chunks(data)
    k, body = ch[0]
    return _assemble([(k, struct.pack(">II", w, h) + body[8:])] + ch[1:])


@lru_cache(maxsize=1)
def _text_bomb() -> bytes:
    return b"Comment\x00\x00" + zlib.compress(b"a" * (64 * 2**20), 9)


def _png_chunk(rng, data: bytes):
    ch = _chunks(data)
    op = str(rng.choice(("bad-crc", "no-iend", "idat-garbage", "idat-cut", "huge-length", "ihdr-depth",
                         "dup-ihdr", "ztxt-bomb", "size")))  # fmt: skip
    if op == "bad-crc":
        i = int(rng.integers(len(ch)))
        return f"png:{op}", b"\x89PNG\r\n\x1a\n" + b"".join(
            _chunk(k, b, crc=0xDEADBEEF if j == i else None) for j, (k, b) in enumerate(ch)
        )
    if op == "no-iend":
        return f"png:{op}", _assemble([c for c in ch if c[0] != b"IEND"])
    if op == "idat-garbage":
        return f"png:{op}", _assemble([(k, rng.bytes(len(b)) if k == b"IDAT" else b) for k, b in ch])
    if op == "idat-cut":
        return f"png:{op}", _assemble([(k, b[: len(b) // 3] if k == b"IDAT" else b) for k, b in ch])
    if op == "huge-length":
        return f"png:{op}", data[:33] + struct.pack(">I", 0x7FFFFFF0) + b"IDAT" + data[41:]
    if op == "ihdr-depth":
        k, body = ch[0]
        depth, colour = (int(x) for x in rng.integers(0, 256, 2))
        return f"png:{op}={depth},{colour}", _assemble([(k, body[:8] + bytes([depth, colour]) + body[10:])] + ch[1:])
    if op == "dup-ihdr":
        return f"png:{op}", _assemble(ch[:1] + ch)
    if op == "ztxt-bomb":
        return f"png:{op}", _assemble(ch[:1] + [(b"zTXt", _text_bomb())] + ch[1:])
    w, h = (int(x) for x in rng.choice([0, 1, 8193, 60000, 2**31 - 1, 2**32 - 1], 2))
    return f"png:size={w}x{h}", _png_size(w, h, data)


def _jpeg_sof(rng, data: bytes):
    i = max(data.find(b"\xff\xc0"), data.find(b"\xff\xc2"))
    w, h = (int(x) for x in rng.choice([0, 1, 8193, 65500, 65535], 2))
    return f"jpeg:size={w}x{h}", data[: i + 5] + struct.pack(">HH", h, w) + data[i + 9 :]


# ----------------------------------------------------------------------------------------------------------------------
# hostile structures (whole files)


@lru_cache(maxsize=1)
def _bomb_13000() -> bytes:
    from PIL import Image

    return _png(Image.new("1", (13000, 13000), 1), optimize=True)


@lru_cache(maxsize=1)
def _max_drawing() -> bytes:
    return _png(_strokes((8192, 8192), mode="L", ink=0, paper=255), compress_level=9)


def _raster_bomb(rng):
    op = str(rng.choice(("header-60000", "decodes-13000", "max-8192", "header-8192x1"), p=(0.4, 0.2, 0.1, 0.3)))
    if op == "header-60000":
        return Case("png:header-60000", _png_size(60000, 60000, _png(_strokes())), ".png")
    if op == "decodes-13000":
        return Case("png:decodes-13000", _bomb_13000(), ".png", (("camera", b"13000x13000"),))
    if op == "max-8192":
        return Case("png:max-8192", _max_drawing(), ".png", (("camera", b"8192x8192"),))
    return Case("png:header-8192x1", _png_size(8192, 1, _png(_strokes())), ".png", (("camera", b"8192x1"),))


def _svg(body: str, size: str = f'width="{W}" height="{H}"', head: str = "") -> bytes:
    return (f'<?xml version="1.0"?>{head}\n<svg xmlns="http://www.w3.org/2000/svg" '
            f'xmlns:xlink="http://www.w3.org/1999/xlink" {size}>\n{body}\n</svg>\n').encode()  # fmt: skip


_STROKE = '<path d="M 10 10 L 200 150" stroke="black" stroke-width="3"/>'


SVG_BOMBS = ("deep-g", "deep-svg", "deep-mixed", "size", "entities", "external-entity", "image-file", "image-passwd",
             "use-external", "css-url", "many", "use-chain", "blur", "stroke", "stops", "data-image", "data-bomb",
             "malformed", "pattern-nest", "reference-chain")  # fmt: skip
#: Structures that pass every static check and make resvg itself crash or run for minutes (found by fuzzing
#: resvg directly): each costs the rasteriser's time limit, so they are drawn rarely.
SVG_RUNAWAYS = ("turbulence", "use-fan", "pattern-fan", "dashed-wide-stroke")


def _svg_bomb(rng, ops: tuple[str, ...] | None = None):
    if ops is None:
        ops = SVG_RUNAWAYS if rng.random() < 0.04 else SVG_BOMBS
    op = str(rng.choice(ops))
    if op == "turbulence":
        flt = '<filter id="f"><feTurbulence baseFrequency="0.01" numOctaves="1000000"/></filter>'
        return "svg:turbulence", _svg(f"<defs>{flt}</defs><rect width='{W}' height='{H}' filter='url(#f)'/>")
    if op == "use-fan":  # 10^5 copies: under resvg's node limit, minutes to draw
        defs = (
            '<g id="l0">'
            + _STROKE
            + "</g>"
            + "".join(f'<g id="l{i + 1}">' + f'<use href="#l{i}"/>' * 10 + "</g>" for i in range(5))
        )
        return "svg:use-fan", _svg(f"<defs>{defs}</defs><use href='#l5'/>")
    if op == "pattern-fan":  # each pattern filled twice with the next: 2^60 tiles
        pats = "".join(
            f'<pattern id="p{i}" width="10" height="10" patternUnits="userSpaceOnUse"><rect width="5" height="5" '
            f'fill="url(#p{i + 1})"/><rect x="5" width="5" height="5" fill="url(#p{i + 1})"/></pattern>'
            for i in range(60)
        )
        return "svg:pattern-fan", _svg(f"<defs>{pats}</defs><rect width='{W}' height='{H}' fill='url(#p0)'/>")
    if op == "dashed-wide-stroke":
        return "svg:dashed-wide-stroke", _svg(
            '<path d="M 10 10 L 200 150" stroke="black" stroke-width="1e6" stroke-dasharray="0.001"/>'
        )
    if op == "reference-chain":  # masks or clip paths each using the next: resvg recurses (and crashed at 1000)
        n = int(rng.choice((100, 1000, 3000)))
        kind = str(rng.choice(("mask", "clipPath", "pattern")))
        if kind == "mask":
            defs = "".join(f'<mask id="m{i}"><rect width="99" height="99" fill="white" mask="url(#m{i + 1})"/></mask>'
                           for i in range(n))  # fmt: skip
            use = f"<rect width='{W}' height='{H}' mask='url(#m0)'/>"
        elif kind == "clipPath":
            defs = "".join(f'<clipPath id="c{i}" clip-path="url(#c{i + 1})"><rect width="99" height="99"/></clipPath>'
                           for i in range(n))  # fmt: skip
            use = f"<rect width='{W}' height='{H}' clip-path='url(#c0)'/>"
        else:
            defs = "".join(f'<pattern id="p{i}" width="1" height="1" patternUnits="userSpaceOnUse">'
                           f'<rect width="1" height="1" fill="url(#p{i + 1})"/></pattern>'
                           for i in range(n))  # fmt: skip
            use = f"<rect width='{W}' height='{H}' fill='url(#p0)'/>"
        return f"svg:{kind}-chain×{n}", _svg(f"<defs>{defs}</defs>{use}")
    if op == "data-bomb":  # an embedded PNG whose header declares 60000 x 60000
        from base64 import b64encode

        uri = "data:image/png;base64," + b64encode(_png_size(60000, 60000, _png(_strokes((8, 8))))).decode()
        return "svg:data-bomb", _svg(f'<image href="{uri}" width="{W}" height="{H}"/>')
    if op in ("deep-g", "deep-svg", "deep-mixed"):
        n = int(rng.choice((80, 1000, 20000)))
        tags = {"deep-g": ["g"], "deep-svg": ["svg"], "deep-mixed": ["g", "a", "svg", "switch"]}[op]
        opens = "".join(f"<{tags[i % len(tags)]}>" for i in range(n))
        closes = "".join(f"</{tags[i % len(tags)]}>" for i in reversed(range(n)))
        return f"svg:{op}×{n}", _svg(opens + _STROKE + closes)
    if op == "size":
        v = str(rng.choice(("100000", "100000in", "1e6", "8193", "9000px", "300in", "1e400", "-5", "nan", "100%")))
        form = str(rng.choice(("wh", "viewbox")))
        size = f'width="{v}" height="{v}"' if form == "wh" else f'viewBox="0 0 {v} {v}"'
        return f"svg:{form}={v}", _svg(_STROKE, size)
    if op == "entities":
        ents = '<!ENTITY a "aaaaaaaaaa">' + "".join(
            f'<!ENTITY {chr(98 + i)} "{("&" + chr(97 + i) + ";") * 10}">' for i in range(9)
        )
        return "svg:billion-laughs", _svg("<text x='0' y='20'>&j;</text>", head=f"<!DOCTYPE svg [{ents}]>")
    if op == "external-entity":
        head = '<!DOCTYPE svg [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
        return "svg:external-entity", _svg("<text x='0' y='20'>&x;</text>" + _STROKE, head=head)
    if op == "image-file":
        return "svg:image-file", _svg(f'<image href="file:///etc/hostname" width="{W}" height="{H}"/>' + _STROKE)
    if op == "image-passwd":
        return "svg:image-relative", _svg('<image xlink:href="../../../../etc/passwd" width="10" height="10"/>')
    if op == "use-external":
        return "svg:use-external", _svg('<use href="other.svg#lines"/>' + _STROKE)
    if op == "css-url":
        css = "<style>path { fill: url(/etc/passwd#x); } rect { filter: url('http://example.com/f#f') }</style>"
        return "svg:css-url", _svg(css + _STROKE + '<rect width="9" height="9"/>')
    if op == "many":
        n = int(rng.choice((1000, 250000)))
        return f"svg:many×{n}", _svg("<g/>" * n + _STROKE)
    if op == "use-chain":  # each level uses the previous one ten times: 10^k copies
        k = int(rng.choice((3, 9)))
        defs = (
            '<g id="l0">'
            + _STROKE
            + "</g>"
            + "".join(f'<g id="l{i + 1}">' + f'<use href="#l{i}"/>' * 10 + "</g>" for i in range(k))
        )
        return f"svg:use-chain×{k}", _svg(f"<defs>{defs}</defs><use href='#l{k}'/>")
    if op == "blur":
        v = str(rng.choice(("1e6", "5000", "1e30")))
        flt = f'<filter id="f" x="-1e6" y="-1e6" width="2e6" height="2e6"><feGaussianBlur stdDeviation="{v}"/></filter>'
        return f"svg:blur={v}", _svg(f"<defs>{flt}</defs><g filter='url(#f)'>{_STROKE}</g>")
    if op == "stroke":
        v = str(rng.choice(("1e9", "1e30", "1e300")))
        return f"svg:stroke={v}", _svg(f'<path d="M 10 10 L 200 150" stroke="black" stroke-width="{v}"/>')
    if op == "stops":
        n = int(rng.choice((1000, 100000)))
        stops = "".join(f'<stop offset="{i / n:.6f}" stop-color="#{i % 256:02x}0000"/>' for i in range(n))
        grad = f'<linearGradient id="g">{stops}</linearGradient>'
        return f"svg:stops×{n}", _svg(f'<defs>{grad}</defs><rect width="{W}" height="{H}" fill="url(#g)"/>' + _STROKE)
    if op == "data-image":
        from base64 import b64encode

        uri = "data:image/png;base64," + b64encode(_png(_strokes((64, 48)))).decode()
        return "svg:data-image", _svg(f'<image href="{uri}" width="{W}" height="{H}"/>')
    if op == "pattern-nest":
        pats = "".join(
            f'<pattern id="p{i}" width="1" height="1" patternUnits="userSpaceOnUse">'
            f'<rect width="1" height="1" fill="url(#p{i + 1})"/></pattern>'
            for i in range(200)
        )
        return "svg:pattern-nest", _svg(f"<defs>{pats}</defs><rect width='{W}' height='{H}' fill='url(#p0)'/>")
    return "svg:malformed", _svg("<g><path d='M 0 0 L 10 10'</g><<>>&nope;")


MUTATIONS: tuple[tuple[float, str], ...] = (
    (4, "truncate"), (5, "flip"), (2, "png-chunk"), (0.7, "jpeg-sof"), (0.6, "raster-bomb"), (3, "svg-bomb"),
)  # fmt: skip
_BYTES: dict[str, Callable] = {"truncate": truncate, "flip": flip_bytes}


def cases(rng: np.random.Generator, n: int) -> Iterator[Case]:
    """``n`` mutated drawings (reproducible from ``rng``)."""
    src = seeds()
    weights = np.array([w for w, _ in MUTATIONS])
    pngs = [s for s in src if s[2] == ".png"]
    jpegs = [s for s in src if s[2] != ".png" and s[2] != ".svg"]
    for _ in range(n):
        op = MUTATIONS[int(rng.choice(len(MUTATIONS), p=weights / weights.sum()))][1]
        if op == "raster-bomb":
            yield _raster_bomb(rng)
            continue
        if op == "svg-bomb":
            label, data = _svg_bomb(rng)
            yield Case(label, data, ".svg")
            continue
        pool = pngs if op == "png-chunk" else jpegs if op == "jpeg-sof" else src
        name, data, suffix, size = pool[int(rng.integers(len(pool)))]
        fn = _BYTES.get(op) or (_png_chunk if op == "png-chunk" else _jpeg_sof)
        label, out = fn(rng, data)
        yield Case(f"{name}:{label}", out, suffix, (("camera", b"%dx%d" % size),))


def target(case: Case, folder: Path) -> None:
    """Read the drawing at the camera's size, as ``drawover fit`` and the editor do."""
    from drawover.io.drawing import load_drawing

    path = case.write(folder)
    extra = dict(case.extra)
    w, h = (int(v) for v in extra.get("camera", b"%dx%d" % (W, H)).split(b"x"))
    d = load_drawing(path, (w, h), allow_empty=True)
    if d.rgba.shape != (h, w, 4) or d.ink.shape != (h, w) or not np.isfinite(d.ink).all():
        raise Crash(f"accepted, but the drawing is {d.rgba.shape} with ink {d.ink.shape} for a {w}x{h} camera")
