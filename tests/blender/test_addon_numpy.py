"""The add-on's numpy parts, without Blender: glTF sampling and posing, the .glb reader, camera, rasteriser, PNG.

They run inside Blender, but they import neither ``bpy`` nor drawover, so they are loaded here straight from
the add-on's folder (as a package of their own, without its ``__init__``, which registers Blender classes).
Each is checked against an independent truth: scipy's interpolants, drawover's own reader and FK, Pillow,
closed forms.
"""

from __future__ import annotations

import importlib
import io
import json
import struct
import sys
import types

import numpy as np
import pytest
from PIL import Image
from scipy.interpolate import CubicHermiteSpline
from scipy.spatial.transform import Rotation, Slerp

from drawover.blender.build import ADDON_DIR


def _pure(name: str):
    pkg = sys.modules.get("drawover_addon_pure")
    if pkg is None:
        pkg = types.ModuleType("drawover_addon_pure")
        pkg.__path__ = [str(ADDON_DIR)]
        sys.modules["drawover_addon_pure"] = pkg
    return importlib.import_module(f"drawover_addon_pure.{name}")


clip_eval, glb, camera, raster, user_edits = (
    _pure(n) for n in ("clip_eval", "glb", "camera", "raster", "user_edits")
)

TIMES = np.array([0.0, 0.4, 1.0, 1.7])
T = np.linspace(-0.5, 2.2, 55)  # before, between, on and after the keys


def test_linear_vectors_are_np_interp_clamped():
    v = np.random.default_rng(0).normal(size=(4, 3))
    got = clip_eval.sample(TIMES, v, "LINEAR", T, rotation=False)
    ref = np.stack([np.interp(T, TIMES, v[:, k]) for k in range(3)], axis=1)
    np.testing.assert_allclose(got, ref, atol=1e-12)


def test_linear_rotations_are_slerp_even_across_a_flipped_key():
    q = Rotation.from_rotvec(np.random.default_rng(1).normal(size=(4, 3))).as_quat()
    stored = q.copy()
    stored[2] *= -1  # the same rotation written the other way: glTF players take the short way
    got = Rotation.from_quat(clip_eval.sample(TIMES, stored, "LINEAR", T, rotation=True))
    ref = Slerp(TIMES, Rotation.from_quat(q))(np.clip(T, TIMES[0], TIMES[-1]))
    assert np.abs((got.inv() * ref).magnitude()).max() < 1e-9


def test_step_holds_each_key_until_the_next():
    v = np.arange(4.0)[:, None]
    got = clip_eval.sample(TIMES, v, "STEP", T, rotation=False)[:, 0]
    ref = v[np.clip(np.searchsorted(TIMES, T, side="right") - 1, 0, 3), 0]
    np.testing.assert_array_equal(got, ref)


def test_cubicspline_is_the_hermite_spline_of_its_tangents():
    rng = np.random.default_rng(2)
    v, m = rng.normal(size=(4, 2)), rng.normal(size=(4, 2))
    packed = np.stack([m, v, m], axis=1).reshape(12, 2)  # in-tangent, value, out-tangent per key
    got = clip_eval.sample(TIMES, packed, "CUBICSPLINE", T, rotation=False)
    ref = CubicHermiteSpline(TIMES, v, m)(np.clip(T, TIMES[0], TIMES[-1]))
    np.testing.assert_allclose(got, ref, atol=1e-12)


def test_posed_nodes_match_drawovers_forward_kinematics(assets):
    from drawover.io.load import load_character
    from drawover.rig.fk import forward_kinematics

    path = assets / "CesiumMan" / "CesiumMan.glb"
    ch = load_character(path)
    clip = ch.clip(0, fps=24.0)
    G = forward_kinematics(ch.skeleton, clip)
    T_world, _ = clip_eval.pose_nodes(glb.Glb(path), 0, clip.times)
    nodes = glb.Glb(path).doc["nodes"]
    index = {n.get("name"): i for i, n in enumerate(nodes)}
    joints = [(j, index[name]) for j, name in enumerate(ch.skeleton.names) if name in index]
    assert len(joints) >= 19
    err = max(np.abs(T_world[:, g] - G[:, j]).max() for j, g in joints)
    assert err < 1e-6, err
    T_wrong, _ = clip_eval.pose_nodes(glb.Glb(path), 0, clip.times + 0.1)  # control: another time is off
    assert max(np.abs(T_wrong[:, g] - G[:, j]).max() for j, g in joints) > 1e-3


def _glb(doc: dict, blob: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


def test_accessors_strided_normalized_and_sparse(tmp_path):
    base = np.arange(12, dtype=np.float32).reshape(4, 3)
    strided = np.zeros((4, 4), np.float32)
    strided[:, :3] = base  # 16-byte stride, 12 bytes used
    idx = np.array([1, 3], np.uint16)
    val = np.array([[9, 9, 9], [7, 7, 7]], np.float32)
    norm = np.array([0, 128, 255, 64], np.uint8)
    blob = strided.tobytes() + idx.tobytes() + val.tobytes() + norm.tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 64, "byteStride": 16},
            {"buffer": 0, "byteOffset": 64, "byteLength": 4},
            {"buffer": 0, "byteOffset": 68, "byteLength": 24},
            {"buffer": 0, "byteOffset": 92, "byteLength": 4},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "sparse": {"count": 2, "indices": {"bufferView": 1, "componentType": 5123},
                        "values": {"bufferView": 2}}},
            {"componentType": 5126, "count": 4, "type": "VEC3",
             "sparse": {"count": 2, "indices": {"bufferView": 1, "componentType": 5123},
                        "values": {"bufferView": 2}}},
            {"bufferView": 3, "componentType": 5121, "count": 4, "type": "SCALAR", "normalized": True},
        ],
    }  # fmt: skip
    (tmp_path / "a.glb").write_bytes(_glb(doc, blob))
    g = glb.Glb(tmp_path / "a.glb")
    np.testing.assert_array_equal(g.accessor(0), base)
    sparse = base.copy()
    sparse[[1, 3]] = val
    np.testing.assert_array_equal(g.accessor(1), sparse)
    zeros = np.zeros((4, 3))
    zeros[[1, 3]] = val
    np.testing.assert_array_equal(g.accessor(2), zeros)
    np.testing.assert_allclose(g.accessor(3)[:, 0], norm / 255.0)
    (tmp_path / "b.glb").write_bytes(b"not a glb at all, but long enough")
    with pytest.raises(glb.GlbError, match="b.glb: not a binary glTF"):
        glb.Glb(tmp_path / "b.glb")


def test_a_blender_camera_becomes_the_look_at_it_is():
    # Blender camera at (0, -5, 1) turned 90° about X: it looks along +Y with +Z up, i.e. glTF -Z with +Y up.
    M = np.eye(4)
    M[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    M[:3, 3] = [0, -5, 1]
    cam = camera.shot_camera(M, kind="PERSP", lens_mm=50, sensor_width_mm=36, sensor_height_mm=24,
                             sensor_fit="AUTO", ortho_scale=6, shift=(0, 0), width=640, height=480,
                             pixel_aspect=1.0)  # fmt: skip
    np.testing.assert_allclose(cam["eye"], [0, 1, 5], atol=1e-12)
    np.testing.assert_allclose(cam["target"], [0, 1, 4], atol=1e-12)
    np.testing.assert_allclose(cam["up"], [0, 1, 0], atol=1e-12)
    assert cam["yfov_deg"] == pytest.approx(np.degrees(2 * np.arctan(240 / (50 / 36 * 640))))
    xy, depth, _ = camera.project(cam, np.array([[0.0, 1.0, 0.0], [1.0, 2.0, 0.0]]))
    np.testing.assert_allclose(xy[0], [320, 240])
    f = 50 / 36 * 640
    np.testing.assert_allclose(xy[1], [320 + f / 5, 240 - f / 5])  # right and up, 5 units away
    np.testing.assert_allclose(depth, [5, 5])
    ortho = camera.shot_camera(M, kind="ORTHO", lens_mm=50, sensor_width_mm=36, sensor_height_mm=24,
                               sensor_fit="AUTO", ortho_scale=8, shift=(0, 0), width=640, height=480,
                               pixel_aspect=1.0)  # fmt: skip
    assert ortho["ymag"] == pytest.approx(8 / 2 * 480 / 640) and "yfov_deg" not in ortho
    xy, _, px_per_unit = camera.project(ortho, np.array([[1.0, 2.0, 0.0], [1.0, 2.0, -30.0]]))
    np.testing.assert_allclose(xy, [[320 + 80, 240 - 80]] * 2)  # 80 px per unit, whatever the depth
    np.testing.assert_allclose(px_per_unit, [80, 80])
    with pytest.raises(camera.CameraError, match="lens shift"):
        camera.shot_camera(M, kind="PERSP", lens_mm=50, sensor_width_mm=36, sensor_height_mm=24, sensor_fit="AUTO",
                           ortho_scale=6, shift=(0.1, 0), width=640, height=480, pixel_aspect=1.0)  # fmt: skip


def test_coverage_is_the_distance_to_the_stroke():
    pts = np.array([[10.0, 12.0], [30.0, 20.0], [50.2, 20.7]])
    cov = raster.stroke_coverage(pts, np.full(3, 2.0), np.zeros(3, int), 64, 40)
    gy, gx = np.mgrid[0:40, 0:64] + 0.5
    d = np.full(gx.shape, np.inf)
    for a, b in ((pts[0], pts[1]), (pts[1], pts[2])):  # the plain point-to-segment distance
        ab = b - a
        u = np.clip(((gx - a[0]) * ab[0] + (gy - a[1]) * ab[1]) / (ab @ ab), 0, 1)
        d = np.minimum(d, np.hypot(gx - a[0] - u * ab[0], gy - a[1] - u * ab[1]))
    np.testing.assert_allclose(cov, np.clip(2.5 - d, 0, 1), atol=1e-6)
    two = raster.stroke_coverage(pts, np.full(3, 2.0), np.array([0, 0, 1]), 64, 40)  # two strokes: no bridge
    assert two[20, 40] == 0 and cov[20, 40] == 1


def test_png_is_what_pillow_reads():
    rgba = np.random.default_rng(3).integers(0, 256, (7, 5, 4), dtype=np.uint8)
    img = Image.open(io.BytesIO(raster.png_bytes(rgba)))
    assert img.mode == "RGBA"
    np.testing.assert_array_equal(np.asarray(img), rgba)


def test_hand_placed_anchors_pairs_and_poses_survive_a_rewrite(tmp_path):
    old = {"format": "drawover.shot/1", "examples": [
        {"frame": 12, "drawing": "d.png", "before": 1, "after": 1, "anchors": [{"vertex": 5, "xy": [1, 2]}],
         "pose": {"joints": {"arm": {"rotvec": [0, 0, 0.3]}}}},
        {"frame": 30, "drawing": "e.png", "before": 1, "after": 1, "anchors": "auto", "pose": "auto"},
        {"frame": 40, "drawing": "f.png", "before": 1, "after": 1, "pairs": [{"vertex": 1, "xy": [3, 4]}]},
    ]}  # fmt: skip
    (tmp_path / "shot.json").write_text(json.dumps(old))
    new = [{"frame": f, "drawing": "x.png", "before": 6, "after": 6, "pose": "auto", "anchors": "auto"}
           for f in (12, 30, 50)]  # fmt: skip
    kept = user_edits.keep_user_edits(new, user_edits.previous_examples(tmp_path / "shot.json"))
    assert kept == [12]  # frame 30 had nothing hand-made, 40 is no longer marked, 50 is new
    assert new[0]["anchors"] == old["examples"][0]["anchors"] and new[0]["pose"] == old["examples"][0]["pose"]
    assert new[0]["before"] == 6  # the panel's timing still applies
    assert new[1]["anchors"] == "auto" and new[2]["pose"] == "auto"
    (tmp_path / "bad.json").write_text("{not json")
    assert user_edits.previous_examples(tmp_path / "bad.json") == {}
    assert user_edits.previous_examples(tmp_path / "missing.json") == {}
