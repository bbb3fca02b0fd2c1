"""Ink from drawings: synthetic draw-overs with known stroke masks, in every form an animator hands over."""

import numpy as np
import pytest
from PIL import Image

from drawover.errors import BadFileError, BadShotError
from drawover.io.drawing import EmptyDrawingError, load_drawing
from drawover.view.lines import draw_lines

H, W = 240, 320


def _strokes():
    """A closed wavy loop and two crossing lines, as (S, 2, 2) segments in pixels."""
    t = np.linspace(0.0, 2.0 * np.pi, 160)
    loop = np.stack([160 + 100 * np.cos(t), 120 + 70 * np.sin(t) * (1 + 0.2 * np.cos(3 * t))], axis=1)
    seg = np.stack([loop[:-1], loop[1:]], axis=1)
    extra = np.array([[[30.0, 30.0], [290.0, 210.0]], [[60.0, 200.0], [250.0, 40.0]]])
    return np.concatenate([seg, extra])


def _coverage(width):
    return draw_lines(_strokes(), (H, W), width).astype(np.float64)


def _iou(drawing, cov):
    true = cov >= 0.5
    m = drawing.ink >= 0.5
    return (m & true).sum() / (m | true).sum()


def _save(path, rgb_or_rgba, **kw):
    a = np.clip(np.round(np.asarray(rgb_or_rgba) * 255.0), 0, 255).astype(np.uint8)
    Image.fromarray(a).save(path, **kw)
    return path


@pytest.mark.parametrize("width", [2.5, 5.0])
def test_black_ink_on_white_png(tmp_path, width):
    cov = _coverage(width)
    p = _save(tmp_path / "d.png", np.repeat(1.0 - 0.92 * cov[..., None], 3, axis=2))
    d = load_drawing(p, (W, H))
    assert d.ink.dtype == np.float32 and d.ink.shape == (H, W) and 0.0 <= d.ink.min() and d.ink.max() <= 1.0
    assert d.rgba.shape == (H, W, 4) and d.size == (W, H)
    assert _iou(d, cov) >= 0.9
    # the skeleton is thin and lies on the strokes
    assert d.skeleton.any() and np.all(d.mask[d.skeleton])
    assert d.skeleton.sum() < 0.7 * d.mask.sum()


@pytest.mark.parametrize("colour", [(0.1, 0.3, 0.85), (0.85, 0.15, 0.1), (0.95, 0.75, 0.05)])
def test_strokes_on_transparency(tmp_path, colour):
    cov = _coverage(3.0)
    rgba = np.zeros((H, W, 4))
    rgba[..., :3] = colour  # the layer's colour under transparent pixels is whatever the app left there
    rgba[..., 3] = cov
    d = load_drawing(_save(tmp_path / "layer.png", rgba), (W, H))
    assert _iou(d, cov) >= 0.9


@pytest.mark.parametrize("colour", [(0.85, 0.1, 0.1), (0.1, 0.55, 0.2), (0.95, 0.8, 0.1)])
def test_coloured_ink_on_white(tmp_path, colour):
    cov = _coverage(3.0)[..., None]
    rgb = (1.0 - cov) + cov * np.asarray(colour)
    d = load_drawing(_save(tmp_path / "c.png", rgb), (W, H))
    assert _iou(d, cov[..., 0]) >= 0.9


def test_grey_paper_scan_with_uneven_light_and_noise(tmp_path):
    rng = np.random.default_rng(3)
    cov = _coverage(3.5)[..., None]
    yy, xx = np.mgrid[0:H, 0:W]
    light = (0.5 + 0.35 * xx / W + 0.12 * np.sin(yy / 40.0))[..., None]  # a lamp off to one side
    paper = light * np.array([0.97, 0.95, 0.88])  # warm grey paper
    rgb = paper * (1.0 - 0.7 * cov) + rng.normal(0.0, 0.02, (H, W, 3))
    d = load_drawing(_save(tmp_path / "scan.jpg", rgb, quality=92), (W, H))
    assert _iou(d, cov[..., 0]) >= 0.9


def test_svg_drawing(tmp_path):
    width = 3.0
    t = np.linspace(0.0, 2.0 * np.pi, 160)
    loop = np.stack([160 + 100 * np.cos(t), 120 + 70 * np.sin(t) * (1 + 0.2 * np.cos(3 * t))], axis=1)
    pts = " ".join(f"{x:.3f},{y:.3f}" for x, y in loop)
    svg = (f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}">'
           f'<polyline points="{pts}" fill="none" stroke="#203080" stroke-width="{width}" stroke-linecap="round"/>'
           f'<line x1="30" y1="30" x2="290" y2="210" stroke="black" stroke-width="{width}" stroke-linecap="round"/>'
           f'<line x1="60" y1="200" x2="250" y2="40" stroke="black" stroke-width="{width}" stroke-linecap="round"/>'
           "</svg>")  # fmt: skip
    p = tmp_path / "d.svg"
    p.write_text(svg)
    d = load_drawing(p, (W, H))
    assert d.rgba.shape == (H, W, 4) and _iou(d, _coverage(width)) >= 0.9
    # an SVG at another size is refused, or rasterised at the camera's size when asked
    with pytest.raises(BadShotError, match=r"d\.svg.*320x240.*640x480"):
        load_drawing(p, (640, 480))
    assert load_drawing(p, (640, 480), scale_to_camera=True).shape == (480, 640)


def test_size_mismatch_names_the_file_and_both_sizes(tmp_path):
    cov = _coverage(3.0)
    p = _save(tmp_path / "small.png", np.repeat(1.0 - cov[..., None], 3, axis=2))
    with pytest.raises(BadShotError) as e:
        load_drawing(p, (640, 480))
    msg = str(e.value)
    assert "small.png" in msg and "320x240" in msg and "640x480" in msg
    d = load_drawing(p, (640, 480), scale_to_camera=True)
    assert d.shape == (480, 640) and d.source_size == (W, H) and d.mask.any()


@pytest.mark.parametrize("kind", ["white", "grey_noisy_paper", "transparent"])
def test_empty_drawing_is_a_clear_error(tmp_path, kind):
    rng = np.random.default_rng(0)
    if kind == "white":
        img = np.ones((H, W, 3))
    elif kind == "transparent":
        img = np.zeros((H, W, 4))
    else:
        yy, xx = np.mgrid[0:H, 0:W]
        img = (0.6 + 0.3 * xx / W)[..., None] * np.ones(3) + rng.normal(0, 0.02, (H, W, 3))
    p = _save(tmp_path / f"{kind}.png", img)
    with pytest.raises(EmptyDrawingError, match=f"{kind}.png.*no ink"):
        load_drawing(p, (W, H))
    assert not load_drawing(p, (W, H), allow_empty=True).mask.any()


def test_unreadable_and_missing_files(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    with pytest.raises(BadFileError, match="bad.png"):
        load_drawing(bad)
    with pytest.raises(BadFileError, match="nothere.png"):
        load_drawing(tmp_path / "nothere.png")
    junk = tmp_path / "x.svg"
    junk.write_text("<svg")
    with pytest.raises(BadFileError, match="x.svg"):
        load_drawing(junk)


# ---------------------------------------------------------------------------------------------------------------------
# hostile drawings (issue 14): each refused with one line naming the file, before memory is taken for it


def _png_with_size(width: int, height: int) -> bytes:
    """A valid small PNG whose IHDR is rewritten to declare another size (with a correct CRC)."""
    import io
    import struct
    import zlib

    buf = io.BytesIO()
    Image.new("L", (8, 8), 255).save(buf, format="PNG")
    data = buf.getvalue()
    body = struct.pack(">II", width, height) + data[24:29]
    return data[:8] + struct.pack(">I", 13) + b"IHDR" + body + struct.pack(">I", zlib.crc32(b"IHDR" + body)) + data[33:]


def _refused(path, pattern: str, **kw) -> str:
    with pytest.raises(BadFileError, match=pattern) as e:
        load_drawing(path, **kw)
    msg = str(e.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg
    return msg


@pytest.fixture
def no_decoding(monkeypatch):
    """Any pixel decoding fails the test: a refusal must come from the header alone."""
    from PIL import ImageFile

    def load(self):
        raise AssertionError("pixels were decoded")

    monkeypatch.setattr(ImageFile.ImageFile, "load", load)


@pytest.mark.parametrize("size", [(60000, 60000), (13000, 13000), (8193, 100), (100, 8193)])
def test_a_drawing_larger_than_the_limit_is_refused_from_its_header(tmp_path, no_decoding, size):
    p = tmp_path / "big.png"
    p.write_bytes(_png_with_size(*size))
    msg = _refused(p, r"8192 pixels a side", size=(W, H))
    assert f"{size[0]}x{size[1]}" in msg or "million pixels" in msg


def test_a_small_file_that_decodes_to_13000_pixels_a_side_is_refused_undecoded(tmp_path, no_decoding):
    p = tmp_path / "bomb.png"
    Image.new("1", (13000, 13000), 1).save(p, optimize=True)
    assert p.stat().st_size < 200_000  # the bomb: a small file, 676 MB as RGBA
    _refused(p, r"bomb\.png: the image is 13000x13000 pixels; a drawing is 1 to 8192 pixels a side")


def test_the_size_limit_itself_is_read(tmp_path):
    # negative control for the header check: 8192 wide is allowed (a one-row image keeps the test light)
    p = _save(tmp_path / "wide.png", np.tile(np.where(np.arange(8192) % 50 < 3, 0.0, 1.0)[None, :, None], (1, 1, 3)))
    assert load_drawing(p, allow_empty=True).size == (8192, 1)


@pytest.mark.parametrize("damage", ["truncated", "bad-crc", "garbage-idat", "jpeg-truncated", "jpeg-garbage"])
def test_damaged_files_are_refused_in_one_line(tmp_path, damage):
    cov = _coverage(3.0)
    rgb = np.repeat(1.0 - cov[..., None], 3, axis=2)
    jpeg = damage.startswith("jpeg")
    data = _save(tmp_path / ("src.jpg" if jpeg else "src.png"), rgb).read_bytes()
    if damage == "truncated":
        data = data[: len(data) // 2]
    elif damage == "bad-crc":
        data = data[:29] + b"\0\0\0\0" + data[33:]  # the IHDR checksum
    elif damage == "garbage-idat":
        i = data.index(b"IDAT") + 8
        data = data[:i] + bytes(200) + data[i + 200 :]
    elif damage == "jpeg-truncated":
        data = data[: len(data) * 2 // 3]
    else:
        i = data.index(b"\xff\xda") + 40  # inside the entropy-coded scan
        data = data[:i] + b"\xff\xd9" * 50 + data[i + 100 :]
    p = tmp_path / ("d.jpg" if jpeg else "d.png")
    p.write_bytes(data)
    try:
        d = load_drawing(p, (W, H), allow_empty=True)  # some damage still decodes (a JPEG scan ends early)...
    except BadFileError as e:
        assert str(e).startswith(f"{p}: ") and "\n" not in str(e)
    else:
        assert damage.startswith("jpeg") and d.size == (W, H)  # ... but a PNG never passes a damaged checksum
    if damage in ("truncated", "bad-crc", "garbage-idat"):
        _refused(p, r"cannot be read as an image")


def _reference_ink_contrast(rgba: np.ndarray, background_px: int = 21) -> np.ndarray:
    """The contrast of the module notes written directly in float64, all channels at once."""
    from scipy import ndimage

    img = rgba.astype(np.float64) / 255.0
    rgb = img[..., :3] * img[..., 3:4] + (1.0 - img[..., 3:4])
    h, w = rgb.shape[:2]
    small = rgb[: h - h % 2, : w - w % 2].reshape(h // 2, 2, w // 2, 2, 3).max(axis=(1, 3))
    win = max(3, round(background_px / 2) | 1)
    paper = ndimage.gaussian_filter(ndimage.grey_closing(small, size=(win, win, 1)), (win / 2, win / 2, 0),
                                    mode="nearest")  # fmt: skip
    paper = np.pad(paper.repeat(2, 0).repeat(2, 1), ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
    paper = np.maximum(paper, rgb)
    return np.max((paper - rgb) / np.maximum(paper, 0.05), axis=2)


def test_ink_matches_the_float64_formula_and_takes_a_few_images_of_memory():
    import tracemalloc

    from drawover.io.drawing import _contrast, ink_from_rgba

    rng = np.random.default_rng(5)
    h, w = 1025, 1031  # odd sides: the half-resolution paper's edge row and column
    rgba = np.full((h, w, 4), 255, np.uint8)
    rgba[..., :3] = rng.integers(200, 256, (h, w, 3))
    yy, xx = np.mgrid[0:h, 0:w]
    rgba[(np.abs(yy - xx) < 3) | (np.abs(yy + xx - 900) < 2), :3] = (20, 40, 160)
    rgba[..., 3] = np.where(xx < 300, 128, 255)
    np.testing.assert_allclose(_contrast(rgba, 21), _reference_ink_contrast(rgba), atol=2e-6)
    tracemalloc.start()
    ink, _ = ink_from_rgba(rgba)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    image = h * w * 4  # one float32 image
    assert ink.dtype == np.float32 and peak < 5 * image, peak / image  # was 21 images (float RGB copies)


SVG_HEAD = '<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink"'
LINE = '<line x1="30" y1="30" x2="290" y2="210" stroke="black" stroke-width="3"/>'


def _svg(tmp_path, body: str, attrs: str = f'width="{W}" height="{H}"', head: str = "", name: str = "d.svg"):
    p = tmp_path / name
    p.write_text(f"{head}{SVG_HEAD} {attrs}>{body}</svg>")
    return p


def test_an_svg_nested_deeper_than_the_limit_is_refused_before_rendering(tmp_path):
    # 1000 nested groups crashed the rasteriser natively (stack overflow); 64 levels (<svg>, 62 <g>, <line>) are fine
    _refused(_svg(tmp_path, "<g>" * 1000 + LINE + "</g>" * 1000), r"d\.svg: SVG refused: .*nested more than 64 deep")
    assert load_drawing(_svg(tmp_path, "<g>" * 62 + LINE + "</g>" * 62, name="ok.svg"), (W, H)).mask.any()
    _refused(_svg(tmp_path, "<g>" * 63 + LINE + "</g>" * 63, name="no.svg"), r"nested more than 64 deep")


@pytest.mark.parametrize("attrs", ['width="100000" height="100000"', 'width="100000in" height="1in"',
                                   'width="1e6" height="10"', 'viewBox="0 0 100000 100000"',
                                   'width="90in" height="2in"', 'width="100%" viewBox="0 0 9000 10"'])  # fmt: skip
def test_an_svg_declaring_more_than_the_limit_is_refused(tmp_path, attrs):
    _refused(_svg(tmp_path, LINE, attrs), r"SVG refused: the root <svg> declares .* pixels; a drawing is at most 8192")


@pytest.mark.parametrize("attrs", [f'width="{W}px" height="{H}px"', f'viewBox="0 0 {W} {H}"',
                                   f'width="100%" height="100%" viewBox="0 0 {W} {H}"'])  # fmt: skip
def test_an_svg_declaring_the_camera_size_is_read(tmp_path, attrs):
    # negative control for the size arithmetic (resvg itself refuses absolute units such as in or mm at the root)
    d = load_drawing(_svg(tmp_path, LINE, attrs), (W, H))
    assert d.size == (W, H) and d.mask.any()


def test_entity_declarations_are_refused(tmp_path):
    laughs = '<!ENTITY a "aaaaaaaaaa">' + "".join(f'<!ENTITY {c} "{("&" + p + ";") * 10}">'
                                                 for p, c in zip("abcdefgh", "bcdefghi", strict=True))  # fmt: skip
    p = _svg(tmp_path, "<text y='20'>&i;</text>", head=f"<!DOCTYPE svg [{laughs}]>")
    _refused(p, r"SVG refused: it declares the entity 'a' \(<!ENTITY>\)")
    p = _svg(tmp_path, "<text y='20'>&x;</text>", head='<!DOCTYPE svg [<!ENTITY x SYSTEM "file:///etc/passwd">]>')
    _refused(p, r"declares the entity 'x'")
    # a plain SVG 1.1 DOCTYPE (as Inkscape and Illustrator write) is fine
    head = ('<!DOCTYPE svg PUBLIC "-//W3C//DTD SVG 1.1//EN" '
            '"http://www.w3.org/Graphics/SVG/1.1/DTD/svg11.dtd">')  # fmt: skip
    assert load_drawing(_svg(tmp_path, LINE, head=head, name="ok.svg"), (W, H)).mask.any()


@pytest.mark.parametrize(
    "body",
    [
        '<image href="/etc/passwd" width="9" height="9"/>',
        '<image xlink:href="file:///etc/hostname" width="9" height="9"/>',
        '<image href="private.png" width="9" height="9"/>',
        '<use href="other.svg#lines"/>',
        '<rect width="9" height="9" style="fill: url(/etc/passwd#x)"/>',
        "<style>rect { filter: url('http://example.com/f.svg#f') }</style>",
        "<style>@import 'x.css';</style>",
        '<image href="data:image/svg+xml;base64,PHN2Zy8+" width="9" height="9"/>',
    ],
)
def test_external_references_are_refused_and_nothing_outside_is_read(tmp_path, body):
    (tmp_path / "private.png").write_bytes(_save(tmp_path / "x.png", np.zeros((4, 4, 3))).read_bytes())
    msg = _refused(_svg(tmp_path, body + LINE), r"SVG refused: .*; embed images as data: URIs")
    assert "passwd" not in msg or "refers to" in msg


def test_embedded_images_and_internal_references_are_read(tmp_path):
    import base64
    import io

    buf = io.BytesIO()
    Image.fromarray(np.full((24, 32, 3), 20, np.uint8)).save(buf, format="PNG")
    uri = "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()
    body = (f'<defs><linearGradient id="g"><stop offset="0"/></linearGradient></defs>'
            f'<image href="{uri}" x="100" y="80" width="32" height="24"/><g id="l">{LINE}</g>'
            '<use href="#l" x="5"/><rect x="5" y="5" width="9" height="9" fill="url(#g)"/>')  # fmt: skip
    d = load_drawing(_svg(tmp_path, body), (W, H))
    assert d.ink[80:104, 100:132].mean() > 0.9  # the embedded dark image is ink
    big = "data:image/png;base64," + base64.b64encode(_png_with_size(60000, 60000)).decode()
    p = _svg(tmp_path, f'<image href="{big}" width="9" height="9"/>', name="b.svg")
    _refused(p, r"embeds an image of over \d+ million pixels")


def test_a_crash_or_a_runaway_in_the_rasteriser_is_a_clean_refusal(tmp_path, monkeypatch):
    import drawover.io.drawing_svg as svg

    # a chain of patterns, each filled with the next, passes the XML checks but overflows resvg's stack
    pats = "".join(f'<pattern id="p{i}" width="1" height="1" patternUnits="userSpaceOnUse">'
                   f'<rect width="1" height="1" fill="url(#p{i + 1})"/></pattern>' for i in range(3000))  # fmt: skip
    _refused(_svg(tmp_path, f"<defs>{pats}</defs><rect width='9' height='9' fill='url(#p0)'/>"),
             r"the SVG renderer crashed on it \(signal \d+\)|the SVG renderer failed")  # fmt: skip
    monkeypatch.setattr(svg, "SVG_TIMEOUT_S", 1.0)
    turb = '<filter id="f"><feTurbulence baseFrequency="0.01" numOctaves="1000000"/></filter>'
    p = _svg(tmp_path, f"<defs>{turb}</defs><rect width='{W}' height='{H}' filter='url(#f)'/>", name="t.svg")
    _refused(p, r"t\.svg: rasterising the SVG took more than 1 s; simplify the drawing")


def test_too_many_elements_and_malformed_xml(tmp_path):
    _refused(_svg(tmp_path, "<g/>" * 200_001), r"more than 200000 elements")
    _refused(_svg(tmp_path, "<g><path d='M 0 0'</g>", name="m.svg"), r"m\.svg: not a well-formed SVG \(line 1")
    p = tmp_path / "n.svg"
    p.write_text('<html xmlns="http://www.w3.org/1999/xhtml"/>')
    _refused(p, r"root element is <html>, not <svg>")


def test_what_is_rendered_is_the_text_that_was_checked(tmp_path):
    import gzip

    # resvg would decompress a gzip file from a path (.svgz) and render SVG the XML check never saw
    inner = f"{SVG_HEAD} width='{W}' height='{H}'><image href='/etc/passwd' width='9' height='9'/>{LINE}</svg>"
    p = tmp_path / "z.svg"
    p.write_bytes(gzip.compress(inner.encode()))
    _refused(p, r"z\.svg: not a well-formed SVG")
    p = tmp_path / "latin.svg"
    p.write_bytes(f"<?xml version='1.0' encoding='latin-1'?>{SVG_HEAD} width='{W}' height='{H}'><desc>\xe9</desc>"
                  f"{LINE}</svg>".encode("latin-1"))  # fmt: skip
    _refused(p, r"latin\.svg: the SVG is not UTF-8 text")


def test_only_png_and_jpeg_content_is_decoded(tmp_path):
    # a file named .png is decoded only if it is a PNG or JPEG: not every decoder Pillow has (EPS runs Ghostscript)
    p = tmp_path / "gif.png"
    Image.fromarray(np.zeros((8, 8), np.uint8)).save(p, format="GIF")
    _refused(p, r"gif\.png: cannot be read as an image .*; export it again as PNG or JPEG")
    q = tmp_path / "jpeg.png"  # a JPEG with the wrong suffix is still a JPEG
    _save(q, np.repeat(1.0 - 0.9 * _coverage(3.0)[..., None], 3, axis=2), format="JPEG")
    assert load_drawing(q, (W, H)).mask.any()


def test_an_svg_declaring_an_unknown_encoding_is_one_clean_line(tmp_path):
    """Found by the drawing fuzz kind: a flipped byte in the XML declaration gave a LookupError traceback."""
    from drawover.errors import BadFileError
    from drawover.io.drawing import load_drawing

    body = '<svg xmlns="http://www.w3.org/2000/svg" width="64" height="48"><path d="M1 1L60 40" stroke="black"/></svg>'
    good, bad = tmp_path / "good.svg", tmp_path / "bad.svg"
    good.write_text('<?xml version="1.0" encoding="UTF-8"?>' + body)
    bad.write_text('<?xml version="1.0" encoding="UTg-8"?>' + body)
    assert load_drawing(good).size == (64, 48)  # the negative control
    with pytest.raises(BadFileError, match=r"bad\.svg: not a readable SVG .*UTg-8"):
        load_drawing(bad)
