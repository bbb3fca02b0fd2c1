"""``drawover stylize`` end to end on a real asset: outputs, glb round trip, overlapping examples, CLI."""

import json

import numpy as np
import pytest
from PIL import Image

from drawover.cli import main
from drawover.io.gltf_read import load_gltf
from drawover.io.load import load_character
from drawover.rig.skinning import pose_clip
from drawover.stylize.pipeline import stylized_vertices
from drawover.stylize.run import run_shot
from drawover.view.camera import look_at_camera

CAM = {"eye": [0.6, 0.9, 3.2], "target": [0.0, 0.75, 0.0], "up": [0, 1, 0], "yfov_deg": 40, "width": 320, "height": 240}


def _anchors(character, clip, frame, vertices, shift):
    """Anchors on given vertices, each drawn ``shift`` pixels away from where frame ``frame`` shows it."""
    cam = look_at_camera(CAM["eye"], CAM["target"], CAM["up"], CAM["yfov_deg"], CAM["width"], CAM["height"])
    V = pose_clip(character, clip, [frame])[0]
    xy = cam.project(V[vertices])[0] + np.asarray(shift)
    return [{"vertex": int(v), "xy": [float(x), float(y)]} for v, (x, y) in zip(vertices, xy, strict=True)]


@pytest.fixture
def cesium_shot(assets, tmp_path):
    src = assets / "CesiumMan" / "CesiumMan.glb"
    character = load_character(src)
    clip = character.clip(0, 24)
    Image.new("RGB", (CAM["width"], CAM["height"]), "white").save(tmp_path / "d20.png")
    Image.new("RGB", (CAM["width"], CAM["height"]), "white").save(tmp_path / "d26.png")
    verts = np.arange(0, character.mesh.n_vertices, 97)[:30]
    shot = {
        "format": "drawover.shot/1",
        "character": {"path": str(src), "clip": 0},
        "fps": 24,
        "frames": [10, 36],
        "camera": CAM,
        "examples": [
            {"frame": 20, "drawing": "d20.png", "before": 8, "after": 10,
             "pose": {"joints": {"Skeleton_arm_joint_L__4_": {"rotvec": [0, 0.3, 0.3]}}},
             "anchors": _anchors(character, clip, 20, verts[:15], [4.0, -3.0])},
            {"frame": 26, "drawing": "d26.png", "before": 9, "after": 8,
             "anchors": _anchors(character, clip, 26, verts[15:], [-3.0, 2.0])},
        ],
    }  # fmt: skip
    path = tmp_path / "shot.json"
    path.write_text(json.dumps(shot))
    return path, character


def test_outputs_round_trip_and_overlapping_examples(cesium_shot, tmp_path):
    path, character = cesium_shot
    out = run_shot(path, tmp_path / "out", progress=False)
    res = out.result
    # two overlapping ranges (20 +/- and 26 +/-): each example frame still meets its own anchors
    shot = json.loads(path.read_text())
    for ex in shot["examples"]:
        f = ex["frame"]
        V = stylized_vertices(character, res, [f])[0]
        cam = res.camera
        v = np.array([a["vertex"] for a in ex["anchors"]])
        xy = np.array([a["xy"] for a in ex["anchors"]])
        err = np.linalg.norm(cam.project(V[v])[0] - xy, axis=1)
        assert err.max() <= 0.5, f"frame {f}: {err.max():.3f} px"
    assert res.alpha[26, 0] > 0 and res.alpha[20, 1] > 0  # they do overlap
    # stylized.glb read back reproduces the internal result at every shot frame
    back = load_gltf(out.glb)
    assert "stylized" in back.clip_names and "animation0" in back.clip_names
    clip = back.clip("stylized", 24)
    frames = res.frames
    assert clip.n_frames == len(frames)
    V_file = pose_clip(back, clip)
    V_mem = stylized_vertices(character, res, frames)
    height = np.ptp(V_mem[0, :, 1])
    assert np.max(np.abs(V_file - V_mem)) <= 1e-5 * height
    # report, frames and preview
    rep = json.loads(out.report.read_text())
    assert [e["frame"] for e in rep["examples"]] == [20, 26]
    for e in rep["examples"]:
        assert e["anchors"] == 15 and e["residual_px_max"] <= 0.5 and e["foldovers"] >= 0
    assert set(rep["timings_s"]) >= {"motion_edit", "correspond", "warp", "interpret_propagate", "export", "render"}
    assert len(out.frames) == len(frames) and out.frames[0].name == "0010.png"
    assert out.preview is not None and out.preview.stat().st_size > 1000
    # the source clip is kept unchanged in the export
    orig = load_character(character.source)
    a, b = pose_clip(orig, orig.clip(0, 24), [5]), pose_clip(back, back.clip("animation0", 24), [5])
    np.testing.assert_allclose(a, b, atol=1e-5 * height)


def test_cli_stylize_and_render_a_shot_frame(cesium_shot, tmp_path, capsys):
    path, _ = cesium_shot
    assert main(["render", str(path), "--frame", "20", "--lines-only", "--out", str(tmp_path / "r20.png")]) == 0
    img = np.asarray(Image.open(tmp_path / "r20.png"))
    assert img.shape[:2] == (CAM["height"], CAM["width"]) and (img[..., :3] < 64).any()
    assert main(["stylize", str(path), "--out", str(tmp_path / "o"), "--no-render", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "example at frame 20" in printed and (tmp_path / "o" / "stylized.glb").is_file()


def test_cli_bad_shot_is_one_line_exit_2(cesium_shot, tmp_path, capsys):
    path, _ = cesium_shot
    shot = json.loads(path.read_text())
    shot["examples"][0]["anchors"][0]["vertex"] = 999999
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(shot))
    assert main(["stylize", str(bad), "--out", str(tmp_path / "o2"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "examples[0].anchors[0].vertex" in err and "999999" in err
    assert not (tmp_path / "o2" / "stylized.glb").exists()
    assert main(["render", str(path), "--out", str(tmp_path / "x.png")]) == 2
    assert "--frame" in capsys.readouterr().err
