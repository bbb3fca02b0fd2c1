"""Loader facts: what ``load_gltf`` reads from the real assets, checked against /work/shared/assets/README.md
and each asset's SOURCE.md (counts, clips, heights, weights, morph targets, matrices, colours).

Where a fact needs the file's own data (material factors, a node matrix, a texture, raw weights), it is
decoded with the independent reference reader of ``test_gltf_oracle.py``, never with drawover's code.
"""

from __future__ import annotations

import importlib.util
import io
import re
import sys
from pathlib import Path

import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location(
    "_gltf_oracle_reference", Path(__file__).with_name("test_gltf_oracle.py")
)
oracle = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = oracle  # dataclasses look their module up there
_spec.loader.exec_module(oracle)

_CHARS: dict[str, object] = {}


def load(assets: Path, rel: str):
    if rel not in _CHARS:
        gltf_read = pytest.importorskip("drawover.io.gltf_read", reason="the glTF reader is not written yet")
        _CHARS[rel] = gltf_read.load_gltf(assets / rel)
    return _CHARS[rel]


def ref(assets: Path, rel: str) -> oracle.RefGltf:
    return oracle._ref(assets, rel)


def _posed(ch, clip) -> np.ndarray:
    from drawover.rig.skinning import pose_clip

    return pose_clip(ch, clip)


def _rest(ch):
    from drawover.rig.clip import rest_clip

    return rest_clip(ch.skeleton, ch.mesh.n_morph)


def _srgb(c: np.ndarray) -> np.ndarray:
    """Linear light -> sRGB encoding (IEC 61966-2-1)."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(np.maximum(c, 0.0031308), 1 / 2.4) - 0.055)


# --------------------------------------------------------------------------------------------------
# Counts (README.md table, SOURCE.md "Content")
# --------------------------------------------------------------------------------------------------

# file: (vertices, triangles, joints, skinned vertices, parts)
COUNTS = {
    "SimpleSkin/SimpleSkin.gltf": (10, 8, 2, 10, 1),
    "RiggedSimple/RiggedSimple.glb": (160, 188, 2, 160, 1),
    "RiggedSimple/glTF/RiggedSimple.gltf": (160, 188, 2, 160, 1),
    "RiggedFigure/RiggedFigure.glb": (370, 256, 19, 370, 1),
    "CesiumMan/CesiumMan.glb": (3273, 4672, 19, 3273, 1),
    "Fox/Fox.glb": (1728, 576, 24, 1728, 1),
    "Fox/glTF/Fox.gltf": (1728, 576, 24, 1728, 1),
    # 40 vertices / 76 triangles instanced by 84 nodes with 84 skins of 10 (distinct) joints each
    "RecursiveSkeletons/RecursiveSkeletons.glb": (40 * 84, 76 * 84, 840, 40 * 84, 84),
    # 14 meshes / 19 primitives; only Hand.R and Hand.L (1,108 vertices) are skinned, 12 meshes are rigid parts
    "RobotExpressive/RobotExpressive.glb": (7214, 3237, 43, 1108, 19),
    "Quaternius_Knight/KnightCharacter.glb": (2058, 956, 31, 2058, 3),
    "Quaternius_PlatformerCharacter/Character.glb": (1895, 2908, 29, 1895, 11),
}
ALL = list(COUNTS)

# SOURCE.md "Influences per vertex": number of vertices with 1, 2, 3, 4 non-zero weights
INFLUENCES = {
    "SimpleSkin/SimpleSkin.gltf": [4, 6, 0, 0],
    "RiggedSimple/RiggedSimple.glb": [128, 32, 0, 0],
    "RiggedFigure/RiggedFigure.glb": [36, 127, 117, 90],
    "CesiumMan/CesiumMan.glb": [458, 1678, 717, 420],
    "Fox/Fox.glb": [772, 917, 33, 6],
    "RecursiveSkeletons/RecursiveSkeletons.glb": [3360, 0, 0, 0],
    "Quaternius_Knight/KnightCharacter.glb": [593, 714, 272, 479],
    "Quaternius_PlatformerCharacter/Character.glb": [803, 431, 357, 304],
}


@pytest.mark.parametrize("rel", ALL)
def test_counts(assets: Path, rel: str) -> None:
    ch = load(assets, rel)
    n_v, n_f, n_j, n_skinned, n_parts = COUNTS[rel]
    m = ch.mesh
    assert (m.n_vertices, m.n_faces, int(ch.skeleton.is_joint.sum()), len(m.parts)) == (n_v, n_f, n_j, n_parts)
    assert sum(p.vertex_stop - p.vertex_start for p in m.parts if p.skinned) == n_skinned
    assert m.positions.shape == (n_v, 3) and m.faces.shape == (n_f, 3) and m.colors.shape == (n_v, 4)
    assert m.faces.min() >= 0 and m.faces.max() < n_v
    assert sum(p.face_stop - p.face_start for p in m.parts) == n_f
    for p in m.parts:  # each part's faces index its own vertices
        f = m.faces[p.face_start : p.face_stop]
        assert f.min() >= p.vertex_start and f.max() < p.vertex_stop


@pytest.mark.parametrize("rel", ["Fox/Fox.glb", "Fox/glTF/Fox.gltf"])
def test_fox_is_non_indexed(assets: Path, rel: str) -> None:
    """1,728 vertices = 576 triangles x 3, no index accessor: triangle i is vertices 3i, 3i+1, 3i+2."""
    r = ref(assets, rel)
    assert r.g.meshes[0].primitives[0].indices is None
    np.testing.assert_array_equal(load(assets, rel).mesh.faces, np.arange(1728).reshape(576, 3))


def test_recursive_skeletons_mesh_instanced_84_times(assets: Path) -> None:
    rel = "RecursiveSkeletons/RecursiveSkeletons.glb"
    m = load(assets, rel).mesh
    assert {p.mesh_index for p in m.parts} == {0} and len({p.node for p in m.parts}) == 84
    first = m.positions[m.parts[0].vertex_start : m.parts[0].vertex_stop]
    for p in m.parts:
        np.testing.assert_array_equal(m.positions[p.vertex_start : p.vertex_stop], first)
        np.testing.assert_array_equal(m.faces[p.face_start : p.face_stop] - p.vertex_start, m.faces[:76])


@pytest.mark.parametrize("rel", list(INFLUENCES))
def test_influences_per_vertex(assets: Path, rel: str) -> None:
    m = load(assets, rel).mesh
    n = (m.bone_weight > 0).sum(axis=1)
    assert np.bincount(n, minlength=5)[1:5].tolist() == INFLUENCES[rel]


@pytest.mark.parametrize("rel", ALL)
def test_weights_sum_to_one(assets: Path, rel: str) -> None:
    m = load(assets, rel).mesh
    assert np.all(m.bone_weight >= 0)
    np.testing.assert_allclose(m.bone_weight.sum(axis=1), 1.0, atol=1e-9)
    assert m.bone_index.min() >= 0 and m.bone_index.max() < m.n_bones
    np.testing.assert_allclose(m.dense_weights().sum(axis=1), 1.0, atol=1e-9)


def test_robot_unnormalised_weights_are_renormalised(assets: Path) -> None:
    """SOURCE.md: 752 of the 1,108 skinned vertices have weight sums between 1.0 and 1.755."""
    rel = "RobotExpressive/RobotExpressive.glb"
    r, m = ref(assets, rel), load(assets, rel).mesh
    raw = []
    for inst in oracle.ref_instances(r):
        if inst.skinned:
            prim = r.g.meshes[inst.mesh].primitives[inst.primitive]
            raw.append(r.accessor(prim.attributes.WEIGHTS_0))
    raw = np.concatenate(raw)
    sums = raw.sum(axis=1)
    assert len(raw) == 1108 and int((sums > 1.0 + 1e-6).sum()) == 752 and sums.max() == pytest.approx(1.755, abs=1e-3)
    skinned = np.concatenate([np.arange(p.vertex_start, p.vertex_stop) for p in m.parts if p.skinned])
    np.testing.assert_allclose(m.bone_weight.sum(axis=1), 1.0, atol=1e-9)
    # the same weights, divided by their sum (compare each row's sorted values)
    got = np.sort(m.bone_weight[skinned], axis=1)
    np.testing.assert_allclose(got, np.sort(raw / sums[:, None], axis=1), atol=1e-7)
    rigid = np.concatenate([np.arange(p.vertex_start, p.vertex_stop) for p in m.parts if not p.skinned])
    assert len(rigid) == 6106
    np.testing.assert_allclose(m.bone_weight[rigid].max(axis=1), 1.0)  # a rigid part: weight 1 on its node
    for p in m.parts:
        if not p.skinned:
            b = m.bone_index[p.vertex_start : p.vertex_stop, m.bone_weight[p.vertex_start].argmax()]
            assert set(m.bone_node[np.unique(b)]) == {p.node}


# --------------------------------------------------------------------------------------------------
# Clips (SOURCE.md "animations")
# --------------------------------------------------------------------------------------------------

KNIGHT_CLIPS = {
    "Death": 1.42, "Idle": 3.33, "Idle_swordLeft": 3.33, "Idle_swordRight": 3.33, "Jump": 1.21, "Roll": 1.25,
    "Roll_sword": 1.25, "Run": 0.83, "Run_swordAttack": 0.83, "Run_swordRight": 0.83, "swordAttackJump": 1.17,
    "Walking": 1.25,
}  # fmt: skip
PLATFORMER_CLIPS = {
    "Death": 0.96, "Duck": 2.08, "HitReact": 0.75, "Idle": 2.08, "Idle_Gun": 2.08, "Idle_Shoot": 0.71, "Jump": 0.46,
    "Jump_Idle": 0.63, "Jump_Land": 0.46, "No": 2.08, "Punch": 1.08, "Run": 0.71, "Run_Gun": 0.71, "Run_Shoot": 0.71,
    "Walk": 1.25, "Walk_Gun": 1.25, "Wave": 2.08, "Yes": 2.08,
}  # fmt: skip
ROBOT_CLIPS = {
    "Dance": 3.33, "Death": 0.96, "Idle": 3.33, "Jump": 0.71, "No": 1.67, "Punch": 0.83, "Running": 0.96,
    "Sitting": 0.42, "Standing": 0.42, "ThumbsUp": 1.58, "Walking": 0.96, "WalkJump": 0.83, "Wave": 1.83, "Yes": 1.67,
}  # fmt: skip
# file: ([(name or None, start, end)], decimals of the SOURCE.md figures)
CLIPS = {
    "SimpleSkin/SimpleSkin.gltf": ([(None, 0.0, 5.5)], 3),
    "RiggedSimple/RiggedSimple.glb": ([(None, 1 / 24, 2.083)], 3),
    "RiggedSimple/glTF/RiggedSimple.gltf": ([(None, 1 / 24, 2.083)], 3),
    "RiggedFigure/RiggedFigure.glb": ([(None, 0.0, 1.25)], 3),
    "CesiumMan/CesiumMan.glb": ([(None, 1 / 24, 2.0)], 4),
    "Fox/Fox.glb": ([("Survey", 0.0, 3.417), ("Walk", 0.0, 0.708), ("Run", 0.0, 1.158)], 3),
    "Fox/glTF/Fox.gltf": ([("Survey", 0.0, 3.417), ("Walk", 0.0, 0.708), ("Run", 0.0, 1.158)], 3),
    "RecursiveSkeletons/RecursiveSkeletons.glb": ([("Track0", 0.0, 2.0)], 3),
    "RobotExpressive/RobotExpressive.glb": ([(k, 0.0, v) for k, v in ROBOT_CLIPS.items()], 2),
    "Quaternius_Knight/KnightCharacter.glb": ([(f"HumanArmature|{k}", 0.0, v) for k, v in KNIGHT_CLIPS.items()], 2),
    "Quaternius_PlatformerCharacter/Character.glb": (
        [(f"CharacterArmature|{k}", 0.0, v) for k, v in PLATFORMER_CLIPS.items()],
        2,
    ),
}


@pytest.mark.parametrize("rel", ALL)
def test_clip_names_and_durations(assets: Path, rel: str) -> None:
    ch = load(assets, rel)
    expected, decimals = CLIPS[rel]
    assert len(ch.animations) == len(expected)
    half = 0.5 * 10.0**-decimals + 1e-9
    for a, (name, start, end) in zip(ch.animations, expected, strict=True):
        if name is not None:
            assert a.name == name
        assert a.start == pytest.approx(start, abs=1e-6)
        assert a.end == pytest.approx(end, abs=half), a.name
        assert a.duration == pytest.approx(end - start, abs=half + 1e-6), a.name
    if expected[0][0] is not None:
        assert ch.clip_names == tuple(e[0] for e in expected)
        assert ch.animation(expected[-1][0]) is ch.animations[-1]  # by name


def test_cesium_man_clip_timing(assets: Path) -> None:
    """One clip, 48 keys at 24 fps: t = 1/24 ... 2.0 s. Frame k of a clip lies at start + k / fps."""
    ch = load(assets, "CesiumMan/CesiumMan.glb")
    assert len(ch.animations) == 1
    a = ch.animations[0]
    assert a.start == pytest.approx(1 / 24, abs=1e-6) and a.end == pytest.approx(2.0, abs=1e-6)
    clip = ch.clip(0, 24.0)
    assert clip.n_frames == 48
    # (the first key is float32 1/24 = 0.04166662; frame k is at that start + k / fps)
    np.testing.assert_allclose(clip.times, a.start + np.arange(48) / 24, atol=1e-9)
    np.testing.assert_allclose(clip.times, 1 / 24 + np.arange(48) / 24, atol=1e-6)
    assert clip.times[-1] == pytest.approx(2.0, abs=1e-6)
    # its frames hold the keyframe values (48 keys at exactly these times)
    r = ref(assets, "CesiumMan/CesiumMan.glb")
    anim = r.g.animations[0]
    ch0 = anim.channels[0]
    keys = r.accessor(anim.samplers[ch0.sampler].input)[:, 0]
    np.testing.assert_allclose(keys, clip.times, atol=1e-6)


# --------------------------------------------------------------------------------------------------
# Shape of the posed characters
# --------------------------------------------------------------------------------------------------


def test_cesium_man_upright_about_1_5_m_at_every_frame(assets: Path) -> None:
    from drawover.rig.fk import forward_kinematics

    ch = load(assets, "CesiumMan/CesiumMan.glb")
    clip = ch.clip(0, 24.0)
    v = _posed(ch, clip)
    ext = v.max(axis=1) - v.min(axis=1)  # (T, 3)
    assert np.all((ext[:, 1] >= 1.40) & (ext[:, 1] <= 1.60)), ext[:, 1]
    assert np.all(ext[:, 1] > ext[:, 0]) and np.all(ext[:, 1] > ext[:, 2])  # +Y is the tall axis
    assert np.all(np.abs(v[..., 1].min(axis=1)) < 0.1)  # standing on y = 0, not below or above it
    g = forward_kinematics(ch.skeleton, clip)
    sk = ch.skeleton
    head = g[:, sk.index("Skeleton_neck_joint_2"), 1, 3]
    feet = g[:, [sk.index("leg_joint_L_5"), sk.index("leg_joint_R_5")], 1, 3]
    assert np.all(head[:, None] > feet + 0.7)
    # the head's vertices (top 5 %) stay above the feet's (bottom 5 %) at every frame
    top = np.quantile(v[..., 1], 0.95, axis=1)
    bottom = np.quantile(v[..., 1], 0.05, axis=1)
    assert np.all(top - bottom > 1.0)
    # rest pose: arms spread, about 1.51 m
    r = _posed(ch, _rest(ch))[0]
    assert r[:, 1].max() - r[:, 1].min() == pytest.approx(1.51, abs=0.02)


def _fox_dominant_node(ch) -> np.ndarray:
    m = ch.mesh
    k = m.bone_weight.argmax(axis=1)
    return m.bone_node[m.bone_index[np.arange(m.n_vertices), k]]


@pytest.mark.parametrize("rel", ["Fox/Fox.glb", "Fox/glTF/Fox.gltf"])
def test_fox_walk_keeps_four_feet_below_the_body(assets: Path, rel: str) -> None:
    from drawover.rig.fk import forward_kinematics

    ch = load(assets, rel)
    sk = ch.skeleton
    names = list(sk.names)
    # hind feet are b_*Foot02*, the front paws b_*Hand* (the fox rig names its forelegs as arms)
    feet = [n for n in names if re.fullmatch(r"b_(Left|Right)(Foot02|Hand)_\d+", n)]
    assert len(feet) == 4, names
    body = [sk.index(n) for n in ("b_Hip_01", "b_Spine01_02", "b_Spine02_03")]
    clip = ch.clip("Walk", 48.0)
    g = forward_kinematics(sk, clip)
    y = g[..., 1, 3]
    body_low = y[:, body].min(axis=1)
    for f in feet:
        assert np.all(y[:, sk.index(f)] < body_low - 15.0), f  # the fox is 79 units tall, its hip ~ 40 up
    v = _posed(ch, clip)
    dom = _fox_dominant_node(ch)
    feet_idx = [sk.index(f) for f in feet]
    body_v = np.isin(dom, body)
    for f in feet_idx:
        sel = dom == f
        assert sel.sum() > 10
        assert np.all(v[:, sel, 1].max(axis=1) < v[:, body_v, 1].min(axis=1))  # whole paw below the body's belly
    lowest = v[..., 1].argmin(axis=1)
    assert set(dom[lowest]) <= set(feet_idx)  # at every frame the lowest point is on a paw
    assert np.all(np.abs(v[..., 1].min(axis=1)) < 3.0)  # and near the ground
    ext = v.max(axis=1) - v.min(axis=1)
    assert np.all(ext[:, 2] > ext[:, 1])  # a quadruped: longer (z) than tall


@pytest.mark.parametrize(
    ("rel", "height"),
    [("Quaternius_Knight/KnightCharacter.glb", 5.6), ("Quaternius_PlatformerCharacter/Character.glb", 3.55)],
)
def test_quaternius_skinned_node_transform_is_ignored(assets: Path, rel: str, height: float) -> None:
    """The skinned node's rotation -90 deg X and scale 100 must not reach the vertices (rest height 5.6 / 3.55)."""
    ch = load(assets, rel)
    r = _posed(ch, _rest(ch))[0]
    ext = r.max(axis=0) - r.min(axis=0)
    assert ext[1] == pytest.approx(height, rel=0.02)
    assert ext[1] == ext.max()  # upright, +Y
    assert abs(r[:, 1].min()) < 0.05 * height  # feet on the ground
    idle = [i for i, a in enumerate(ch.animations) if a.name.endswith("|Idle")][0]
    v = _posed(ch, ch.clip(idle, 24.0))
    h = v[..., 1].max(axis=1) - v[..., 1].min(axis=1)
    assert np.all((h > 0.9 * height) & (h < 1.1 * height))
    # the file really does carry the transform that must be ignored
    r_ = ref(assets, rel)
    skinned_nodes = [n for n in r_.g.nodes if n.skin is not None]
    assert all(np.allclose(n.scale, 100.0) for n in skinned_nodes)


def test_robot_expressive_height_and_rigid_parts(assets: Path) -> None:
    ch = load(assets, "RobotExpressive/RobotExpressive.glb")
    r = _posed(ch, _rest(ch))[0]
    assert r[:, 1].max() - r[:, 1].min() == pytest.approx(4.4, abs=0.1)
    # hands (skinned) sit at the ends of the arms (rigid): each hand's centre is near an arm part
    parts = {p.name: p for p in ch.mesh.parts}
    for hand, arm in (("Hand.R", "Arm.R"), ("Hand.L", "Arm.L")):
        hp = [p for p in ch.mesh.parts if p.name == hand]
        hv = np.concatenate([r[p.vertex_start : p.vertex_stop] for p in hp])
        av = r[parts[arm].vertex_start : parts[arm].vertex_stop]
        gap = np.linalg.norm(hv[:, None, :] - av[None, :, :], axis=-1).min()
        assert gap < 0.3, (hand, arm, gap)


# --------------------------------------------------------------------------------------------------
# Morph targets (RobotExpressive Head)
# --------------------------------------------------------------------------------------------------


def test_robot_head_morph_targets_driven_by_clips(assets: Path) -> None:
    rel = "RobotExpressive/RobotExpressive.glb"
    ch, r = load(assets, rel), ref(assets, rel)
    m = ch.mesh
    assert m.n_morph == 3
    assert m.morph_names == ("Angry", "Surprised", "Sad")  # mesh.extras.targetNames
    np.testing.assert_array_equal(m.morph_default, 0.0)
    head_node = [i for i, n in enumerate(r.g.nodes) if n.mesh == 2]
    assert r.g.meshes[2].name == "Head" and len(head_node) == 1
    assert set(ch.skeleton.source_index[m.morph_node].tolist()) == {head_node[0]}
    head = np.zeros(m.n_vertices, dtype=bool)
    for p in m.parts:
        if p.mesh_index == 2:
            head[p.vertex_start : p.vertex_stop] = True
    assert head.sum() > 0
    assert np.all(m.morph_positions[:, ~head] == 0)
    assert np.all(np.abs(m.morph_positions[:, head]).max(axis=1) > 0)
    # each target's deltas are the file's, primitive by primitive
    for p in m.parts:
        if p.mesh_index == 2:
            for k, target in enumerate(r.g.meshes[2].primitives[p.primitive_index].targets):
                np.testing.assert_allclose(
                    m.morph_positions[k, p.vertex_start : p.vertex_stop], r.accessor(target["POSITION"]), atol=1e-9
                )
    # every clip has a weights channel on the Head node, and clip.morph_weights is its reference sampling.
    # (In this file all 14 channels hold zeros: the clips "drive" the expressions to neutral. The oracle
    # test_morph_targets_match_reference poses non-zero weights.)
    for ai, anim in enumerate(r.g.animations):
        (wch,) = [c for c in anim.channels if c.target.path == "weights"]
        assert wch.target.node == head_node[0]
        smp = anim.samplers[wch.sampler]
        times = r.accessor(smp.input)[:, 0]
        vals = r.accessor(smp.output).reshape(len(times), -1)
        assert vals.shape[1] == 3
        clip = ch.clip(ai, 30.0)
        assert clip.morph_weights.shape == (clip.n_frames, 3)
        expected = np.stack([oracle.ref_sample(times, vals, "LINEAR", "weights", t) for t in clip.times])
        np.testing.assert_allclose(clip.morph_weights, expected, atol=1e-6, err_msg=anim.name)
    # and weights move the face only: Head vertices shift, nothing else does
    from drawover.rig.fk import forward_kinematics
    from drawover.rig.skinning import skin_vertices

    one = ch.clip("Wave", 30.0).frames([10])
    g = forward_kinematics(ch.skeleton, one)
    without = skin_vertices(m, g, one.morph_weights)[0]
    for k in range(3):
        w = np.zeros((1, 3))
        w[0, k] = 1.0
        moved = np.linalg.norm(skin_vertices(m, g, w)[0] - without, axis=1)
        assert moved[head].max() > 1e-3 and moved[~head].max() == 0, m.morph_names[k]


# --------------------------------------------------------------------------------------------------
# Nodes given by a matrix (RiggedSimple `Bone`, the Z_UP roots)
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("rel", ["RiggedSimple/RiggedSimple.glb", "RiggedSimple/glTF/RiggedSimple.gltf"])
def test_matrix_joint_poses_right(assets: Path, rel: str) -> None:
    from drawover.rig.fk import forward_kinematics

    ch, r = load(assets, rel), ref(assets, rel)
    sk = ch.skeleton
    bone = [i for i, n in enumerate(r.g.nodes) if n.name == "Bone"][0]
    assert r.g.nodes[bone].matrix is not None and not np.allclose(r.g.nodes[bone].matrix, np.eye(4).ravel())
    # its world matrix: the product of the column-major matrices down the chain
    chain, i = [], bone
    while i >= 0:
        chain.append(i)
        i = int(r.parent[i])
    world = np.eye(4)
    for i in reversed(chain):
        world = world @ np.array(r.g.nodes[i].matrix, dtype=np.float64).reshape(4, 4).T
    g_rest = forward_kinematics(sk, _rest(ch))[0]
    j = sk.index("Bone")
    assert sk.source_index[j] == bone and sk.is_joint[j]
    np.testing.assert_allclose(g_rest[j], world, atol=1e-6)
    # and the animated child Bone.001 (TRS) follows it at every frame
    j1 = sk.index("Bone.001")
    clip = ch.clip(0, 24.0)
    g = forward_kinematics(sk, clip)
    for k in (0, clip.n_frames // 2, clip.n_frames - 1):
        pose = oracle.ref_pose(r, 0, float(clip.times[k]))
        np.testing.assert_allclose(g[k, j1], pose.world[int(sk.source_index[j1])], atol=1e-6)
        np.testing.assert_allclose(g[k, j], world, atol=1e-6)  # Bone itself is not animated
    # the cylinder bends: its top half moves with Bone.001, far from the rest pose at some frame
    v = _posed(ch, clip)
    assert np.abs(v - v[:1]).max() > 0.5


# --------------------------------------------------------------------------------------------------
# Colours
# --------------------------------------------------------------------------------------------------


def _texture_sample(r: oracle.RefGltf, uv: np.ndarray) -> np.ndarray:
    """Bilinear sample (REPEAT wrap, glTF UV origin top-left) of material 0's base-colour image. ``(V, 4)``."""
    from PIL import Image

    tex = r.g.textures[r.g.materials[0].pbrMetallicRoughness.baseColorTexture.index]
    sampler = r.g.samplers[tex.sampler]
    assert sampler.wrapS == sampler.wrapT == 10497  # REPEAT
    im = r.g.images[tex.source]
    if im.bufferView is not None:
        view = r.g.bufferViews[im.bufferView]
        start = view.byteOffset or 0
        data = r.buffer(view.buffer)[start : start + view.byteLength]
    else:
        data = (r.path.parent / im.uri).read_bytes()
    img = np.asarray(Image.open(io.BytesIO(data)).convert("RGBA"), dtype=np.float64) / 255.0
    h, w = img.shape[:2]
    x = uv[:, 0] * w - 0.5
    y = uv[:, 1] * h - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]

    def px(yy, xx):
        return img[np.mod(yy, h), np.mod(xx, w)]

    top = px(y0, x0) * (1 - fx) + px(y0, x0 + 1) * fx
    bot = px(y0 + 1, x0) * (1 - fx) + px(y0 + 1, x0 + 1) * fx
    return top * (1 - fy) + bot * fy


@pytest.mark.parametrize("rel", ["CesiumMan/CesiumMan.glb", "Fox/Fox.glb", "Fox/glTF/Fox.gltf"])
def test_colours_come_from_the_texture(assets: Path, rel: str) -> None:
    ch, r = load(assets, rel), ref(assets, rel)
    c = ch.mesh.colors
    assert np.all((c >= 0) & (c <= 1))
    assert len(np.unique(np.round(c[:, :3], 3), axis=0)) > 20  # not all one colour
    assert c[:, :3].std(axis=0).max() > 0.05
    prim = r.g.meshes[0].primitives[0]
    uv = r.accessor(prim.attributes.TEXCOORD_0)
    assert ch.mesh.uv is not None
    np.testing.assert_allclose(ch.mesh.uv, uv, atol=1e-7)
    factor = np.array(r.g.materials[0].pbrMetallicRoughness.baseColorFactor)
    np.testing.assert_allclose(factor, 1.0)  # so the colour is the texture's own (sRGB) colour
    expected = _texture_sample(r, uv)
    err = np.abs(c[:, :3] - expected[:, :3]).max(axis=1)
    # sampling details (filter in sRGB or linear light) may differ by a little, and a lot only at texel edges
    assert np.median(err) < 0.01 and np.mean(err < 0.05) > 0.9, (np.median(err), np.mean(err < 0.05))


@pytest.mark.parametrize(
    ("rel", "n_materials"),
    [
        ("Quaternius_Knight/KnightCharacter.glb", 3),
        ("RobotExpressive/RobotExpressive.glb", 3),
        ("Quaternius_PlatformerCharacter/Character.glb", 6),
    ],
)
def test_colours_come_from_material_factors(assets: Path, rel: str, n_materials: int) -> None:
    """Flat-colour materials: each part has its material's baseColorFactor (linear), stored sRGB-encoded."""
    ch, r = load(assets, rel), ref(assets, rel)
    m = ch.mesh
    assert len(r.g.materials) == n_materials
    assert len(np.unique(np.round(m.colors, 6), axis=0)) == n_materials  # 3 materials -> 3 distinct colours
    insts = oracle.ref_instances(r)
    assert len(insts) == len(m.parts)
    for p, inst in zip(m.parts, insts, strict=True):
        mat = r.g.materials[r.g.meshes[inst.mesh].primitives[inst.primitive].material]
        assert p.material == mat.name
        f = np.array(mat.pbrMetallicRoughness.baseColorFactor, dtype=np.float64)
        got = m.colors[p.vertex_start : p.vertex_stop]
        np.testing.assert_allclose(got[:, :3], np.broadcast_to(_srgb(f[:3]), got[:, :3].shape), atol=2e-3)
        np.testing.assert_allclose(got[:, 3], f[3], atol=1e-6)


@pytest.mark.parametrize("rel", ["SimpleSkin/SimpleSkin.gltf", "RecursiveSkeletons/RecursiveSkeletons.glb"])
def test_colours_without_material_or_texture(assets: Path, rel: str) -> None:
    """SimpleSkin has no material (glTF default: white); RecursiveSkeletons' COLOR_0 is all white (255/255)."""
    np.testing.assert_allclose(load(assets, rel).mesh.colors, 1.0, atol=1e-6)
