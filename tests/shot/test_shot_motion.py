"""A shot whose character plays a motion capture file (``character.motion``, issue 15): read, written back,
opened as the retargeted character, and each bad motion named by its field."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drawover.errors import BadShotError
from drawover.shot import FORMAT, load_shot, open_shot, resolve_camera, save_shot


@pytest.fixture
def paths(assets):
    return assets / "Quaternius_Knight" / "KnightCharacter.glb", assets / "bvh_cmu_131_01_walk" / "131_01.bvh"


def _shot(tmp_path, character, motion, **extra) -> object:
    d = {"format": FORMAT, "character": {"path": str(character), "motion": str(motion), **extra}, "fps": 24,
         "frames": [0, 40], "camera": "auto"}  # fmt: skip
    p = tmp_path / "shot.json"
    p.write_text(json.dumps(d))
    return p


def _ground_path(character, clip) -> tuple[np.ndarray, float]:
    """How far the body's centre travels on the ground over the clip (x, z), and the body's height."""
    from drawover.rig.skinning import pose_clip

    v = pose_clip(character, clip, np.array([0, clip.n_frames - 1]))
    d = v[1].mean(axis=0) - v[0].mean(axis=0)
    return d[[0, 2]], float(np.ptp(v[0][:, 1]))


def test_the_character_plays_the_motion_at_the_shot_fps(tmp_path, paths):
    from drawover.io.load import load_character

    knight, walk = paths
    shot, character, clip = open_shot(_shot(tmp_path, knight, walk))
    assert character.clip_names == ("131_01",) and character.mesh.n_vertices == load_character(knight).mesh.n_vertices
    # the capture: 994 frames at 1/120 s is 8.275 s, sampled at the shot's 24 fps
    assert clip.n_frames == int(np.floor(993 / 120 * 24 + 1e-3)) + 1 == 199
    # the character walks the way the capture walks: the root's path points the same way on the ground
    source = load_character(walk)
    (a, ha), (b, hb) = _ground_path(source, source.clip(0, 24)), _ground_path(character, clip)
    assert np.linalg.norm(b) / hb > 0.5 * np.linalg.norm(a) / ha, (a, b)  # it walks, about as far for its size
    cos = a @ b / np.linalg.norm(a) / np.linalg.norm(b)
    assert cos > np.cos(np.radians(10)), (a, b)
    assert resolve_camera(shot, character, clip).width == 640


def test_motion_and_map_are_written_back_relative(tmp_path, paths):
    knight, walk = paths
    (tmp_path / "map.json").write_text("{}")
    p = _shot(tmp_path, knight, walk, map="map.json")
    shot = load_shot(p)
    assert shot.motion_path == walk and shot.joint_map_path == tmp_path / "map.json"
    save_shot(shot, tmp_path / "sub" / "again.json")
    again = json.loads((tmp_path / "sub" / "again.json").read_text())["character"]
    assert again["map"] == "../map.json" and again["motion"].endswith("131_01.bvh")
    assert load_shot(tmp_path / "sub" / "again.json").motion_path == walk


def test_a_missing_motion_names_its_field(tmp_path, paths):
    knight, _ = paths
    with pytest.raises(BadShotError, match=r"character\.motion = \".*nope\.bvh\": file not found"):
        open_shot(_shot(tmp_path, knight, tmp_path / "nope.bvh"))


def test_a_map_without_a_motion_is_refused(tmp_path, paths):
    knight, _ = paths
    d = {"format": FORMAT, "character": {"path": str(knight), "map": "m.json"}, "frames": [0, 4], "camera": "auto"}
    (tmp_path / "shot.json").write_text(json.dumps(d))
    with pytest.raises(BadShotError, match=r"character\.map = \"m\.json\": maps the joints of a motion"):
        load_shot(tmp_path / "shot.json")


def test_a_map_naming_a_joint_the_motion_lacks_names_the_joint(tmp_path, paths):
    knight, walk = paths
    (tmp_path / "map.json").write_text(json.dumps({"NoSuchJoint": "Head"}))
    with pytest.raises(BadShotError, match=r"character\.motion: .*NoSuchJoint") as e:
        open_shot(_shot(tmp_path, knight, walk, map="map.json"))
    assert "\n" not in str(e.value)
