"""The automatic joint map: names, the tree as a fallback, overrides and the errors for bad maps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drawover.errors import DrawoverError
from drawover.io.load import load_character
from drawover.rig.body_roles import find_roles, normalise_name, rest_positions
from drawover.rig.joint_map import apply_overrides, build_joint_map
from drawover.rig.skeleton import Skeleton

TARGETS = {
    "CesiumMan/CesiumMan.glb": "Skeleton_torso_joint_1",
    "RiggedFigure/RiggedFigure.glb": "torso_joint_1",
    "Quaternius_Knight/KnightCharacter.glb": "Body",
    "Quaternius_PlatformerCharacter/Character.glb": "Body",
    "RobotExpressive/RobotExpressive.glb": "Body",
}


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("mixamorig:LeftUpLeg", ("Left", "upleg")),
        ("UpperArm.L", ("Left", "upperarm")),
        ("HumanArmature|Foot.R", ("Right", "foot")),
        ("lfemur", ("Left", "femur")),
        ("rShldr", ("Right", "shldr")),
        ("lowerback", ("", "lowerback")),  # not l + "owerback"
        ("Hips", ("", "hips")),
        ("leg_joint_L_1", ("Left", "legjoint1")),  # numbered chain names match no synonym
        ("Armature_RightHand", ("Right", "hand")),
    ],
)
def test_names_normalise_to_a_side_and_a_key(name, expected):
    assert normalise_name(name) == expected


def test_each_character_gets_its_pelvis_and_limbs(assets):
    for path, pelvis in TARGETS.items():
        sk = load_character(assets / path).skeleton
        roles = find_roles(sk)
        assert sk.names[roles["Hips"]] == pelvis, path
        pos = rest_positions(sk)
        for limb in ("UpLeg", "Leg", "Foot", "Arm", "ForeArm", "Hand"):
            left, right = roles[f"Left{limb}"], roles[f"Right{limb}"]
            # the characters face +Z, so their left is +X (glTF); the names of Cesium's joints say nothing
            assert pos[left, 0] > 0 > pos[right, 0], (path, limb)
        assert pos[roles["LeftUpLeg"], 1] > pos[roles["LeftLeg"], 1] > pos[roles["LeftFoot"], 1], path
        assert pos[roles["Head"], 1] > pos[roles["Chest"], 1] > pos[roles["Hips"], 1], path


def test_cesium_names_say_nothing_so_the_tree_maps_it(assets):
    sk = load_character(assets / "CesiumMan/CesiumMan.glb").skeleton
    roles = {r: sk.names[j] for r, j in find_roles(sk).items()}
    # the asset notes: arm_joint_L__4_ .. __2_ run from the shoulder out; leg_joint_L_1, 2, 3, 5 from the hip down
    assert (roles["LeftArm"], roles["LeftForeArm"], roles["LeftHand"]) == (
        "Skeleton_arm_joint_L__4_", "Skeleton_arm_joint_L__3_", "Skeleton_arm_joint_L__2_")  # fmt: skip
    assert [roles[f"Left{r}"] for r in ("UpLeg", "Leg", "Foot", "ToeBase")] == [
        "leg_joint_L_1", "leg_joint_L_2", "leg_joint_L_3", "leg_joint_L_5"]  # fmt: skip
    assert roles["Head"] == "Skeleton_neck_joint_2"


def _renamed(sk: Skeleton) -> Skeleton:
    return dataclasses.replace(sk, names=tuple(f"j{i}" for i in range(sk.n_nodes)))


def test_the_tree_alone_finds_what_the_names_say(assets):
    # independent truth: the zombie's names; the same skeleton with meaningless names goes by the tree only
    sk = load_character(assets / "bvh_animdrawings_zombie/zombie.bvh").skeleton
    by_name = find_roles(sk)
    by_tree = find_roles(_renamed(sk))
    limbs = [s + r for s in ("Left", "Right") for r in ("Shoulder", "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot")]
    for role in [*limbs, "Hips", "Chest", "Head", "Neck"]:
        assert by_tree[role] == by_name[role], (role, sk.names[by_tree[role]], sk.names[by_name[role]])


def test_cmu_shoulder_is_the_upper_arm_and_mixamo_shoulder_the_clavicle(assets):
    cmu = load_character(assets / "bvh_cmu_131_01_walk/131_01.bvh").skeleton
    mix = load_character(assets / "bvh_animdrawings_jesse_dance/jesse_dance.bvh").skeleton
    rc, rm = find_roles(cmu), find_roles(mix)
    assert (cmu.names[rc["LeftShoulder"]], cmu.names[rc["LeftArm"]]) == ("LeftCollar", "LeftShoulder")
    assert (mix.names[rm["LeftShoulder"]], mix.names[rm["LeftArm"]]) == ("LeftShoulder", "LeftArm")


def test_the_map_pairs_roles_and_prints_every_pair(assets):
    src = load_character(assets / "bvh_cmu_131_01_walk/131_01.bvh").skeleton
    tgt = load_character(assets / "Quaternius_Knight/KnightCharacter.glb").skeleton
    jm = build_joint_map(src, tgt)
    d = jm.as_dict()
    assert d["Hips"] == "Body" and d["LeftHip"] == "UpperLeg.L" and d["RightAnkle"] == "Foot.R"
    assert d["LeftShoulder"] == "UpperArm.L" and d["LeftCollar"] == "Shoulder.L"
    assert "LThumb" not in d  # the Knight's Thumb.L hangs from the right palm (asset notes): the tree disagrees
    text = "\n".join(jm.describe())
    for s, t in jm.pairs:
        assert s in text and t in text
    assert "PoleTarget.L" in text  # printed as kept in its bind pose


def test_overrides_replace_unmap_and_refuse_missing_joints(assets):
    src = load_character(assets / "bvh_cmu_131_01_walk/131_01.bvh").skeleton
    tgt = load_character(assets / "Quaternius_Knight/KnightCharacter.glb").skeleton
    jm = build_joint_map(src, tgt)
    changed = apply_overrides(jm, src, tgt, {"Head": None, "Neck": "Head"}, where="m.json").as_dict()
    assert "Head" not in changed and changed["Neck"] == "Head"
    assert apply_overrides(jm, src, tgt, {}, where="m.json").as_dict() == jm.as_dict()  # negative control
    with pytest.raises(DrawoverError, match=r"m\.json: 'Hipz' is not a joint of the motion; close names: Hips"):
        apply_overrides(jm, src, tgt, {"Hipz": "Body"}, where="m.json")
    with pytest.raises(DrawoverError, match=r"m\.json: 'Bodyy' is not a joint of the character; close names: Body"):
        apply_overrides(jm, src, tgt, {"Hips": "Bodyy"}, where="m.json")
    with pytest.raises(DrawoverError, match="both drive 'Body'"):
        apply_overrides(jm, src, tgt, {"Hips": "Body", "Chest": "Body"}, where="m.json")


def _legless() -> Skeleton:
    names = ("Hips", "Spine", "Neck", "Head", "LeftArm", "LeftForeArm", "RightArm", "RightForeArm")
    parents = np.array([-1, 0, 1, 2, 1, 4, 1, 6])
    off = np.array([[0, 1, 0], [0, 0.2, 0], [0, 0.3, 0], [0, 0.1, 0], [0.2, 0.25, 0], [0.3, 0, 0],
                    [-0.2, 0.25, 0], [-0.3, 0, 0]], float)  # fmt: skip
    n = len(names)
    return Skeleton(names, parents, off, np.tile([0.0, 0, 0, 1], (n, 1)), np.ones((n, 3)), np.ones(n, bool),
                    np.arange(n))  # fmt: skip


def test_a_motion_without_legs_is_refused_in_one_line(assets):
    tgt = load_character(assets / "CesiumMan/CesiumMan.glb").skeleton
    with pytest.raises(DrawoverError, match=r"^arms\.bvh: its skeleton has no legs .*LeftUpLeg") as e:
        build_joint_map(_legless(), tgt, label="arms.bvh")
    assert "\n" not in str(e.value)


def test_a_quadruped_character_is_refused_naming_it(assets):
    src = load_character(assets / "bvh_cmu_jumping_jacks/jumping_jacks.bvh").skeleton
    fox = load_character(assets / "Fox/Fox.glb").skeleton  # its forelegs look like legs; it has no head above them
    with pytest.raises(DrawoverError, match=r"^Fox\.glb: its skeleton is not an upright biped"):
        build_joint_map(src, fox, target_label="Fox.glb")
    build_joint_map(src, load_character(assets / "CesiumMan/CesiumMan.glb").skeleton)  # negative control: a biped
