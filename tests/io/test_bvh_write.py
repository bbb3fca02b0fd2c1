"""BVH export of a glTF clip: what drawover's own reader reads back, and the round trip through retargeting."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drawover.io.bvh import load_bvh, read_bvh
from drawover.io.bvh_write import bvh_text, write_bvh
from drawover.io.load import load_character
from drawover.rig.animation import sample_animation
from drawover.rig.fk import forward_kinematics
from drawover.rig.retarget import retarget_full

CLIPS = {
    "CesiumMan/CesiumMan.glb": None,
    "RiggedFigure/RiggedFigure.glb": None,
    "Quaternius_Knight/KnightCharacter.glb": "HumanArmature|Walking",
    "Quaternius_PlatformerCharacter/Character.glb": "CharacterArmature|Walk",
    "RobotExpressive/RobotExpressive.glb": "Walking",
}


def _joint_positions(character, clip):
    J = character.skeleton.joint_indices
    return forward_kinematics(character.skeleton, clip)[:, J][..., :3, 3]


@pytest.mark.parametrize("path", list(CLIPS))
def test_the_reader_reads_back_the_motion_up_to_its_unit_rule(assets, path, tmp_path):
    c = load_character(assets / path)
    clip = c.clip(CLIPS[path], 24.0)
    out = tmp_path / "clip.bvh"
    write_bvh(c, clip, out)
    sk, anim, info = read_bvh(out)
    assert info.n_frames == clip.n_frames and info.fps == pytest.approx(24.0)
    assert not info.ignored_position_channels  # every offset that moves is a small local one (feet on shins)
    back = sample_animation(anim, sk, 24.0)
    names = [n.replace(" ", "_") for n in (c.skeleton.names[j] for j in c.skeleton.joint_indices)]
    idx = [sk.names.index(n) for n in names]
    x_bvh = forward_kinematics(sk, back)[:, idx][..., :3, 3] / info.unit_scale  # the reader rescales uniformly
    x_gltf = _joint_positions(c, clip)
    height = float(np.ptp(x_gltf[0, :, 1]))
    assert np.abs(x_bvh - x_gltf).max() <= 1e-6 * height


@pytest.mark.parametrize("path", list(CLIPS))
def test_a_bvh_of_a_clip_retargeted_back_reproduces_the_clip(assets, path, tmp_path):
    c = load_character(assets / path)
    clip = c.clip(CLIPS[path], 24.0)
    out = tmp_path / "clip.bvh"
    write_bvh(c, clip, out)
    motion = load_bvh(out)  # as drawover retarget reads it: unit rule, up axis and all
    res = retarget_full(motion, motion.clip(None, 24.0), c, plant_feet=False)
    assert not res.joint_map.target_unmapped  # the same names: every joint drives itself
    x0, x1 = _joint_positions(c, clip), _joint_positions(c, res.clip)
    height = float(np.ptp(x0[0, :, 1]))
    assert np.abs(x1 - x0).max() <= 1e-4 * height


def test_a_failed_export_leaves_the_old_file(assets, tmp_path):
    c = load_character(assets / "CesiumMan/CesiumMan.glb")
    clip = c.clip(None, 24.0)
    out = tmp_path / "walk.bvh"
    write_bvh(c, clip, out)
    before = out.read_bytes()
    bad = dataclasses.replace(clip, rotation=np.full_like(clip.rotation, np.nan))
    with pytest.raises(ValueError, match="NaN"):
        write_bvh(c, bad, out)
    assert out.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["walk.bvh"]


def test_names_become_one_unique_token(assets):
    c = load_character(assets / "RiggedFigure/RiggedFigure.glb")
    sk = c.skeleton
    j = sk.joint_indices
    names = list(sk.names)
    names[j[0]], names[j[1]] = "left arm", "left_arm"  # a space, and a clash once it is replaced
    c2 = dataclasses.replace(c, skeleton=dataclasses.replace(sk, names=tuple(names)))
    text = bvh_text(c2, c2.clip(None, 24.0))
    assert "ROOT left_arm\n" in text and "JOINT left_arm_2\n" in text and "left arm" not in text
