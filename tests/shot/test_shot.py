"""The shot file drawover.shot/1: schema rules, checks against a real character, camera, round trip.

Every validation rule has its own test, and each asserts that the message names the shot file, the
JSON path of the field and the bad value (docs/shot-format.md, DESIGN §5).
"""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from drawover.errors import BadShotError
from drawover.io.load import load_character
from drawover.shot import (
    FORMAT,
    Anchor,
    CameraSpec,
    Example,
    JointOffset,
    PoseEdit,
    RenderOptions,
    load_shot,
    open_shot,
    resolve_camera,
    save_shot,
    shot_clip,
    shot_from_dict,
    shot_to_dict,
    validate_shot,
)
from drawover.view.camera import look_at_camera

ARM = "Skeleton_arm_joint_L__4_"  # a CesiumMan joint


def _shot_dict(character: str = "CesiumMan.glb") -> dict:
    """A valid shot (DESIGN §5) whose drawing is drawings/f020.png beside the shot file."""
    return {
        "format": FORMAT,
        "character": {"path": character, "clip": 0},
        "fps": 24,
        "frames": [0, 47],
        "camera": {"eye": [0, 1, 4], "target": [0, 1, 0], "up": [0, 1, 0], "yfov_deg": 35, "width": 640, "height": 480},
        "examples": [
            {
                "frame": 20,
                "drawing": "drawings/f020.png",
                "before": 8,
                "after": 10,
                "pose": {"joints": {ARM: {"rotvec": [0, 0, 0.4]}}, "root_offset": [0, 0, 0]},
                "anchors": [{"vertex": 1234, "xy": [312.5, 201.0]}, {"edge": [0, 1], "t": 0.4, "xy": [330.0, 260.5]}],
            }
        ],
    }


def _write(folder: Path, data: object, name: str = "shot.json") -> Path:
    p = folder / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(data if isinstance(data, str) else json.dumps(data), encoding="utf-8")
    return p


def _drawing(path: Path, size=(640, 480)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", size, "white").save(path)
    return path


def _expect(path: Path, field: str, value: str | None, match: str | None = None) -> str:
    """load_shot(path) fails naming the file, the field path and the value; returns the message."""
    with pytest.raises(BadShotError) as e:
        load_shot(path)
    return _check(e.value, path, field, value, match)


def _check(err: BaseException, path: Path, field: str, value: str | None, match: str | None = None) -> str:
    msg = str(err)
    assert str(path) in msg, msg
    assert f": {field}" in msg, msg
    if value is not None:
        assert f"{field} = {value}" in msg, msg
    if match is not None:
        assert match in msg, msg
    assert "\n" not in msg and "; " in msg, msg  # one line, with what to do
    return msg


def _bad(tmp_path: Path, edit, field: str, value: str | None, match: str | None = None) -> str:
    d = _shot_dict()
    edit(d)
    return _expect(_write(tmp_path, d), field, value, match)


# ---------------------------------------------------------------------------------------------- syntax


def test_valid_dict_loads_without_character(tmp_path):
    shot = load_shot(_write(tmp_path, _shot_dict()))
    assert shot.format == FORMAT and shot.fps == 24.0 and shot.frames == (0, 47)
    ex = shot.examples[0]
    assert ex.pose.joints[ARM] == JointOffset(rotvec=(0.0, 0.0, 0.4))
    assert ex.anchors == (Anchor(1234, None, 0.0, (312.5, 201.0)), Anchor(None, (0, 1), 0.4, (330.0, 260.5)))
    assert ex.span == (12, 30)


def test_missing_shot_file(tmp_path):
    p = tmp_path / "nope.json"
    with pytest.raises(BadShotError, match="not found") as e:
        load_shot(p)
    assert str(p) in str(e.value)


def test_not_json(tmp_path):
    p = _write(tmp_path, '{"format": "drawover.shot/1",\n  "fps": 24,,\n}')
    with pytest.raises(BadShotError, match=r"line 2 column \d+: not valid JSON") as e:
        load_shot(p)
    assert str(p) in str(e.value)


def test_not_utf8(tmp_path):
    p = tmp_path / "shot.json"
    p.write_bytes(b'{"format": "\xff"}')
    with pytest.raises(BadShotError, match="UTF-8"):
        load_shot(p)


def test_top_level_not_object(tmp_path):
    _expect(_write(tmp_path, [1, 2]), "(top level)", "[1, 2]", "not an object")


# -------------------------------------------------------------------------------------------- keys


def test_unknown_top_level_key_suggests(tmp_path):
    msg = _bad(tmp_path, lambda d: d.update(frame=3), "frame", "3", "not a field")
    assert "did you mean 'frames'" in msg


def test_unknown_key_deep_in_an_anchor(tmp_path):
    _bad(tmp_path, lambda d: d["examples"][0]["anchors"][1].update(weight=2), "examples[0].anchors[1].weight", "2")


def test_unknown_key_in_joint_offset(tmp_path):
    msg = _bad(
        tmp_path,
        lambda d: d["examples"][0]["pose"]["joints"][ARM].update(rotation=[0, 0, 1]),
        f"examples[0].pose.joints.{ARM}.rotation",
        "[0, 0, 1]",
    )
    assert "rotvec" in msg


def test_unknown_key_in_camera_and_character(tmp_path):
    _bad(tmp_path, lambda d: d["camera"].update(fov=40), "camera.fov", "40")
    _bad(tmp_path, lambda d: d["character"].update(name="x"), "character.name", '"x"')


def test_duplicate_key(tmp_path):
    text = json.dumps(_shot_dict()).replace('"before": 8', '"before": 8, "before": 9')
    _expect(_write(tmp_path, text), "examples[0].before", None, "given twice")


@pytest.mark.parametrize(
    ("remove", "field"),
    [
        (lambda d: d.pop("frames"), "frames"),
        (lambda d: d.pop("camera"), "camera"),
        (lambda d: d["character"].pop("path"), "character.path"),
        (lambda d: d["camera"].pop("eye"), "camera.eye"),
        (lambda d: d["examples"][0].pop("before"), "examples[0].before"),
        (lambda d: d["examples"][0].pop("drawing"), "examples[0].drawing"),
        (lambda d: d["examples"][0]["anchors"][0].pop("xy"), "examples[0].anchors[0].xy"),
        (lambda d: d["examples"][0]["anchors"][1].pop("t"), "examples[0].anchors[1].t"),
    ],
)
def test_missing_required_field(tmp_path, remove, field):
    _bad(tmp_path, remove, field, None, "is missing")


# -------------------------------------------------------------------------------------- format string


def test_newer_format_version(tmp_path):
    _bad(tmp_path, lambda d: d.update(format="drawover.shot/2"), "format", '"drawover.shot/2"', "update drawover")


def test_not_a_shot_format(tmp_path):
    _bad(tmp_path, lambda d: d.update(format="gltf"), "format", '"gltf"', "not a drawover shot")


# ----------------------------------------------------------------------------------------------- types


@pytest.mark.parametrize(
    ("edit", "field", "value"),
    [
        (lambda d: d.update(fps="24"), "fps", '"24"'),
        (lambda d: d.update(fps=True), "fps", "true"),
        (lambda d: d["examples"][0].update(frame=20.5), "examples[0].frame", "20.5"),
        (lambda d: d["examples"][0].update(frame=True), "examples[0].frame", "true"),
        (lambda d: d["examples"][0].update(drawing=3), "examples[0].drawing", "3"),
        (lambda d: d["examples"][0]["anchors"][0].update(vertex="12"), "examples[0].anchors[0].vertex", '"12"'),
        (lambda d: d["character"].update(clip=[0]), "character.clip", "[0]"),
        (lambda d: d.update(examples={}), "examples", "{}"),
        (lambda d: d["examples"][0].update(pose=[1]), "examples[0].pose", "[1]"),
        (lambda d: d["examples"][0]["pose"].update(joints=[ARM]), "examples[0].pose.joints", f'["{ARM}"]'),
        (lambda d: d.update(render={"lines_only": 1}), "render.lines_only", "1"),
        (lambda d: d.update(camera="fisheye"), "camera", '"fisheye"'),
        (lambda d: d.update(camera=3), "camera", "3"),
    ],
)
def test_wrong_type(tmp_path, edit, field, value):
    _bad(tmp_path, edit, field, value)


def test_empty_path(tmp_path):
    _bad(tmp_path, lambda d: d["examples"][0].update(drawing=" "), "examples[0].drawing", '" "', "is empty")


def test_bad_layers(tmp_path):
    _bad(tmp_path, lambda d: d.update(layers="multi"), "layers", '"multi"')


def test_fps_not_positive(tmp_path):
    _bad(tmp_path, lambda d: d.update(fps=0), "fps", "0", "not positive")


# ------------------------------------------------------------------------------------------ frame ranges


@pytest.mark.parametrize("key", ["before", "after"])
def test_negative_before_after(tmp_path, key):
    _bad(tmp_path, lambda d: d["examples"][0].update({key: -2}), f"examples[0].{key}", "-2", "negative")


def test_frames_backwards(tmp_path):
    _bad(tmp_path, lambda d: d.update(frames=[30, 10]), "frames", "[30, 10]", "ends before it starts")


def test_frames_negative_and_malformed(tmp_path):
    _bad(tmp_path, lambda d: d.update(frames=[-1, 10]), "frames[0]", "-1")
    _bad(tmp_path, lambda d: d.update(frames=[0, 10, 20]), "frames", "[0, 10, 20]")


def test_negative_example_frame(tmp_path):
    _bad(tmp_path, lambda d: d["examples"][0].update(frame=-1), "examples[0].frame", "-1")


def test_duplicate_example_frames(tmp_path):
    def edit(d):
        d["examples"].append(copy.deepcopy(d["examples"][0]))

    _bad(tmp_path, edit, "examples[1].frame", "20", "also the frame of examples[0]")


# ---------------------------------------------------------------------------------------------- numbers


def test_nan_literal(tmp_path):
    text = json.dumps(_shot_dict()).replace("[312.5, 201.0]", "[312.5, NaN]")
    _expect(_write(tmp_path, text), "examples[0].anchors[0].xy[1]", "NaN", "not a finite number")


def test_infinity_literal_and_overflow(tmp_path):
    text = json.dumps(_shot_dict()).replace('"eye": [0, 1, 4]', '"eye": [0, -Infinity, 4]')
    _expect(_write(tmp_path, text), "camera.eye[1]", "-Infinity", "not a finite number")
    text = json.dumps(_shot_dict()).replace('"fps": 24', '"fps": 1e400')
    _expect(_write(tmp_path, text, "overflow.json"), "fps", "1e400", "not a finite number")


@pytest.mark.parametrize(("xy", "shown"), [([1, 2, 3], "[1, 2, 3]"), ("12", '"12"'), ([1], "[1]")])
def test_xy_not_two_numbers(tmp_path, xy, shown):
    _bad(tmp_path, lambda d: d["examples"][0]["anchors"][0].update(xy=xy), "examples[0].anchors[0].xy", shown)


def test_xy_component_not_a_number(tmp_path):
    _bad(
        tmp_path, lambda d: d["examples"][0]["anchors"][0].update(xy=[1, None]), "examples[0].anchors[0].xy[1]", "null"
    )


@pytest.mark.parametrize("t", [-0.1, 1.5])
def test_t_outside_unit_interval(tmp_path, t):
    _bad(tmp_path, lambda d: d["examples"][0]["anchors"][1].update(t=t), "examples[0].anchors[1].t", str(t), "[0, 1]")


@pytest.mark.parametrize(
    ("edge", "field", "shown"),
    [
        ([5, 5], "examples[0].anchors[1].edge", "[5, 5]"),
        ([1], "examples[0].anchors[1].edge", "[1]"),
        ([1.5, 2], "examples[0].anchors[1].edge[0]", "1.5"),
        ([1, -2], "examples[0].anchors[1].edge[1]", "-2"),
        ("1-2", "examples[0].anchors[1].edge", '"1-2"'),
    ],
)
def test_edge_not_two_distinct_ints(tmp_path, edge, field, shown):
    _bad(tmp_path, lambda d: d["examples"][0]["anchors"][1].update(edge=edge), field, shown)


def test_anchor_with_vertex_and_edge(tmp_path):
    _bad(tmp_path, lambda d: d["examples"][0]["anchors"][1].update(vertex=3), "examples[0].anchors[1]", None, "both")


def test_anchor_with_neither_vertex_nor_edge(tmp_path):
    _bad(tmp_path, lambda d: d["examples"][0]["anchors"][0].pop("vertex"), "examples[0].anchors[0]", None, "neither")


def test_t_on_a_vertex_anchor(tmp_path):
    _bad(tmp_path, lambda d: d["examples"][0]["anchors"][0].update(t=0.5), "examples[0].anchors[0].t", "0.5")


def test_negative_vertex(tmp_path):
    _bad(tmp_path, lambda d: d["examples"][0]["anchors"][0].update(vertex=-1), "examples[0].anchors[0].vertex", "-1")


def test_same_mesh_point_twice(tmp_path):
    def edit(d):
        d["examples"][0]["anchors"].append({"edge": [1, 0], "t": 0.6, "xy": [1, 1]})  # = edge [0, 1] at 0.4

    _bad(tmp_path, edit, "examples[0].anchors[2]", None, "same mesh point as examples[0].anchors[1]")


# ----------------------------------------------------------------------------------------------- camera


@pytest.mark.parametrize(
    ("edit", "field", "value"),
    [
        (lambda c: c.update(yfov_deg=180), "camera.yfov_deg", "180"),
        (lambda c: c.update(yfov_deg=0), "camera.yfov_deg", "0"),
        (lambda c: (c.pop("yfov_deg"), c.update(ymag=0)), "camera.ymag", "0"),
        (lambda c: c.update(width=0), "camera.width", "0"),
        (lambda c: c.update(height=100000), "camera.height", "100000"),
        (lambda c: c.update(width=640.5), "camera.width", "640.5"),
        (lambda c: c.update(target=[0, 1, 4]), "camera.target", "[0, 1, 4]"),
        (lambda c: c.update(up=[0, 0, -2]), "camera.up", "[0, 0, -2]"),
        (lambda c: c.update(eye=[0, 1]), "camera.eye", "[0, 1]"),
    ],
)
def test_bad_look_at_camera(tmp_path, edit, field, value):
    _bad(tmp_path, lambda d: edit(d["camera"]), field, value)


def test_camera_with_yfov_and_ymag(tmp_path):
    _bad(tmp_path, lambda d: d["camera"].update(ymag=2), "camera", None, "both yfov_deg")


def test_camera_forms(tmp_path):
    forms = {
        "auto": CameraSpec("auto"),
        json.dumps({"auto": True, "width": 320, "height": 200}): CameraSpec("auto", 320, 200),
        json.dumps({"gltf_camera": "Cam", "width": 800}): CameraSpec("gltf", 800, 480, gltf_camera="Cam"),
        json.dumps({"gltf_camera": 0}): CameraSpec("gltf", gltf_camera=0),
        json.dumps({"eye": [0, 0, 5], "target": [0, 0, 0], "ymag": 1.5}): CameraSpec(
            "orthographic", 640, 480, (0.0, 0.0, 5.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), ymag=1.5
        ),
        json.dumps({"eye": [0, 0, 5], "target": [0, 0, 0]}): CameraSpec(
            "perspective", 640, 480, (0.0, 0.0, 5.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), yfov_deg=35.0
        ),
    }
    for text, spec in forms.items():
        d = _shot_dict()
        d["camera"] = text if text == "auto" else json.loads(text)
        assert load_shot(_write(tmp_path, d)).camera == spec


def test_auto_false(tmp_path):
    _bad(tmp_path, lambda d: d.update(camera={"auto": False}), "camera.auto", "false")


# ----------------------------------------------------------------------------- checks against CesiumMan


@pytest.fixture(scope="module")
def cesium(assets):
    return load_character(assets / "CesiumMan" / "CesiumMan.glb")


@pytest.fixture
def case(tmp_path, assets):
    """A valid CesiumMan shot folder: shots/walk.json, drawings/f020.png; returns (dict, shot path)."""
    _drawing(tmp_path / "drawings" / "f020.png")
    d = _shot_dict(str(assets / "CesiumMan" / "CesiumMan.glb"))
    d["examples"][0]["drawing"] = "../drawings/f020.png"
    return d, tmp_path / "shots" / "walk.json"


def _validate(d: dict, path: Path, character, fps=None):
    _write(path.parent, d, path.name)
    shot = load_shot(path)
    validate_shot(shot, character, shot_clip(shot, character))
    return shot


def _bad_semantic(case, cesium, edit, field, value, match=None) -> str:
    d, path = case
    edit(d)
    with pytest.raises(BadShotError) as e:
        _validate(d, path, cesium)
    return _check(e.value, path, field, value, match)


def test_valid_shot_against_cesium_man(case, cesium):
    d, path = case
    shot, character, clip = open_shot(_write(path.parent, d, path.name))
    assert clip.n_frames == 48 and clip.fps == 24.0
    assert shot.examples[0].drawing == path.parent.parent / "drawings" / "f020.png"
    cam = resolve_camera(shot, character, clip)
    ref = look_at_camera([0, 1, 4], [0, 1, 0], [0, 1, 0], 35, 640, 480)
    np.testing.assert_allclose(cam.T_world_camera, ref.T_world_camera)
    assert (cam.width, cam.height, cam.fx, cam.cx, cam.orthographic) == (640, 480, ref.fx, 320, False)


def test_unknown_joint_suggests_close_names(case, cesium):
    def edit(d):
        d["examples"][0]["pose"]["joints"] = {"Skeleton_arm_joint_L_4": {"rotvec": [0, 0, 1]}}

    msg = _bad_semantic(case, cesium, edit, "examples[0].pose.joints.Skeleton_arm_joint_L_4", None, "not a joint")
    assert f"did you mean '{ARM}'" in msg


def test_joint_name_needing_quotes_in_path(case, cesium):
    def edit(d):
        d["examples"][0]["pose"]["joints"] = {"left arm": {"rotvec": [0, 0, 1]}}

    _bad_semantic(case, cesium, edit, 'examples[0].pose.joints["left arm"]', '"left arm"')


def test_scale_offset_collapsing_a_joint(case, cesium):
    def edit(d):
        d["examples"][0]["pose"]["joints"][ARM]["scale"] = [0, -1.5, 0]

    _bad_semantic(case, cesium, edit, f"examples[0].pose.joints.{ARM}.scale", "[0.0, -1.5, 0.0]", "not positive")


def test_vertex_index_past_the_mesh(case, cesium):
    n = cesium.mesh.n_vertices
    msg = _bad_semantic(
        case,
        cesium,
        lambda d: d["examples"][0]["anchors"][0].update(vertex=n),
        "examples[0].anchors[0].vertex",
        str(n),
        f"it has {n}",
    )
    assert f"0..{n - 1}" in msg


def test_vertex_index_past_the_mesh_in_pairs(case, cesium):
    n = cesium.mesh.n_vertices
    pairs = [{"vertex": i, "xy": [10, 10]} for i in (5, n + 7, n + 9)]
    msg = _bad_semantic(
        case, cesium, lambda d: d["examples"][0].update(pairs=pairs), "examples[0].pairs[1].vertex", str(n + 7)
    )
    assert "1 more" in msg


def test_edge_index_past_the_mesh(case, cesium):
    n = cesium.mesh.n_vertices
    _bad_semantic(
        case,
        cesium,
        lambda d: d["examples"][0]["anchors"][1].update(edge=[0, n]),
        "examples[0].anchors[1].edge",
        f"[0, {n}]",
    )


def test_edge_not_a_triangle_edge(case, cesium):
    f = cesium.mesh.faces
    a = int(f[0, 0])
    linked = set(f[np.any(f == a, axis=1)].ravel().tolist())
    b = next(i for i in range(cesium.mesh.n_vertices) if i not in linked)
    _bad_semantic(
        case,
        cesium,
        lambda d: d["examples"][0]["anchors"][1].update(edge=[a, b]),
        "examples[0].anchors[1].edge",
        f"[{a}, {b}]",
        "not an edge of any triangle",
    )


def test_edge_given_in_either_order(case, cesium):
    d, path = case
    d["examples"][0]["anchors"][1]["edge"] = [1, 0]
    _validate(d, path, cesium)


def test_frames_outside_the_clip(case, cesium):
    _bad_semantic(case, cesium, lambda d: d.update(frames=[0, 48]), "frames", "[0, 48]", "last frame 47")


def test_frames_use_the_shot_fps(case, cesium):
    d, path = case
    d.update(fps=48, frames=[0, 94])
    d["examples"][0]["frame"] = 90
    shot = _validate(d, path, cesium)  # 95 frames at 48 fps
    assert shot_clip(shot, cesium).n_frames == 95


def test_example_frame_outside_the_shot(case, cesium):
    _bad_semantic(
        case,
        cesium,
        lambda d: d.update(frames=[0, 15]),
        "examples[0].frame",
        "20",
        "outside the shot's frames 0..15",
    )


def test_example_frame_outside_the_clip(case, cesium):
    _bad_semantic(case, cesium, lambda d: d["examples"][0].update(frame=60), "examples[0].frame", "60", "last frame 47")


def test_ease_ranges_may_reach_past_the_shot(case, cesium):
    """before/after past the shot or clip ends are accepted: the ease is cut off there, not squeezed."""
    d, path = case
    d.update(frames=[10, 40])
    d["examples"][0].update(frame=12, before=30, after=100)
    shot = _validate(d, path, cesium)
    assert shot.examples[0].span == (-18, 112)


def test_drawing_missing(case, cesium):
    _bad_semantic(
        case,
        cesium,
        lambda d: d["examples"][0].update(drawing="../drawings/f021.png"),
        "examples[0].drawing",
        '"../drawings/f021.png"',
        "not found",
    )


def test_drawing_is_a_folder(case, cesium):
    _bad_semantic(case, cesium, lambda d: d["examples"][0].update(drawing=".."), "examples[0].drawing", None, "folder")


def test_drawing_size_differs_from_camera(case, cesium, tmp_path):
    _drawing(tmp_path / "drawings" / "small.png", (320, 240))
    _bad_semantic(
        case,
        cesium,
        lambda d: d["examples"][0].update(drawing="../drawings/small.png"),
        "examples[0].drawing",
        '"../drawings/small.png"',
        "320x240 pixels but the camera image is 640x480",
    )


def test_jpeg_drawing_size_checked(case, cesium, tmp_path):
    _drawing(tmp_path / "drawings" / "f.jpg", (640, 481))
    _bad_semantic(
        case,
        cesium,
        lambda d: d["examples"][0].update(drawing="../drawings/f.jpg"),
        "examples[0].drawing",
        None,
        "640x481",
    )


def test_svg_drawing_skips_the_size_check(case, cesium, tmp_path):
    d, path = case
    (tmp_path / "drawings" / "f.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10"/>')
    d["examples"][0]["drawing"] = "../drawings/f.svg"
    _validate(d, path, cesium)


def test_drawing_not_an_image(case, cesium, tmp_path):
    (tmp_path / "drawings" / "broken.png").write_bytes(b"not a png")
    _bad_semantic(
        case,
        cesium,
        lambda d: d["examples"][0].update(drawing="../drawings/broken.png"),
        "examples[0].drawing",
        None,
        "cannot be read as an image",
    )


def test_drawing_unsupported_type(case, cesium, tmp_path):
    (tmp_path / "drawings" / "f.gif").write_bytes(b"GIF89a")
    _bad_semantic(
        case,
        cesium,
        lambda d: d["examples"][0].update(drawing="../drawings/f.gif"),
        "examples[0].drawing",
        None,
        ".gif",
    )


def test_drawings_not_checked_for_render(case, cesium):
    d, path = case
    d["examples"][0]["drawing"] = "not/drawn/yet.png"
    _write(path.parent, d, path.name)
    shot, _, _ = open_shot(path, check_drawings=False)
    assert shot.examples[0].drawing.name == "yet.png"


@pytest.mark.parametrize("xy", [[641, 10], [-0.5, 10], [10, 480.25]])
def test_anchor_outside_the_image(case, cesium, xy):
    _bad_semantic(
        case,
        cesium,
        lambda d: d["examples"][0]["anchors"][1].update(xy=xy),
        "examples[0].anchors[1].xy",
        json.dumps([float(v) for v in xy]),
        "outside the 640x480 image",
    )


def test_anchor_on_the_image_border_is_inside(case, cesium):
    d, path = case
    d["examples"][0]["anchors"][0]["xy"] = [640, 0]
    _validate(d, path, cesium)


def test_unknown_clip_name(case, cesium):
    msg = _bad_semantic(
        case,
        cesium,
        lambda d: d["character"].update(clip="animation1"),
        "character.clip",
        '"animation1"',
        "not a clip",
    )
    assert "animation0" in msg


def test_clip_index_past_the_last(case, cesium):
    _bad_semantic(case, cesium, lambda d: d["character"].update(clip=3), "character.clip", "3", "past the last clip")


def test_clip_by_name(case, cesium):
    d, path = case
    d["character"]["clip"] = "animation0"
    assert _validate(d, path, cesium).clip == "animation0"


def test_gltf_camera_not_in_file(case, cesium):
    _bad_semantic(
        case,
        cesium,
        lambda d: d.update(camera={"gltf_camera": "Camera"}),
        "camera.gltf_camera",
        '"Camera"',
        "has no cameras",
    )


def test_auto_pose_fits_the_drawing_alone(case, cesium):
    """``pose: "auto"`` needs no anchors: the drawing's ink is what the pose is fitted to."""
    d, path = case
    d["examples"][0].update(pose="auto", anchors=[])
    _validate(d, path, cesium)  # raises if refused


def test_clip_at_another_fps(case, cesium):
    d, path = case
    _write(path.parent, d, path.name)
    shot = load_shot(path)
    with pytest.raises(BadShotError) as e:
        validate_shot(shot, cesium, cesium.clip(0, 30.0))
    _check(e.value, path, "fps", "24.0", "sampling rate 30")


def test_missing_character_file(case):
    d, path = case
    d["character"]["path"] = "../assets/Nobody.glb"
    _write(path.parent, d, path.name)
    with pytest.raises(BadShotError) as e:
        open_shot(path)
    _check(e.value, path, "character.path", '"../assets/Nobody.glb"', "not found")


# ------------------------------------------------------------------------------------------ cameras


def test_resolve_orthographic_camera(case, cesium):
    d, path = case
    d["camera"] = {"eye": [0, 1, 10], "target": [0, 1, 0], "ymag": 1.2, "width": 640, "height": 480}
    shot = _validate(d, path, cesium)
    cam = resolve_camera(shot, cesium, shot_clip(shot, cesium))
    assert cam.orthographic and cam.fy == pytest.approx(240 / 1.2)
    xy, _ = cam.project(np.array([[0.6, 2.2, 0.0]]))
    np.testing.assert_allclose(xy[0], [320 + 0.6 * 200, 240 - 1.2 * 200], atol=1e-9)


def test_resolve_auto_camera_frames_the_shot(case, cesium):
    from drawover.rig.skinning import pose_clip

    d, path = case
    d["camera"] = {"auto": True, "width": 400, "height": 300}
    d["examples"] = []
    shot = _validate(d, path, cesium)
    clip = shot_clip(shot, cesium)
    cam = resolve_camera(shot, cesium, clip)
    assert (cam.width, cam.height) == (400, 300)
    xy, depth = cam.project(pose_clip(cesium, clip, shot.frame_indices[::6]).reshape(-1, 3))
    assert np.all(depth > 0)
    assert np.all((xy >= 0) & (xy <= [400, 300]))


def test_resolve_gltf_camera_by_name_and_index(case, cesium):
    from drawover.rig.character import GltfCamera
    from drawover.rig.fk import forward_kinematics

    node = 0
    cams = (GltfCamera("Side", node, False, np.radians(40.0), None, 0.0, 0.0, 0.05, 100.0),)
    character = dataclasses.replace(cesium, cameras=cams)
    d, path = case
    for ref in ("Side", 0):
        d["camera"] = {"gltf_camera": ref, "width": 320, "height": 240}
        d["examples"][0]["drawing"] = "../drawings/f020.svg"
        d["examples"][0]["anchors"][1]["xy"] = [300, 200]
        (path.parent.parent / "drawings" / "f020.svg").write_text("<svg/>")
        shot = _validate(d, path, character)
        clip = shot_clip(shot, character)
        cam = resolve_camera(shot, character, clip)
        G = forward_kinematics(character.skeleton, clip.frames(0))[0, node]
        R = G[:3, :3] / np.linalg.norm(G[:3, :3], axis=0)
        np.testing.assert_allclose(cam.T_world_camera[:3, :3], R, atol=1e-12)
        assert cam.fy == pytest.approx(120 / np.tan(np.radians(20.0)))
    d["camera"] = {"gltf_camera": "Front"}
    with pytest.raises(BadShotError) as e:
        _validate(d, path, character)
    _check(e.value, path, "camera.gltf_camera", '"Front"', "Side")


# ------------------------------------------------------------------------------------- writing back


def _full_dict() -> dict:
    """Every optional feature at once."""
    d = _shot_dict()
    d.update(layers="single", render={"lines_only": True}, fps=30)
    d["character"]["clip"] = "Walk"
    d["camera"] = {"eye": [0.25, 1.5, 3], "target": [0, 1, 0], "up": [0, 1, 0.1], "ymag": 1.25, "width": 800}
    d["examples"][0]["pose"]["joints"]["leg_joint_R_2"] = {"translation": [0, 0.05, 0], "scale": [0.1, 0.1, 0.1]}
    d["examples"][0]["pose"]["root_offset"] = [0.01, -0.02, 1e-7]
    d["examples"][0]["pairs"] = [{"vertex": 7, "xy": [1.125, 2]}, {"edge": [3, 9], "t": 1, "xy": [0.1, 0.2]}]
    d["examples"].append({"frame": 3, "drawing": "drawings/a b/é.svg", "before": 0, "after": 0, "pose": "auto",
                          "anchors": "auto"})  # fmt: skip
    return d


def test_round_trip_load_save_load(tmp_path):
    p = _write(tmp_path, _full_dict())
    shot = load_shot(p)
    save_shot(shot)
    again = load_shot(p)
    assert again == shot
    text = p.read_text()
    save_shot(again)
    assert p.read_text() == text  # canonical: saving a loaded file changes nothing
    assert list(json.loads(text)) == ["format", "character", "fps", "frames", "camera", "layers", "render", "examples"]
    assert not list(tmp_path.glob("*.part"))


def test_round_trip_defaults(tmp_path):
    d = {"format": FORMAT, "character": {"path": "c.glb"}, "frames": [0, 0], "camera": "auto"}
    shot = load_shot(_write(tmp_path, d))
    assert (shot.clip, shot.fps, shot.layers, shot.render, shot.examples) == (0, 24.0, "layered", RenderOptions(), ())
    save_shot(shot)
    assert load_shot(shot.path) == shot
    assert json.loads(shot.path.read_text())["camera"] == "auto"


def test_dict_round_trip(tmp_path):
    shot = load_shot(_write(tmp_path, _full_dict()))
    d = shot_to_dict(shot)
    assert json.loads(json.dumps(d)) == d
    assert shot_from_dict(d, shot.path) == shot
    assert d["examples"][1] == {
        "frame": 3,
        "drawing": "drawings/a b/é.svg",
        "before": 0,
        "after": 0,
        "pose": "auto",
        "anchors": "auto",
    }


def test_example_defaults(tmp_path):
    d = _shot_dict()
    d["examples"][0] = {"frame": 5, "drawing": "d.png", "before": 2, "after": 3}
    ex = load_shot(_write(tmp_path, d)).examples[0]
    assert ex == Example(5, tmp_path / "d.png", 2, 3, PoseEdit(), (), ())
    assert ex.pose.is_identity


def test_relative_paths_resolve_against_the_shot_folder(tmp_path):
    d = _shot_dict("../rigs/CesiumMan.glb")
    d["examples"][0]["drawing"] = "../drawings\\f020.png"  # a Windows separator is read as /
    shot = load_shot(_write(tmp_path / "shots", d))
    assert shot.path == tmp_path / "shots" / "shot.json"
    assert shot.character_path == tmp_path / "rigs" / "CesiumMan.glb"
    assert shot.examples[0].drawing == tmp_path / "drawings" / "f020.png"


def test_saving_elsewhere_keeps_pointing_at_the_same_files(tmp_path):
    shot = load_shot(_write(tmp_path / "shots", _shot_dict("../rigs/CesiumMan.glb")))
    target = tmp_path / "shots" / "v2" / "deep" / "shot.json"
    save_shot(shot, target)
    saved = json.loads(target.read_text())
    assert saved["character"]["path"] == "../../../rigs/CesiumMan.glb"
    assert saved["examples"][0]["drawing"] == "../../drawings/f020.png"
    moved = load_shot(target)
    assert moved == dataclasses.replace(shot, path=target)


def test_paths_outside_every_shared_folder_are_written_absolute(tmp_path):
    shot = load_shot(_write(tmp_path, _shot_dict("/opt/rigs/CesiumMan.glb")))
    save_shot(shot)
    assert json.loads(shot.path.read_text())["character"]["path"] == "/opt/rigs/CesiumMan.glb"


def test_save_refuses_a_shot_that_would_not_read_back(tmp_path):
    p = _write(tmp_path, _shot_dict())
    before = p.read_text()
    shot = load_shot(p)
    bad = dataclasses.replace(shot, examples=(dataclasses.replace(shot.examples[0], before=-3),))
    with pytest.raises(BadShotError) as e:
        save_shot(bad)
    _check(e.value, p, "examples[0].before", "-3")
    assert p.read_text() == before
    assert not list(tmp_path.glob("*.part"))


def test_the_documented_example_is_valid_and_canonical(tmp_path):
    doc = (Path(__file__).resolve().parents[2] / "docs" / "shot-format.md").read_text(encoding="utf-8")
    text = doc.split("```json\n", 1)[1].split("```", 1)[0]
    p = _write(tmp_path, text, "walk.json")
    shot = load_shot(p)
    assert [e.frame for e in shot.examples] == [20, 36] and shot.examples[1].pose == "auto"
    save_shot(shot)
    assert p.read_text(encoding="utf-8") == text
