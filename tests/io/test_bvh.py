"""BVH reader: the six real clips against truths computed here independently, and broken files.

The independent truths: counts from the assets README, OFFSETs and raw channel values read back from the
file with a few regular expressions and ``np.loadtxt`` (not the reader), Euler angles turned into
rotations by scipy, and geometry that no rotation can change (bone lengths).
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from drawover.errors import BadFileError
from drawover.geometry.transforms import euler_to_matrix, quat_to_matrix
from drawover.io.bvh import euler_to_quat, load_bvh, read_bvh, rest_world_transforms
from drawover.rig.animation import sample_animation
from drawover.rig.character import Character
from drawover.rig.fk import forward_kinematics

# file, joints, frames, fps, End Sites (README / SOURCE.md), up axis, metres per unit (None: unknown unit)
FILES = {
    "131_01": ("bvh_cmu_131_01_walk/131_01.bvh", 31, 994, 120, 7, "y", 0.056444),
    "pirouette": ("bvh_cmu_pirouette_dance/pirouette.bvh", 43, 592, 120, 14, "y", 0.01),
    "jumping_jacks": ("bvh_cmu_jumping_jacks/jumping_jacks.bvh", 31, 125, 30, 7, "y", 0.056444),
    "frontkick": ("bvh_cmu_135_frontkick/frontkick001.bvh", 19, 1316, 120, 0, "z", 0.0254),
    "zombie": ("bvh_animdrawings_zombie/zombie.bvh", 27, 779, 30, 7, "z", None),
    "jesse": ("bvh_animdrawings_jesse_dance/jesse_dance.bvh", 60, 1007, 100, 13, "y", 0.01),
}
C_ZUP = Rotation.from_euler("x", -90, degrees=True)  # +Z -> +Y


# ---------------------------------------------------------------------------------------------------------------------
# an independent mini-parser: just enough regular expressions to read the numbers back


def _raw(path: Path) -> dict:
    text = path.read_text()
    head, motion = re.split(r"^\s*MOTION\s*$", text, maxsplit=1, flags=re.M)
    offsets = np.array(re.findall(r"OFFSET\s+(\S+)\s+(\S+)\s+(\S+)", head), dtype=float)
    joints, channels = [], []
    for line in head.splitlines():
        if m := re.match(r"\s*(?:ROOT|JOINT)\s+(\S+)", line):
            joints.append(m.group(1))
        elif m := re.match(r"\s*CHANNELS\s+\d+\s+(.*)$", line):
            channels.append((joints[-1], m.group(1).split()))
    data = re.split(r"Frame Time:.*\n", motion, maxsplit=1)[1]
    values = np.loadtxt(io.StringIO(data), ndmin=2)
    layout, col = {}, 0
    for name, chans in channels:
        layout[name] = (col, chans)
        col += len(chans)
    return {"offsets": offsets, "joints": joints, "layout": layout, "values": values}


def _read(assets: Path, key: str, **kw):
    return read_bvh(assets / FILES[key][0], **kw)


@pytest.fixture(scope="module", params=list(FILES))
def case(request, assets):
    key = request.param
    skeleton, animation, info = _read(assets, key)
    return key, skeleton, animation, info, _raw(assets / FILES[key][0])


# ---------------------------------------------------------------------------------------------------------------------
# the six real clips


def test_counts_and_timing(case):
    key, sk, anim, info, raw = case
    _, n_joints, n_frames, fps, n_ends, _, _ = FILES[key]
    assert int(sk.is_joint.sum()) == n_joints == len(raw["joints"])
    assert sk.n_nodes == n_joints + n_ends
    assert info.n_frames == n_frames == len(raw["values"])
    assert info.fps == pytest.approx(fps, abs=1e-9)
    assert anim.name == Path(FILES[key][0]).stem
    for ch in anim.channels:
        assert ch.times.dtype == np.float64 and ch.values.dtype == np.float64
        assert len(ch.times) == n_frames and ch.interpolation == "LINEAR"
        np.testing.assert_allclose(ch.times, np.arange(n_frames) / fps, atol=1e-12)
    # every file joint has a rotation channel; only the root is translated (frontkick's thorax/head ignored)
    assert {c.node for c in anim.channels if c.path == "rotation"} == set(sk.joint_indices.tolist())
    assert [c.node for c in anim.channels if c.path == "translation"] == [0]
    # sampling at the file's rate gives exactly its frames
    assert sample_animation(anim, sk, info.fps).n_frames == n_frames


def test_nodes_end_sites_and_order(case):
    key, sk, _, _, raw = case
    joint_names = [n for n, j in zip(sk.names, sk.is_joint, strict=True) if j]
    assert joint_names == raw["joints"]
    assert np.all(sk.parents < np.arange(sk.n_nodes))
    ends = np.flatnonzero(~sk.is_joint)
    for e in ends:
        assert sk.names[e] == sk.names[sk.parents[e]] + "_end"
        assert sk.source_index[e] == -1
    np.testing.assert_array_equal(sk.source_index[sk.is_joint], np.arange(len(joint_names)))


def test_units(case):
    key, sk, _, info, raw = case
    scale = FILES[key][6]
    if scale is None:  # unknown unit: scaled to a nominal 1.7 m figure
        assert info.units == "normalised" and info.rest_height == pytest.approx(1.7)
    else:
        assert info.unit_scale == pytest.approx(scale)
    assert info.units_auto and info.up_axis == FILES[key][5]
    lengths = np.linalg.norm(raw["offsets"], axis=1) * info.unit_scale
    np.testing.assert_allclose(np.linalg.norm(sk.rest_translation, axis=1), lengths, atol=1e-12)


def test_bone_lengths_survive_motion(case):
    """FK bone lengths equal |OFFSET| x unit scale at every sampled frame: rotations cannot change them."""
    key, sk, anim, info, raw = case
    frames = np.unique(np.linspace(0, info.n_frames - 1, 7).astype(int))
    clip = sample_animation(anim, sk, info.fps, times=frames * info.frame_time)
    P = forward_kinematics(sk, clip)[:, :, :3, 3]
    kids = np.arange(1, sk.n_nodes)
    got = np.linalg.norm(P[:, kids] - P[:, sk.parents[kids]], axis=-1)
    want = np.linalg.norm(raw["offsets"][kids], axis=1) * info.unit_scale
    np.testing.assert_allclose(got, np.broadcast_to(want, got.shape), atol=1e-9)


def test_rest_pose_is_an_upright_human(case):
    key, sk, _, info, _ = case
    P = rest_world_transforms(sk)[:, :3, 3]
    height = np.ptp(P[:, 1])
    assert 1.3 <= height <= 2.0
    assert height == pytest.approx(info.rest_height)
    lower = [n.lower() for n in sk.names]
    head = lower.index("head")
    assert P[head, 1] > P[0, 1] + 0.15 * height  # head above the hips
    feet = [i for i, n in enumerate(lower) if re.search("foot|toe|ankle", n)]
    assert np.min(P[feet, 1]) - np.min(P[:, 1]) < 0.08 * height  # the feet are the lowest points
    assert np.ptp(P[:, 1]) >= np.ptp(P[:, 2])  # taller than deep: Y is up


def test_euler_channels_match_scipy(case):
    """Every joint's rotation at a few frames, rebuilt from the raw channel values with scipy."""
    key, sk, anim, info, raw = case
    frames = np.array([0, 1, info.n_frames // 2, info.n_frames - 1])
    clip = sample_animation(anim, sk, info.fps, times=frames * info.frame_time)
    zup = FILES[key][5] == "z"
    checked_orders = set()
    for name, (col, chans) in raw["layout"].items():  # loop over joints
        rot = [(c[0], col + k) for k, c in enumerate(chans) if c.endswith("rotation")]
        order = "".join(a for a, _ in rot)
        checked_orders.add(order)
        R = Rotation.from_euler(order.upper(), raw["values"][frames][:, [c for _, c in rot]], degrees=True)
        if zup:
            R = C_ZUP * R * C_ZUP.inv()
        q = clip.rotation[:, sk.index(name)]
        dots = np.abs(np.sum(q * R.as_quat(), axis=1))
        np.testing.assert_allclose(dots, 1.0, atol=1e-9, err_msg=f"{key} {name} {order}")
    if key in ("131_01", "jumping_jacks"):
        assert checked_orders == {"ZYX", "ZXY"}
    if key == "zombie":
        assert checked_orders == {"XYZ", "YXZ"}


def test_root_positions(case):
    key, sk, anim, info, raw = case
    col, chans = raw["layout"][raw["joints"][0]]
    assert chans[:3] == ["Xposition", "Yposition", "Zposition"]
    p = raw["values"][:, col : col + 3] * info.unit_scale
    if FILES[key][5] == "z":
        p = C_ZUP.apply(p)
    tr = next(c for c in anim.channels if c.path == "translation" and c.node == 0)
    np.testing.assert_allclose(tr.values, p, atol=1e-12)


def test_quaternions_are_sign_continuous(case):
    _, _, anim, _, _ = case
    for ch in anim.channels:
        if ch.path == "rotation":
            assert np.all(np.sum(ch.values[1:] * ch.values[:-1], axis=1) >= 0)


def test_walk_travels_forward(assets):
    """131_01 "Start Walk Stop": the hips travel metres, in the direction the character faces."""
    sk, anim, info = _read(assets, "131_01")
    clip = sample_animation(anim, sk, info.fps)
    p = clip.translation[:, 0]
    d = p[-1] - p[0]
    d[1] = 0.0
    assert np.linalg.norm(d) > 1.5  # metres
    P = rest_world_transforms(sk)[:, :3, 3]
    toes = [sk.index("LeftToe_end"), sk.index("RightToe_end")]
    forward_rest = P[toes].mean(axis=0) - P[0]
    forward_rest[1] = 0.0
    mid = slice(info.n_frames // 4, 3 * info.n_frames // 4)
    facing = Rotation.from_quat(clip.rotation[mid, 0]).apply(forward_rest)
    cos = facing @ d / (np.linalg.norm(facing, axis=1) * np.linalg.norm(d))
    assert np.median(cos) > 0.8
    # the hips stay at hip height (Y is up, metres)
    assert 0.7 < np.median(p[:, 1]) < 1.2


def test_frontkick_world_positions_ignored(assets):
    sk, anim, info = _read(assets, "frontkick")
    assert set(info.ignored_position_channels) == {"thorax", "head"}
    assert sk.n_nodes == 19 and sk.is_joint.all()  # no End Sites at all
    clip = sample_animation(anim, sk, info.fps, times=np.arange(0, 1316, 100) * info.frame_time)
    for name in ("thorax", "head"):
        i = sk.index(name)
        np.testing.assert_allclose(clip.translation[:, i], np.broadcast_to(sk.rest_translation[i], (14, 3)))
    P = forward_kinematics(sk, clip)[:, :, :3, 3]
    assert np.all(P[:, sk.index("head"), 1] > P[:, 0, 1])


def test_zup_conversion_is_a_change_of_axes(assets):
    """Reading zombie as Y-up and as Z-up gives the same motion up to the rotation C."""
    kw = {"units": 0.01}
    sk_y, an_y, _ = _read(assets, "zombie", up="y", **kw)
    sk_z, an_z, info = _read(assets, "zombie", up="z", **kw)
    assert not info.up_auto
    t = np.array([0, 200, 500, 778]) * info.frame_time
    P_y = forward_kinematics(sk_y, sample_animation(an_y, sk_y, info.fps, times=t))[:, :, :3, 3]
    P_z = forward_kinematics(sk_z, sample_animation(an_z, sk_z, info.fps, times=t))[:, :, :3, 3]
    np.testing.assert_allclose(P_z, C_ZUP.apply(P_y.reshape(-1, 3)).reshape(P_y.shape), atol=1e-10)
    # frame 0 is the T-pose ~1.1 m sideways of the rest of the clip: still upright
    assert P_z[0, sk_z.index("Head"), 1] > P_z[0, 0, 1]


def test_jesse_rest_pose_is_the_mean_pose(assets):
    """Rokoko's bone-aligned OFFSETs are a zig-zag with identity rotations; the rest becomes the mean pose."""
    sk, anim, info = _read(assets, "jesse")
    assert info.rest_pose == "mean"
    sk_o, anim_o, info_o = _read(assets, "jesse", rest="offsets", units="cm")
    assert info_o.rest_pose == "offsets"
    t = np.array([0, 500, 1006]) * info.frame_time
    np.testing.assert_allclose(
        forward_kinematics(sk, sample_animation(anim, sk, info.fps, times=t)),
        forward_kinematics(sk_o, sample_animation(anim_o, sk_o, info.fps, times=t)),
        atol=1e-12,
    )
    P_o = rest_world_transforms(sk_o)[:, :3, 3]
    assert np.ptp(P_o[:, 0]) > 3 * np.ptp(P_o[:, 1])  # the identity pose lies along X
    for key in FILES:
        if key != "jesse":
            assert _read(assets, key)[2].rest_pose == "offsets"


def test_forced_units(assets):
    sk_m, _, info_m = _read(assets, "jumping_jacks", units="m")
    sk_cmu, _, info_cmu = _read(assets, "jumping_jacks")
    assert info_m.unit_scale == 1.0 and not info_m.units_auto
    np.testing.assert_allclose(sk_m.rest_translation * 0.056444, sk_cmu.rest_translation)
    _, _, info_f = _read(assets, "jumping_jacks", units=0.5)
    assert info_f.units == "custom" and info_f.unit_scale == 0.5
    assert _read(assets, "pirouette", units="inch")[2].unit_scale == 0.0254
    with pytest.raises(ValueError, match="units"):
        _read(assets, "pirouette", units="furlong")
    with pytest.raises(ValueError, match="up"):
        _read(assets, "pirouette", up="x")


def test_load_bvh_character(assets):
    ch = load_bvh(assets / FILES["jumping_jacks"][0])
    assert isinstance(ch, Character)
    assert ch.generated_body and ch.name == "jumping_jacks"
    assert ch.mesh.n_vertices > 100 and ch.mesh.n_faces > 100
    assert set(ch.mesh.bone_node.tolist()) <= set(ch.skeleton.joint_indices.tolist())
    clip = ch.clip(fps=30.0)
    assert clip.n_frames == 125


# ---------------------------------------------------------------------------------------------------------------------
# small hand-written files

GOOD = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Yrotation Xrotation Zrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: .0083333
1 90 2 0 0 0 10 20 30
1 91 2 0 0 90 0 0 0
"""


def _write(tmp_path: Path, text: str, name: str = "clip.bvh", newline: str = "\n") -> Path:
    p = tmp_path / name
    p.write_bytes(text.replace("\n", newline).encode())
    return p


def test_small_file_crlf_tabs_trailing_spaces(tmp_path):
    text = GOOD.replace("  ", "\t").replace("Yrotation\n", "Yrotation  \n").replace("Frames: 2", "Frames:\t2")
    sk, anim, info = read_bvh(_write(tmp_path, text, newline="\r\n"), units="m")
    assert sk.names == ("Hips", "Spine", "Spine_end")
    assert sk.is_joint.tolist() == [True, True, False]
    assert info.frame_time == pytest.approx(1 / 120, abs=1e-15) and info.frame_time_written == 0.0083333
    assert info.rotation_orders == (("Hips", "ZXY"), ("Spine", "YXZ"))
    clip = sample_animation(anim, sk, info.fps)
    assert clip.n_frames == 2
    np.testing.assert_allclose(clip.translation[:, 0], [[1, 90, 2], [1, 91, 2]])
    want = Rotation.from_euler("YXZ", [10, 20, 30], degrees=True).as_quat()
    assert abs(np.dot(clip.rotation[0, 1], want)) == pytest.approx(1.0)
    want = Rotation.from_euler("y", 90, degrees=True).as_quat()  # frame 1: Hips Yrotation 90
    assert abs(np.dot(clip.rotation[1, 0], want)) == pytest.approx(1.0)


def test_euler_to_quat_agrees_with_euler_to_matrix():
    rng = np.random.default_rng(7)
    angles = rng.uniform(-180, 180, (50, 3))
    for order in ("ZXY", "ZYX", "XYZ", "YXZ", "ZXZ"):
        q = euler_to_quat(angles, order)
        np.testing.assert_allclose(quat_to_matrix(q), euler_to_matrix(np.radians(angles), order), atol=1e-12)


def test_frame_time_not_a_whole_rate_is_kept(tmp_path):
    _, _, info = read_bvh(_write(tmp_path, GOOD.replace(".0083333", "0.0333667")), units="m")  # 29.97 fps
    assert info.frame_time == 0.0333667


BAD_CASES = {
    "empty": ("", r"empty"),
    "no_hierarchy": ("ROOT Hips\n{\n}\n", r"line 1: no HIERARCHY"),
    "unknown_keyword": (
        GOOD.replace("    OFFSET 0 10 0", "    OFFSET 0 10 0\n    BONE 3"),
        r"line 9: unknown keyword 'BONE'",
    ),
    "channels_count": (GOOD.replace("CHANNELS 3", "CHANNELS 4"), r"line 9: bad CHANNELS count 4"),
    "channels_count_word": (GOOD.replace("CHANNELS 3", "CHANNELS three"), r"line 9: CHANNELS count 'three'"),
    "unknown_channel": (GOOD.replace("Yrotation Xrotation Zrotation", "Yrotation Xrotation Wrotation"), "Wrotation"),
    "too_few_values": (GOOD.replace("1 91 2 0 0 90 0 0 0", "1 91 2 0 0 90 0"), r"frame 1 \(line 20\).*7 where.*9"),
    "too_many_values": (GOOD.replace("1 91 2 0 0 90 0 0 0", "1 91 2 0 0 90 0 0 0 4"), r"frame 1 .*too many.*10"),
    "frames_mismatch": (GOOD.replace("Frames: 2", "Frames: 3"), r"'Frames: 3' but .* 2 frames"),
    "non_numeric": (GOOD.replace("10 20 30", "10 abc 30"), r"frame 0 \(line 19\).*'abc' of Spine Xrotation"),
    "nan": (GOOD.replace("10 20 30", "10 nan 30"), r"frame 0 \(line 19\).*Spine Xrotation.*NaN"),
    "inf": (GOOD.replace("1 91 2", "inf 91 2"), r"frame 1 \(line 20\).*Hips Xposition.*infinite"),
    "no_frame_time": (GOOD.replace("Frame Time: .0083333\n", ""), r"missing 'Frame Time"),
    "zero_frame_time": (GOOD.replace(".0083333", "0"), r"line 18: Frame Time '0' must be a positive"),
    "negative_frame_time": (GOOD.replace(".0083333", "-0.01"), r"Frame Time '-0.01' must be a positive"),
    "no_motion": (GOOD.split("MOTION")[0], r"no MOTION"),
    "no_frames_line": (GOOD.replace("Frames: 2\n", ""), r"line 17: expected 'Frames: <count>'"),
    "truncated_hierarchy": ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n", r"HIERARCHY ends after line 4"),
    "bad_offset": (GOOD.replace("OFFSET 0 10 0", "OFFSET 0 x 0"), r"line 8: OFFSET needs 3 numbers"),
}


@pytest.mark.parametrize("case_name", list(BAD_CASES))
def test_bad_input(tmp_path, case_name):
    text, pattern = BAD_CASES[case_name]
    p = _write(tmp_path, text, name=f"{case_name}.bvh")
    with pytest.raises(BadFileError, match=pattern) as e:
        read_bvh(p, units="m")
    msg = str(e.value)
    assert msg.startswith(str(p))
    assert "; " in msg  # a problem and what to do


def test_missing_file(tmp_path):
    with pytest.raises(BadFileError, match="cannot read"):
        read_bvh(tmp_path / "nope.bvh")


# ---------------------------------------------------------------------------------------------------------------------
# hostile files (issue 14): each refused with one line naming the file and the line, frame or limit


def _chain(n: int, frames: int = 2) -> str:
    """A ROOT and ``n`` nested JOINTs, each 1 unit above its parent, and an End Site."""
    head = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
    head += "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n" for i in range(n))
    head += "End Site\n{\nOFFSET 0 1 0\n}\n" + "}\n" * (n + 1)
    row = " ".join(["0"] * (3 + 3 * n))
    return head + f"MOTION\nFrames: {frames}\nFrame Time: 0.04\n" + f"{row}\n" * frames


def _siblings(n: int) -> str:
    head = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
    head += "".join(f"JOINT j{i}\n{{\nOFFSET {i % 7} 1 0\nCHANNELS 0\n}}\n" for i in range(n))
    return head + "}\nMOTION\nFrames: 2\nFrame Time: 0.04\n0 0 0\n0 0 0\n"


def _refused(path: Path, pattern: str, reader=read_bvh) -> str:
    with pytest.raises(BadFileError, match=pattern) as e:
        reader(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}: ") and "; " in msg and "\n" not in msg
    return msg


def test_a_chain_a_thousand_joints_deep_is_read_without_recursion(tmp_path):
    # used to be a RecursionError; the parser is iterative now and the chain's geometry is exact
    sk, _, info = read_bvh(_write(tmp_path, _chain(1000)), units="m")
    assert sk.n_nodes == 1002 and list(sk.parents[1:]) == list(range(1001))
    np.testing.assert_allclose(rest_world_transforms(sk)[-1, :3, 3], [0.0, 1001.0, 0.0])
    # ... but no body is generated for it (the body's cost grows as the cube of the node count)
    _refused(_write(tmp_path, _chain(1000), "deep.bvh"), r"1002 joints and End Sites; a body .* at most 256", load_bvh)


def test_more_joints_than_the_limit_are_refused_before_anything_is_built(tmp_path):
    msg = _refused(_write(tmp_path, _siblings(2000)), r"line \d+: the HIERARCHY has more than 1024 joints")
    assert "1024" in msg
    _refused(_write(tmp_path, _chain(5000), "deep.bvh"), r"more than 1024 joints")


def test_a_skeleton_with_no_length_gets_no_body(tmp_path):
    text = re.sub(r"OFFSET \S+ \S+ \S+", "OFFSET 0 0 0", GOOD)
    read_bvh(_write(tmp_path, text))  # a skeleton, and its motion, can be read ...
    _refused(_write(tmp_path, text, "flat.bvh"), r"no bone of non-zero length", load_bvh)  # ... not given a body


@pytest.mark.parametrize("value", ["5e-324", "1e-300", "0.00001", "1e300", "100", "3600", "1e9", "nan", "inf"])
def test_absurd_frame_times_are_refused(tmp_path, value):
    p = _write(tmp_path, GOOD.replace(".0083333", value))
    _refused(p, rf"line 18: Frame Time '{re.escape(value)}' must be a positive number of seconds, 0.0001 to 1")


@pytest.mark.parametrize("value", ["1e9", "1000000000", "9" * 400, "-5", "2.0"])
def test_a_frame_count_the_file_does_not_hold_is_refused(tmp_path, value):
    p = _write(tmp_path, GOOD.replace("Frames: 2", f"Frames: {value}"))
    _refused(p, r"line 17: Frames count .* not a whole number|'Frames: 1000000000' at .* over the limit|Frames is -5")
    # a count the limit allows but the data does not have
    _refused(_write(tmp_path, GOOD.replace("Frames: 2", "Frames: 3000"), "c.bvh"), r"'Frames: 3000' but .* holds 2")


def test_a_clip_too_long_to_sample_is_refused_before_its_values_are_read(tmp_path):
    # 1000 nested joints for 200 frames of 1 s: 199 s x 1002 nodes = 199,398 joint-seconds (accepted);
    # 250 frames: 249,498 (refused, whatever the values are: here they are not even numbers)
    ok = _chain(1000, frames=200).replace("Frame Time: 0.04", "Frame Time: 1")
    assert read_bvh(_write(tmp_path, ok), units="m")[2].duration == 199.0
    bad = _chain(1000, frames=250).replace("Frame Time: 0.04", "Frame Time: 1")
    bad = bad.replace("\n0 0 0 ", "\nx 0 0 ")
    _refused(_write(tmp_path, bad, "long.bvh"), r"249 s long with 1002 joints and End Sites, over the limit of 200000")


@pytest.mark.parametrize("value", ["1e308", "-1e30", "1e8"])
def test_offsets_and_values_beyond_any_capture_are_refused(tmp_path, value):
    _refused(_write(tmp_path, GOOD.replace("OFFSET 0 10 0", f"OFFSET 0 {value} 0")), r"line 8: OFFSET value .* beyond")
    p = _write(tmp_path, GOOD.replace("10 20 30", f"10 {value} 30"), "v.bvh")
    _refused(p, r"frame 0 \(line 19\): Spine Xrotation is .*beyond 1e\+07")
    read_bvh(_write(tmp_path, GOOD.replace("10 20 30", "10 9999999 30"), "ok.bvh"))  # the limit itself is fine


def test_a_file_over_the_size_limit_is_refused_unread(tmp_path):
    p = tmp_path / "huge.bvh"
    with p.open("wb") as f:  # sparse: the size is what counts, the reader must not get to the content
        f.truncate(128 * 2**20 + 1)
    _refused(p, r"the file is 128 MiB, over the 128 MiB")


def test_a_file_without_motion_is_not_tokenised_whole(tmp_path):
    p = _write(tmp_path, GOOD.split("MOTION")[0] + "0 1 2 3\n" * 20_000)
    _refused(p, r"line 1\d\d\d\d: the HIERARCHY goes on past 40960 words")


def test_repeated_names_stay_unique(tmp_path):
    text = GOOD.replace("JOINT Spine", "JOINT Hips_1").replace("End Site", "JOINT Hips\n{\nOFFSET 0 1 0\n}\nEnd Site")
    sk, _, _ = read_bvh(_write(tmp_path, text))
    assert sk.names == ("Hips", "Hips_1", "Hips_2", "Hips_1_end")


def test_the_real_clips_are_within_every_limit(assets):
    # negative control for the limits above: every shared clip still reads, with its README frame count
    for key, (rel, _, n_frames, *_rest) in FILES.items():
        assert read_bvh(assets / rel)[2].n_frames == n_frames, key
