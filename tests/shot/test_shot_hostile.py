"""Hostile shot files (issue 14): each is one clean BadShotError naming the file and field, before any memory
is taken; the valid shot beside each is still read (the negative control)."""

from __future__ import annotations

import json
import os
import struct
import zlib
from pathlib import Path

import pytest

from drawover.errors import BadFileError, BadShotError
from drawover.shot import FORMAT, load_shot, open_shot
from drawover.shot.fields import MAX_SHOT_BYTES


def _shot(**top) -> dict:
    d = {
        "format": FORMAT,
        "character": {"path": "rig.glb"},
        "fps": 24,
        "frames": [0, 10],
        "camera": "auto",
        "examples": [{"frame": 5, "drawing": "d.png", "before": 2, "after": 2,
                      "anchors": [{"vertex": 3, "xy": [10.0, 20.0]}]}],
    }  # fmt: skip
    d.update(top)
    return d


def _load(tmp_path: Path, text: str) -> str:
    p = tmp_path / "shot.json"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(BadShotError) as e:
        load_shot(p)
    msg = str(e.value)
    assert str(p) in msg and "\n" not in msg and "; " in msg, msg
    return msg


def test_the_valid_shot_reads(tmp_path):
    p = tmp_path / "shot.json"
    p.write_text(json.dumps(_shot()))
    assert load_shot(p).examples[0].anchors[0].vertex == 3


def test_deep_nesting_is_refused_not_a_recursion_error(tmp_path):
    msg = _load(tmp_path, json.dumps(_shot())[:-1] + ', "render": ' + "[" * 5000 + "]" * 5000 + "}")
    assert "nested" in msg
    msg = _load(tmp_path, json.dumps(_shot())[:-1] + ', "render": ' + "[" * 100 + "]" * 100 + "}")
    assert "nested more than 32 levels" in msg


def test_a_5000_digit_integer_names_its_field(tmp_path):
    msg = _load(tmp_path, json.dumps(_shot()).replace('"frames": [0, 10]', '"frames": [0, ' + "9" * 5000 + "]"))
    assert "frames[1] = 999" in msg and "5000-digit" in msg


def test_an_anchor_vertex_of_2_63_is_too_large(tmp_path):
    d = _shot()
    d["examples"][0]["anchors"][0]["vertex"] = 2**63
    msg = _load(tmp_path, json.dumps(d))
    assert "examples[0].anchors[0].vertex" in msg and "too large" in msg


@pytest.mark.parametrize("fps", [1e6, 1e308])
def test_a_huge_frame_rate_is_refused_before_the_clip_is_sampled(tmp_path, fps):
    msg = _load(tmp_path, json.dumps(_shot(fps=fps)))
    assert "fps = " in msg and ("above 1000" in msg or "larger than" in msg)


def test_an_overflowing_number_names_its_field(tmp_path):
    d = json.dumps(_shot()).replace('"xy": [10.0, 20.0]', '"xy": [1e400, 20.0]')
    msg = _load(tmp_path, d)
    assert "anchors[0].xy[0] = 1e400" in msg and "finite" in msg


def test_a_huge_offset_is_refused(tmp_path):
    d = _shot()
    d["examples"][0]["pose"] = {"joints": {"j": {"translation": [1e300, 0, 0]}}}
    assert "translation[0]" in _load(tmp_path, json.dumps(d))


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="named pipes are POSIX only")
def test_a_fifo_as_shot_path_is_refused_without_blocking(tmp_path):
    p = tmp_path / "shot.json"
    os.mkfifo(p)
    with pytest.raises(BadShotError, match="not a regular file"):
        load_shot(p)  # opening a FIFO for reading would block forever


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="named pipes are POSIX only")
def test_a_fifo_as_character_is_refused_without_blocking(tmp_path):
    os.mkfifo(tmp_path / "rig.glb")
    (tmp_path / "shot.json").write_text(json.dumps(_shot()))
    with pytest.raises(BadFileError, match="not a regular file"):
        open_shot(tmp_path / "shot.json")


def test_a_huge_shot_file_is_refused_from_its_size(tmp_path):
    p = tmp_path / "shot.json"
    with open(p, "wb") as f:  # sparse: nothing is written, the size is what the reader sees
        f.truncate(MAX_SHOT_BYTES + 1)
    with pytest.raises(BadShotError, match="larger than any shot file"):
        load_shot(p)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _png_header(w: int, h: int) -> bytes:
    """A PNG of a few hundred bytes whose header declares ``w`` x ``h`` pixels."""
    ihdr = _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    return b"\x89PNG\r\n\x1a\n" + ihdr + _chunk(b"IDAT", zlib.compress(b"\0" * 64)) + _chunk(b"IEND", b"")


def test_a_drawing_declaring_60000_pixels_a_side_is_refused_from_its_header(tmp_path, assets):
    from drawover.io.load import load_character
    from drawover.shot import shot_clip, validate_shot

    (tmp_path / "d.png").write_bytes(_png_header(60000, 60000))
    d = _shot(character={"path": str(assets / "CesiumMan" / "CesiumMan.glb")})
    (tmp_path / "shot.json").write_text(json.dumps(d))
    shot = load_shot(tmp_path / "shot.json")
    character = load_character(shot.character_path)
    with pytest.raises(BadShotError, match="examples\\[0\\].drawing.*too large"):
        validate_shot(shot, character, shot_clip(shot, character))


def test_a_long_clip_at_a_high_rate_is_refused_before_sampling(tmp_path, assets, monkeypatch):
    import dataclasses

    from drawover.io.load import load_character
    from drawover.shot import scene, shot_clip

    d = _shot(character={"path": str(assets / "Fox" / "Fox.glb"), "clip": 0}, fps=1000, examples=[])
    (tmp_path / "shot.json").write_text(json.dumps(d))
    shot = load_shot(tmp_path / "shot.json")
    fox = load_character(shot.character_path)
    poses = lambda fps: (int(fox.animations[0].duration * fps) + 1) * fox.skeleton.n_nodes  # noqa: E731
    # a limit between what 24 fps and 1000 fps ask for: the Fox's clips are short, a real blow-up needs a long take
    monkeypatch.setattr(scene, "MAX_NODE_POSES", (poses(24) + poses(1000)) // 2)
    with pytest.raises(BadShotError, match="fps = 1000.*more than drawover holds"):
        shot_clip(shot, fox)
    assert shot_clip(dataclasses.replace(shot, fps=24.0), fox).n_frames > 1  # the negative control


@pytest.mark.parametrize(("name", "problem"), [("🦊" * 300 + ".png", "longer than a file name"),
                                               ("a\u0000b.png", "NUL"), ("a\ud83eb.png", "surrogate")])  # fmt: skip
def test_a_path_no_file_system_holds_names_its_field(tmp_path, name, problem):
    d = _shot()
    d["examples"][0]["drawing"] = name
    text = json.dumps(d, ensure_ascii=True)  # the JSON escapes carry the NUL and the lone surrogate
    msg = _load(tmp_path, text)
    assert "examples[0].drawing" in msg and problem in msg
