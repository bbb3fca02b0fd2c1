"""Broken glTF files give a BadFileError that names the problem, and the CLI exits 2 with one line."""

import base64
import json
import shutil
import struct

import numpy as np
import pytest

from drawover.cli import main
from drawover.errors import BadFileError, DrawoverError
from drawover.io.gltf_read import load_gltf


def _expect(path, pattern, capsys):
    with pytest.raises(BadFileError, match=pattern) as e:
        load_gltf(path)
    assert str(path) in str(e.value) or path.name in str(e.value)
    code = main(["info", str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("drawover: error:") and "Traceback" not in err


def test_empty_file(tmp_path, capsys):
    p = tmp_path / "empty.glb"
    p.write_bytes(b"")
    _expect(p, "empty", capsys)


def test_wrong_magic(tmp_path, capsys):
    p = tmp_path / "wrong.glb"
    p.write_bytes(b"PK\x03\x04" + b"\0" * 40)
    _expect(p, "not a binary glTF", capsys)


def test_truncated_glb(assets, tmp_path, capsys):
    data = (assets / "CesiumMan" / "CesiumMan.glb").read_bytes()
    p = tmp_path / "cut.glb"
    p.write_bytes(data[: len(data) // 2])
    _expect(p, "truncated", capsys)


def test_missing_bin(assets, tmp_path, capsys):
    shutil.copy(assets / "RiggedSimple" / "glTF" / "RiggedSimple.gltf", tmp_path / "RiggedSimple.gltf")
    _expect(tmp_path / "RiggedSimple.gltf", r"RiggedSimple0\.bin.*missing", capsys)


def _simple_skin(assets):
    return json.loads((assets / "SimpleSkin" / "SimpleSkin.gltf").read_text())


def test_accessor_out_of_bounds(assets, tmp_path, capsys):
    doc = _simple_skin(assets)
    pos = doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    doc["accessors"][pos]["count"] = 10_000
    p = tmp_path / "oob.gltf"
    p.write_text(json.dumps(doc))
    _expect(p, r"accessors\[\d+\] \(meshes\[0\]\.primitives\[0\]\.POSITION\) is out of bounds", capsys)


def test_nan_in_positions(assets, tmp_path, capsys):
    doc = _simple_skin(assets)
    pos = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    view = doc["bufferViews"][pos["bufferView"]]
    buf = doc["buffers"][view["buffer"]]
    head, b64 = buf["uri"].split(",", 1)
    data = bytearray(base64.b64decode(b64))
    at = view.get("byteOffset", 0) + pos.get("byteOffset", 0) + 4 * 3 * 2  # vertex 2, x
    data[at : at + 4] = struct.pack("<f", float("nan"))
    buf["uri"] = head + "," + base64.b64encode(bytes(data)).decode()
    p = tmp_path / "nan.gltf"
    p.write_text(json.dumps(doc))
    _expect(p, r"POSITION has NaN/inf values \(vertex 2\)", capsys)


def test_not_json(tmp_path, capsys):
    p = tmp_path / "junk.gltf"
    p.write_text("{ this is not json")
    _expect(p, "cannot be parsed", capsys)


def test_missing_file_and_unknown_extension(tmp_path, capsys):
    assert main(["info", str(tmp_path / "nope.glb")]) == 2
    assert "file not found" in capsys.readouterr().err
    p = tmp_path / "x.obj"
    p.write_text("v 0 0 0")
    assert main(["render", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "unsupported file type .obj" in capsys.readouterr().err


def test_joint_index_outside_skin(assets, tmp_path):
    doc = _simple_skin(assets)
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["JOINTS_0"]]
    view = doc["bufferViews"][acc["bufferView"]]
    buf = doc["buffers"][view["buffer"]]
    head, b64 = buf["uri"].split(",", 1)
    data = bytearray(base64.b64decode(b64))
    at = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    data[at : at + 2] = struct.pack("<H", 7)  # vertex 0's first joint; its weight is nonzero
    buf["uri"] = head + "," + base64.b64encode(bytes(data)).decode()
    p = tmp_path / "joints.gltf"
    p.write_text(json.dumps(doc))
    with pytest.raises(DrawoverError, match="JOINTS refers to joint 7 but the skin has 2"):
        load_gltf(p)


def test_valid_file_still_loads(assets):
    c = load_gltf(assets / "SimpleSkin" / "SimpleSkin.gltf")
    assert c.mesh.n_vertices == 10 and np.allclose(c.mesh.bone_weight.sum(1), 1)
