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
