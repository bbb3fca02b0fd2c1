"""What a shot's up-to-date digest covers (``drawover.batch.inputs``): every file the shot names, the glTF's own.

The truth is plain ``hashlib`` over the files, and the Fox's ``.gltf`` as its JSON names its buffer and texture.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from drawover.batch.inputs import shot_inputs


def _shot(folder: Path, character: Path, drawing: str = "d.png") -> Path:
    path = folder / "shot.json"
    path.write_text(json.dumps({
        "format": "drawover.shot/1", "character": {"path": str(character), "clip": 0}, "fps": 24, "frames": [0, 4],
        "camera": {"auto": True, "width": 64, "height": 48},
        "examples": [{"frame": 2, "drawing": drawing, "before": 1, "after": 1}],
    }))  # fmt: skip
    return path


def test_the_digest_names_every_file_of_the_shot_and_of_its_gltf(assets, tmp_path):
    fox = assets / "Fox" / "glTF" / "Fox.gltf"
    (tmp_path / "d.png").write_bytes(b"ink")
    inputs = shot_inputs(_shot(tmp_path, fox), {"render": True})
    got = {p.name: (role, h) for role, p, h in inputs.files}
    for name, folder in (("shot.json", tmp_path), ("Fox.gltf", fox.parent), ("Fox.bin", fox.parent),
                         ("Texture.png", fox.parent), ("d.png", tmp_path)):  # fmt: skip
        assert got[name][1] == hashlib.sha256((folder / name).read_bytes()).hexdigest(), name
    assert [r for r, _, _ in inputs.files] == ["shot", "character", "character file", "character file",
                                               "examples[0].drawing"]  # fmt: skip


def test_the_digest_changes_with_a_file_the_shot_names_and_with_nothing_else(tmp_path):
    gltf = {"asset": {"version": "2.0"}, "buffers": [{"uri": "b%20x.bin", "byteLength": 4}],
            "images": [{"uri": "data:image/png;base64,AA=="}]}  # fmt: skip
    (tmp_path / "c.gltf").write_text(json.dumps(gltf))
    (tmp_path / "b x.bin").write_bytes(b"\0\0\0\0")
    (tmp_path / "d.png").write_bytes(b"ink")
    shot = _shot(tmp_path, tmp_path / "c.gltf")
    first = shot_inputs(shot, {"render": True}).digest
    (tmp_path / "unrelated.txt").write_text("notes")
    (tmp_path / "d.png").touch()
    assert shot_inputs(shot, {"render": True}).digest == first  # same bytes: up to date
    assert shot_inputs(shot, {"render": False}).digest != first  # --no-render makes other outputs
    (tmp_path / "b x.bin").write_bytes(b"\0\0\0\1")  # the buffer the .gltf names (URL-quoted) changed
    second = shot_inputs(shot, {"render": True}).digest
    assert second != first
    (tmp_path / "d.png").write_bytes(b"more ink")
    assert shot_inputs(shot, {"render": True}).digest not in (first, second)
