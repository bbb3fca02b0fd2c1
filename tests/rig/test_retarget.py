"""Retargeting: an analytic pair with known rest offsets, the closed-form leg IK, contacts, and real pairs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from benchmarks.bench_retarget import measure
from drawover.errors import DrawoverError
from drawover.io.load import load_character
from drawover.io.motion import retarget_motion
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics
from drawover.rig.foot_contacts import detect_contacts, plant_goals, skate
from drawover.rig.limb_ik import two_bone_ik
from drawover.rig.retarget import retarget, retarget_full
from drawover.rig.skeleton import Skeleton

# a T-pose biped, facing +Z (left is +X): name, parent, offset from the parent (metres)
_BIPED = [
    ("Hips", -1, (0, 1.0, 0)), ("Spine", 0, (0, 0.15, 0)), ("Chest", 1, (0, 0.2, 0)), ("Neck", 2, (0, 0.2, 0)),
    ("Head", 3, (0, 0.1, 0)),
    ("LeftShoulder", 2, (0.05, 0.15, 0)), ("LeftArm", 5, (0.12, 0, 0)), ("LeftForeArm", 6, (0.28, 0, 0)),
    ("LeftHand", 7, (0.25, 0, 0)),
    ("RightShoulder", 2, (-0.05, 0.15, 0)), ("RightArm", 9, (-0.12, 0, 0)), ("RightForeArm", 10, (-0.28, 0, 0)),
    ("RightHand", 11, (-0.25, 0, 0)),
    ("LeftUpLeg", 0, (0.1, -0.05, 0)), ("LeftLeg", 13, (0, -0.45, 0.01)), ("LeftFoot", 14, (0, -0.42, -0.01)),
    ("LeftToeBase", 15, (0, -0.05, 0.12)),
    ("RightUpLeg", 0, (-0.1, -0.05, 0)), ("RightLeg", 17, (0, -0.45, 0.01)), ("RightFoot", 18, (0, -0.42, -0.01)),
    ("RightToeBase", 19, (0, -0.05, 0.12)),
]  # fmt: skip
_ARMS = {"LeftArm": -45.0, "RightArm": 45.0}  # the A-pose: each upper arm lowered 45 degrees about +Z


def _skeleton(names, parents, R_world, X_world) -> Skeleton:
    """A skeleton whose rest pose has the given world rotations ``(J, 3, 3)`` and positions ``(J, 3)``."""
    n = len(names)
    rot, tra = np.zeros((n, 4)), np.zeros((n, 3))
    for j, p in enumerate(parents):
        Rp, Xp = (R_world[p], X_world[p]) if p >= 0 else (np.eye(3), np.zeros(3))
        rot[j] = Rotation.from_matrix(Rp.T @ R_world[j]).as_quat()
        tra[j] = Rp.T @ (X_world[j] - Xp)
    return Skeleton(tuple(names), np.array(parents), tra, rot, np.ones((n, 3)), np.ones(n, bool), np.arange(n))


def _pair(seed: int = 0):
    """Source T-pose biped and a target: the same bones in an A-pose, every joint's axes turned at random."""
    names = [b[0] for b in _BIPED]
    parents = [b[1] for b in _BIPED]
    off = np.array([b[2] for b in _BIPED], float)
    X = np.zeros_like(off)
    for j, p in enumerate(parents):
        X[j] = off[j] + (X[p] if p >= 0 else 0.0)
    src = _skeleton(names, parents, np.tile(np.eye(3), (len(names), 1, 1)), X)
    # pose P: the arms lowered; world rotation change of every joint under an upper arm
    P = np.tile(np.eye(3), (len(names), 1, 1))
    for j in range(len(names)):
        for arm, deg in _ARMS.items():
            a = names.index(arm)
            k = j
            while k >= 0 and k != a:
                k = parents[k]
            if k == a:
                P[j] = Rotation.from_euler("z", deg, degrees=True).as_matrix()
    XP = X.copy()
    for arm in _ARMS:  # rotate each arm's joints about its shoulder point
        a = names.index(arm)
        for j in range(len(names)):
            if np.allclose(P[j], P[a]) and j >= a and not np.allclose(P[j], np.eye(3)):
                XP[j] = X[a] + P[a] @ (X[j] - X[a])
    B = Rotation.random(len(names), random_state=seed).as_matrix()  # odd bind: joint axes anywhere
    tgt = _skeleton([f"mixamorig:{n}" for n in names], parents, P @ B, XP)
    return src, tgt, P, B


def _motion(src: Skeleton, T: int = 12, seed: int = 1) -> Clip:
    rng = np.random.default_rng(seed)
    n = src.n_nodes
    big = np.array([not n_.endswith(("UpLeg", "Leg", "Foot", "ToeBase")) for n_ in src.names])
    rv = rng.normal(size=(T, n, 3)) * np.where(big, 0.6, 0.08)[None, :, None]  # arms, spine: ~35 deg; legs small
    q = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(T, n, 4)
    tra = np.broadcast_to(src.rest_translation, (T, n, 3)).copy()
    tra[:, 0] += rng.normal(size=(T, 3)) * 0.02 + np.array([0.0, 0.0, 0.05]) * np.arange(T)[:, None]
    return Clip("wave", 30.0, 0.0, q, tra, np.ones((T, n, 3)), np.zeros((T, 0)))


def test_known_rest_offsets_give_known_rotations():
    src, tgt, P, B = _pair()
    clip = _motion(src)
    res = retarget_full(src, clip, tgt, plant_feet=False)
    assert res.scale == pytest.approx(1.0) and res.ground_offset == 0.0
    assert len(res.joint_map.pairs) == src.n_nodes  # every joint maps by name through the mixamorig: prefix
    Gs = forward_kinematics(src, clip)
    Gt = forward_kinematics(tgt, res.clip)
    # the target is the source's bones, so it must be where the source is, with the source's rotations times B
    np.testing.assert_allclose(Gt[..., :3, 3], Gs[..., :3, 3], atol=1e-9)
    np.testing.assert_allclose(Gt[..., :3, :3], Gs[..., :3, :3] @ B[None], atol=1e-9)


def test_without_the_rest_offset_the_arms_would_be_45_degrees_off():
    # negative control computed here, not by the library: copy the source's world rotation change as is
    src, tgt, P, B = _pair()
    clip = _motion(src)
    Gs = forward_kinematics(src, clip)
    naive = Gs[..., :3, :3] @ (P @ B)[None]  # R_s(t) R_s0^T R_t0 with R_s0 = I
    arm = src.names.index("LeftArm")
    fore = src.names.index("LeftForeArm")
    bone_t0 = tgt.rest_translation[fore]  # the forearm's offset in the arm's (target) frame
    d_naive = np.einsum("tij,j->ti", naive[:, arm], bone_t0)
    d_src = Gs[:, fore, :3, 3] - Gs[:, arm, :3, 3]
    cos = np.sum(d_naive * d_src, -1) / np.linalg.norm(d_naive, axis=-1) / np.linalg.norm(d_src, axis=-1)
    np.testing.assert_allclose(np.degrees(np.arccos(np.clip(cos, -1, 1))), 45.0, atol=1e-6)


def test_two_bone_ik_reaches_reachable_goals_and_keeps_bone_lengths():
    rng = np.random.default_rng(3)
    T = 200
    a = rng.normal(size=(T, 3))
    b = a + rng.normal(size=(T, 3)) * 0.4
    c = b + rng.normal(size=(T, 3)) * 0.4
    l1, l2 = np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1)
    dirs = rng.normal(size=(T, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dist = np.abs(l1 - l2) + rng.uniform(0.05, 0.95, T) * (l1 + l2 - np.abs(l1 - l2))
    goal = a + dirs * dist[:, None]
    Ru, Rl = two_bone_ik(a, b, c, goal, np.tile([1.0, 0, 0], (T, 1)))
    b2 = a + np.einsum("tij,tj->ti", Ru, b - a)
    c2 = b2 + np.einsum("tij,tj->ti", Ru @ Rl, c - b)
    np.testing.assert_allclose(c2, goal, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(b2 - a, axis=1), l1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(c2 - b2, axis=1), l2, atol=1e-12)
    far = a + dirs * (l1 + l2 + 1.0)[:, None]  # out of reach: the limb points at the goal, straight
    Ru, Rl = two_bone_ik(a, b, c, far, np.tile([1.0, 0, 0], (T, 1)))
    c3 = a + np.einsum("tij,tj->ti", Ru, b - a) + np.einsum("tij,tj->ti", Ru @ Rl, c - b)
    np.testing.assert_allclose(np.linalg.norm(c3 - a, axis=1), l1 + l2, rtol=1e-5)
    cos = np.sum((c3 - a) * dirs, 1) / np.linalg.norm(c3 - a, axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)


def test_contacts_are_the_still_low_frames():
    fps, T = 30.0, 90
    x = np.zeros((T, 1, 3))
    walk = (np.arange(T) // 30) % 2 == 1  # still, moving, still
    x[:, 0, 2] = np.cumsum(np.where(walk, 0.05, 0.0))
    x[:, 0, 1] = np.where(walk, 0.15, 0.05)
    c = detect_contacts(x, fps, leg_length=0.9)
    inner = np.ones(T, bool)
    inner[[29, 30, 59, 60]] = False  # a frame where the foot starts or stops moving may go either way
    np.testing.assert_array_equal(c[inner, 0], ~walk[inner])
    goal, w = plant_goals(x, c, fps)
    assert np.all(w[c[:, 0], 0] == 1.0) and np.all(w[40:50] == 0.0)
    assert skate(x, c, fps) == 0.0 and skate(x, np.ones((T, 1), bool), fps) > 0.5


@pytest.mark.parametrize(
    ("motion", "character"),
    [
        ("bvh_cmu_131_01_walk/131_01.bvh", "Quaternius_Knight/KnightCharacter.glb"),
        ("bvh_animdrawings_jesse_dance/jesse_dance.bvh", "CesiumMan/CesiumMan.glb"),
        ("bvh_animdrawings_zombie/zombie.bvh", "RobotExpressive/RobotExpressive.glb"),
        ("bvh_cmu_135_frontkick/frontkick001.bvh", "RiggedFigure/RiggedFigure.glb"),
    ],
)
def test_real_pairs_meet_the_targets(assets, motion, character):
    src = load_character(assets / motion)
    tgt = load_character(assets / character)
    clip = src.clip(None, 30.0)
    m = measure(src, clip, tgt)
    assert m["median_deg"] <= 5.0 and m["p95_deg"] <= 15.0, m
    assert m["skate_target"] <= m["skate_source"], m
    assert m["root_pct"] <= 5.0, m
    free = measure(src, clip, tgt, plant_feet=False)  # negative control: without the IK the feet slide more
    assert free["skate_target"] > m["skate_target"], (free, m)


def test_retarget_motion_gives_the_character_a_clip_named_after_the_motion(assets):
    tgt = load_character(assets / "CesiumMan/CesiumMan.glb")
    new = retarget_motion(tgt, assets / "bvh_cmu_jumping_jacks/jumping_jacks.bvh")
    assert new.clip_names == ("jumping_jacks",) and new.mesh is tgt.mesh and new.skeleton is tgt.skeleton
    clip = new.clip(None, 30.0)
    assert clip.n_frames == 125
    motion = load_character(assets / "bvh_cmu_jumping_jacks/jumping_jacks.bvh")
    direct = retarget(motion, motion.clip(None, 30.0), tgt)
    # the keyframes sampled back at the same times are the clip retarget made
    xa = forward_kinematics(tgt.skeleton, clip)[..., :3, 3]
    xb = forward_kinematics(tgt.skeleton, direct)[..., :3, 3]
    np.testing.assert_allclose(xa, xb, atol=1e-9)


def test_retarget_motion_refuses_a_bad_map_naming_the_file(assets, tmp_path):
    tgt = load_character(assets / "CesiumMan/CesiumMan.glb")
    bad = tmp_path / "map.json"
    bad.write_text('{"LeftHip": "leg_joint_L_9"}')
    with pytest.raises(DrawoverError, match=r"map\.json: 'leg_joint_L_9' is not a joint of the character; close"):
        retarget_motion(tgt, assets / "bvh_cmu_jumping_jacks/jumping_jacks.bvh", joint_map=bad)
    bad.write_text("[1, 2]")
    with pytest.raises(DrawoverError, match=r"map\.json: must be one JSON object"):
        retarget_motion(tgt, assets / "bvh_cmu_jumping_jacks/jumping_jacks.bvh", joint_map=bad)


def test_joints_sitting_on_a_mapped_sibling_turn_with_it(assets):
    # RobotExpressive has three palms at one place under each forearm; one is the hand, the others carry fingers
    tgt = load_character(assets / "RobotExpressive/RobotExpressive.glb")
    src = load_character(assets / "bvh_cmu_jumping_jacks/jumping_jacks.bvh")
    res = retarget_full(src, src.clip(None, 30.0), tgt)
    follow = dict(res.joint_map.followers)
    assert follow["Palm1.L"] == follow["Palm2.L"] == "Palm3.L" and "Palm1.L" not in res.joint_map.target_unmapped
    sk = tgt.skeleton
    G = forward_kinematics(sk, res.clip)
    G0 = forward_kinematics(sk, Clip("rest", 30.0, 0.0, sk.rest_rotation[None], sk.rest_translation[None],
                                     sk.rest_scale[None], np.zeros((1, tgt.mesh.n_morph))))[0]  # fmt: skip
    a, b = sk.names.index("Palm1.L"), sk.names.index("Palm3.L")
    change_a = G[:, a, :3, :3] @ np.linalg.inv(G0[a, :3, :3])
    change_b = G[:, b, :3, :3] @ np.linalg.inv(G0[b, :3, :3])
    np.testing.assert_allclose(change_a, change_b, atol=1e-9)
    assert np.abs(change_b - np.eye(3)).max() > 0.1  # negative control: the hand does turn
