"""Front door: lines-only frames are opaque white with black strokes; toon frames have a transparent
background; unwelded meshes shade like welded ones."""

from __future__ import annotations

import numpy as np
from PIL import Image

from drawover.geometry.mesh import weld_by_position
from drawover.view.camera import look_at_camera
from drawover.view.lines import line_topology
from drawover.view.render import RenderStyle, render_buffers, render_frame

CAM = look_at_camera([0.5, 0.6, 3.5], [0, 0, 0], width=200, height=150)
ORANGE = (0.9, 0.6, 0.4, 1.0)


def test_lines_only_is_opaque_white_with_black_strokes(uv_sphere):
    v, f = uv_sphere()
    r = render_buffers(CAM, v, f, ORANGE, RenderStyle(lines_only=True, line_width_px=2.0))
    img = r.image
    assert img.shape == (150, 200, 4) and img.dtype == np.uint8
    assert np.all(img[..., 3] == 255)
    assert np.all(img[..., 0] == img[..., 1]) and np.all(img[..., 1] == img[..., 2])  # grey only
    assert np.all(img[r.line_coverage == 0][:, :3] == 255)  # white away from strokes, inside and out
    assert img[..., 0].min() == 0 and (img[..., 0] == 0).sum() > 100  # solid black stroke cores


def test_full_render_has_transparent_background_and_opaque_body(uv_sphere):
    v, f = uv_sphere()
    r = render_buffers(CAM, v, f, ORANGE)
    img = r.image
    bg = ~r.buffers.coverage & (r.line_coverage == 0)
    assert np.all(img[bg][:, 3] == 0)
    body = r.buffers.coverage & (r.line_coverage == 0)
    assert np.all(img[body][:, 3] == 255)
    # cel bands: a few flat tones of the base colour, none black
    tones = np.unique(img[body][:, 0])
    assert 2 <= len(tones) <= 3 and tones.min() > 60
    assert np.all(img[r.line_coverage >= 1.0][:, :3] == 0)
    with_bg = render_frame(CAM, v, f, ORANGE, RenderStyle(background=(0.2, 0.4, 0.6, 1.0)))
    assert np.all(with_bg[..., 3] == 255)
    np.testing.assert_array_equal(with_bg[bg][:, :3], np.tile(np.round(np.array([0.2, 0.4, 0.6]) * 255), (bg.sum(), 1)))


def test_unwelded_mesh_shades_and_lines_like_welded(uv_sphere, unweld):
    v, f = uv_sphere()
    vu, fu = unweld(v, f)
    a = render_frame(CAM, v, f, ORANGE).astype(int)
    b = render_frame(CAM, vu, fu, ORANGE).astype(int)
    assert np.mean(np.abs(a - b)) < 0.5
    # a precomputed weld / topology gives the same frame
    w = weld_by_position(vu)
    c = render_frame(CAM, vu, fu, ORANGE, weld=w, topology=line_topology(vu, fu, w)).astype(int)
    np.testing.assert_array_equal(b, c)


def test_cesium_man_renders(cesium_man, out_dir):
    v, f = cesium_man
    c = 0.5 * (v.min(0) + v.max(0))
    cam = look_at_camera(c + [2.6, 0.2, 0.9], c, width=320, height=240)
    r = render_buffers(cam, v, f, ORANGE)
    lines_only = render_frame(cam, v, f, ORANGE, RenderStyle(lines_only=True))
    Image.fromarray(r.image).save(out_dir / "cesium_man.png")
    Image.fromarray(lines_only).save(out_dir / "cesium_man_lines.png")
    assert r.buffers.coverage.mean() > 0.05 and len(r.lines) > 50
    assert (lines_only[..., 0] < 128).mean() > 0.01
