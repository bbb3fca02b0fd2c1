"""``drawover retarget`` and ``drawover export-bvh``: outputs drawover reads back, one-line errors with exit 2."""

from __future__ import annotations

import numpy as np
import pytest

from drawover.cli import main
from drawover.io.gltf_read import load_gltf

JACKS = "bvh_cmu_jumping_jacks/jumping_jacks.bvh"
CESIUM = "CesiumMan/CesiumMan.glb"

_LEGLESS = """HIERARCHY
ROOT Hips
{
  OFFSET 0 100 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 20 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Head
    {
      OFFSET 0 40 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 20 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 100 0 0 0 0 0 0 0 0 0 0
0 100 1 0 0 0 0 5 0 0 0 0
"""


def test_retarget_writes_a_glb_drawover_reads_and_renders(assets, tmp_path, capsys):
    out = tmp_path / "jacks.glb"
    assert main(["retarget", str(assets / JACKS), str(assets / CESIUM), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "LeftHip" in text and "leg_joint_L_1" in text  # the joint map it used is printed
    c = load_gltf(out)
    assert c.clip_names == ("jumping_jacks",)
    assert c.animations[0].duration == pytest.approx(124 / 30, abs=1e-6)  # 125 frames at 30 fps, float32 keys
    clip = c.clip(None, 30.0)
    assert np.all(np.isfinite(clip.rotation))
    assert main(["render", str(out), "--frames", "10:10", "--size", "64x64", "--no-progress",
                 "--out", str(tmp_path / "r")]) == 0  # fmt: skip
    assert (tmp_path / "r" / "frames" / "0010.png").is_file()


def test_retarget_with_a_map_and_a_clip_name(assets, tmp_path, capsys):
    m = tmp_path / "map.json"
    m.write_text('{"Head": null}')
    out = tmp_path / "o.glb"
    code = main(["retarget", str(assets / JACKS), str(assets / CESIUM), "--out", str(out), "--map", str(m),
                 "--clip-name", "hop"])  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    assert "Skeleton_neck_joint_2" in text.split("kept in their bind pose:")[1]
    assert load_gltf(out).clip_names == ("hop",)


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ('{"Hipz": "leg_joint_L_1"}', "'Hipz' is not a joint of the motion; close names: Hips"),
        ('{"Hips": "torso"}', "'torso' is not a joint of the character; close names: torso_joint_3"),
        ("{nope", "is not valid JSON"),
        ('{"LeftKnee": "leg_joint_L_1", "LeftHip": "leg_joint_L_2"}', "'leg_joint_L_1' would follow 'leg_joint_L_2'"),
    ],
)
def test_a_bad_map_is_one_line_exit_2(assets, tmp_path, capsys, content, needle):
    m = tmp_path / "map.json"
    m.write_text(content)
    code = main(["retarget", str(assets / JACKS), str(assets / CESIUM), "--out", str(tmp_path / "o.glb"),
                 "--map", str(m)])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and needle in err and str(m) in err and err.count("\n") == 1, err
    assert not (tmp_path / "o.glb").exists()


def test_a_motion_without_legs_is_one_line_exit_2(assets, tmp_path, capsys):
    bvh = tmp_path / "torso.bvh"
    bvh.write_text(_LEGLESS)
    code = main(["retarget", str(bvh), str(assets / CESIUM), "--out", str(tmp_path / "o.glb")])
    err = capsys.readouterr().err
    assert code == 2 and "torso.bvh: its skeleton has no legs" in err and err.count("\n") == 1, err


def test_export_bvh_and_its_bad_output_name(assets, tmp_path, capsys):
    out = tmp_path / "walk.bvh"
    assert main(["export-bvh", str(assets / CESIUM), "--out", str(out)]) == 0
    assert out.read_text().startswith("HIERARCHY\nROOT Skeleton_torso_joint_1\n")
    assert main(["export-bvh", str(assets / CESIUM), "--out", str(tmp_path / "walk.txt")]) == 2
    err = capsys.readouterr().err
    assert "end it in .bvh" in err and err.count("\n") == 1
    assert main(["retarget", str(assets / JACKS), str(assets / CESIUM), "--out", str(tmp_path / "x.gltf")]) == 2
    assert "end it in .glb" in capsys.readouterr().err


def test_export_bvh_then_retarget_back_through_the_files(assets, tmp_path):
    # the round trip as a user runs it: glb -> BVH file -> retarget (no planting) -> glb file (float32 keys)
    from drawover.io.load import load_character
    from drawover.rig.fk import forward_kinematics

    bvh, out = tmp_path / "walk.bvh", tmp_path / "back.glb"
    assert main(["export-bvh", str(assets / CESIUM), "--out", str(bvh)]) == 0
    assert main(["retarget", str(bvh), str(assets / CESIUM), "--out", str(out), "--no-plant"]) == 0
    orig, back = load_character(assets / CESIUM), load_gltf(out)
    a, b = orig.clip(None, 24.0), back.clip(None, 24.0)
    n = min(a.n_frames, b.n_frames)
    assert n >= a.n_frames - 1  # float32 key times may lose the last frame when sampled (rig.animation)
    J = orig.skeleton.joint_indices
    xa = forward_kinematics(orig.skeleton, a.frames(slice(0, n)))[:, J][..., :3, 3]
    xb = forward_kinematics(back.skeleton, b.frames(slice(0, n)))[:, J][..., :3, 3]
    assert np.abs(xa - xb).max() <= 1e-4 * float(np.ptp(xa[0, :, 1]))
