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


# ----------------------------------------------------------------------------- issue 14: every malformed file refused


def _set(doc: dict, path: str, value) -> None:
    """Set ``doc[a][b]...`` for a dotted path whose integer parts index lists (``"nodes.2.translation"``)."""
    *head, last = [int(k) if k.lstrip("-").isdigit() else k for k in path.split(".")]
    for k in head:
        doc = doc[k]
    doc[last] = value


def _delete(doc: dict, path: str) -> None:
    *head, last = [int(k) if k.isdigit() else k for k in path.split(".")]
    for k in head:
        doc = doc[k]
    del doc[last]


# (case id, field path, new value or _DEL, what the message must say); each was a traceback or an allocation
# blow-up before (the fuzz kind benchmarks/fuzz/gltf.py found them); the path the message names is checked too
_DEL = object()
_FIELD_CASES = [
    ("translation-two", "nodes.2.translation", [1, 2], r"nodes\[2\]\.translation must be a list of 3 numbers"),
    ("rotation-three", "nodes.2.rotation", [0, 0, 1], r"nodes\[2\]\.rotation must be a list of 4 numbers"),
    ("scale-empty", "nodes.2.scale", [], r"nodes\[2\]\.scale must be a list of 3 numbers"),
    ("translation-huge", "nodes.2.translation", [0, 1e30, 0], r"nodes\[2\]\.translation\[1\] = 1e\+30 is not a finite"),
    ("rotation-zero", "nodes.2.rotation", [0, 0, 0, 0], r"nodes\[2\]\.rotation is a zero quaternion"),
    ("nodes-null", "nodes", None, r"\.node = 2 is not an index of nodes \(it has 0\)"),
    ("nodes-null-entry", "nodes.0", None, r"nodes\[0\] must be a JSON object, not null"),
    ("asset-string", "asset", "2.0", r"asset must be a JSON object"),
    ("negative-byteOffset", "bufferViews.1.byteOffset", -1, r"bufferViews\[1\]\.byteOffset = -1 is outside 0\.\."),
    ("negative-count", "accessors.1.count", -50, r"accessors\[1\]\.count = -50 is outside 1\.\."),
    ("count-bool", "accessors.1.count", True, r"accessors\[1\]\.count must be an integer, not a boolean"),
    ("count-float", "accessors.1.count", -1e308, r"accessors\[1\]\.count must be an integer"),
    ("view-no-length", "bufferViews.1.byteLength", _DEL, r"bufferViews\[1\]\.byteLength is missing"),
    ("view-no-buffer", "bufferViews.1.buffer", _DEL, r"bufferViews\[1\]\.buffer = None is not an index of buffers"),
    ("view-past-buffer", "bufferViews.1.byteOffset", 100, r"bufferViews\[1\] spans bytes 100\.\.220 but buffers\[0\]"),
    ("bad-componentType", "accessors.1.componentType", 5124, r"accessors\[1\]\.componentType = 5124 is not a glTF"),
    ("bad-type", "accessors.1.type", "VEC5", r"accessors\[1\]\.type = 'VEC5' is not one of"),
    ("byte-matrix", "accessors.4.componentType", 5121, r"accessors\[4\] is a MAT4 of 1-byte components"),
    (
        "attribute-list",
        "meshes.0.primitives.0.attributes.POSITION",
        [0.0, 0.0],
        r"attributes\.POSITION = \[0\.0, 0\.0\] is not an index of accessors",
    ),  # fmt: skip
    ("attributes-empty", "meshes.0.primitives.0.attributes", {}, r"primitives\[0\]\.attributes has no POSITION"),
    ("scene-node-bool", "scenes.0.nodes.0", True, r"scenes\[0\]\.nodes\[0\] = True is not an index of nodes"),
    ("joint-out-of-range", "skins.0.joints.1", 9, r"skins\[0\]\.joints\[1\] = 9 is not an index of nodes"),
    ("sampler-missing", "animations.0.channels.0.sampler", None, r"channels\[0\]\.sampler is missing"),
    ("sampler-out-of-range", "animations.0.channels.0.sampler", 3, r"channels\[0\]\.sampler = 3 is outside 0\.\.0"),
    ("interpolation", "animations.0.samplers.0.interpolation", "SMOOTH", r"interpolation = 'SMOOTH' is not one of"),
    (
        "times-uint",
        "accessors.5.componentType",
        5125,
        r"accessors\[5\] \(animations\[0\]\.samplers\[0\]\.input\) "
        r"has componentType 5125, not FLOAT",
    ),  # fmt: skip
    ("output-count", "accessors.6.count", 11, r"samplers\[0\]\.output has 11 values for 12 LINEAR keys of rotation"),
    ("normal-as-mat4", "accessors.3.type", "MAT4", r"accessors\[3\] \(meshes\[0\]\.primitives\[0\]\.WEIGHTS_0\)"),
    ("joints-float", "accessors.2.componentType", 5126, r"JOINTS_0\) has componentType 5126, not UNSIGNED_BYTE"),
    ("indices-signed", "accessors.0.componentType", 5122, r"indices\) has componentType 5122, not UNSIGNED_BYTE"),
    ("ibm-count", "accessors.4.count", 1, r"inverseBindMatrices\) has 1 elements where 2 are needed"),
    (
        "no-view-huge-count",
        "accessors.1",
        {"componentType": 5126, "count": 10**8, "type": "VEC3"},
        r"mesh instances add up to 100000000 vertices and 24 corners, over the limit of 4194304",
    ),  # fmt: skip
    (
        "uri-absolute",
        "buffers.0.uri",
        "/etc/hostname",
        r"buffers\[0\]\.uri '/etc/hostname' is not a relative path; "
        r"keep the \.bin and texture files next to",
    ),  # fmt: skip
    ("uri-escapes", "buffers.0.uri", "../../outside.bin", r"buffers\[0\]\.uri '\.\./\.\./outside\.bin' points outside"),
    ("uri-escapes-quoted", "buffers.0.uri", "..%2F..%2Foutside.bin", r"buffers\[0\]\.uri .* points outside"),
    ("uri-scheme", "buffers.0.uri", "http://example.com/a.bin", r"buffers\[0\]\.uri .* is not a relative path"),
    ("data-uri-not-base64", "buffers.0.uri", "data:,abc", r"buffers\[0\] has a data URI that is not base64"),
    (
        "data-uri-too-big",
        "buffers.0.uri",
        "data:application/octet-stream;base64," + "A" * 40_000,
        r"buffers\[0\] has a data URI of about 30000 bytes for 168 declared",
    ),  # fmt: skip
    (
        "camera-fov",
        "cameras",
        [{"type": "perspective", "perspective": {"yfov": 0, "znear": 0.1}}],
        r"cameras\[0\]\.perspective\.yfov = 0\.0 is not an angle",
    ),  # fmt: skip
]


@pytest.mark.parametrize(("path", "value", "pattern"), [c[1:] for c in _FIELD_CASES], ids=[c[0] for c in _FIELD_CASES])
def test_malformed_field_is_refused_naming_it(assets, tmp_path, capsys, path, value, pattern):
    doc = _simple_skin(assets)
    _delete(doc, path) if value is _DEL else _set(doc, path, value)
    p = tmp_path / "bad.gltf"
    p.write_text(json.dumps(doc))
    _expect(p, pattern, capsys)


def _write_raw(tmp_path, doc: dict, marker: str, text: str):
    p = tmp_path / "raw.gltf"
    p.write_text(json.dumps(doc).replace(json.dumps(marker), text))
    return p


def test_non_finite_node_transform_is_refused(assets, tmp_path, capsys):
    doc = _simple_skin(assets)
    doc["nodes"][2]["translation"] = [0.0, "@", 0.0]
    _expect(_write_raw(tmp_path, doc, "@", "NaN"), r"nodes\[2\]\.translation\[1\] = nan is not a finite number", capsys)


def test_huge_integer_and_deep_nesting_are_refused(assets, tmp_path, capsys):
    doc = _simple_skin(assets)
    doc["accessors"][1]["count"] = "@"
    _expect(_write_raw(tmp_path, doc, "@", "9" * 5000), r"cannot be parsed \(Exceeds the limit", capsys)
    doc["accessors"][1]["count"] = 10
    doc["extras"] = "@"
    _expect(_write_raw(tmp_path, doc, "@", "[" * 5000 + "]" * 5000), r"nested too deeply", capsys)
    _expect(_write_raw(tmp_path, doc, "@", "[" * 100 + "]" * 100), r"nested more than 64 levels", capsys)


def _patch_buffer(doc: dict, buffer: int, at: int, data: bytes) -> None:
    head, b64 = doc["buffers"][buffer]["uri"].split(",", 1)
    raw = bytearray(base64.b64decode(b64))
    raw[at : at + len(data)] = data
    doc["buffers"][buffer]["uri"] = head + "," + base64.b64encode(bytes(raw)).decode()


def test_singular_inverse_bind_matrices_are_refused(assets, tmp_path, capsys):
    doc = _simple_skin(assets)
    _patch_buffer(doc, 2, 64, b"\0" * 48)  # joint 1's 3x3 part zero: LinAlgError at render time before
    p = tmp_path / "ibm.gltf"
    p.write_text(json.dumps(doc))
    _expect(p, r"skins\[0\]\.inverseBindMatrices: the matrix of joint 1 is singular", capsys)
    del doc["accessors"][4]["bufferView"]  # no bufferView: all zeros by the spec
    p.write_text(json.dumps(doc))
    _expect(p, r"the matrix of joint 0 is not affine", capsys)


def test_skin_joint_outside_the_scene_is_refused(assets, tmp_path, capsys):
    doc = _simple_skin(assets)
    doc["nodes"].append({"name": "stray"})
    doc["skins"][0]["joints"] = [1, 3]  # node 3 exists but no scene root reaches it: KeyError before
    p = tmp_path / "stray.gltf"
    p.write_text(json.dumps(doc))
    _expect(p, r"skins\[0\]\.joints\[1\] = nodes\[3\] is not in the scene", capsys)


def test_index_beyond_the_vertices_and_sparse_out_of_range(assets, tmp_path, capsys):
    doc = _simple_skin(assets)
    _patch_buffer(doc, 0, 0, struct.pack("<H", 10))  # first triangle's first index: 10 of 10 vertices
    p = tmp_path / "idx.gltf"
    p.write_text(json.dumps(doc))
    _expect(p, r"indices refer to vertex 10 but there are only 10 vertices", capsys)
    doc = _simple_skin(assets)
    doc["accessors"][1]["sparse"] = {"count": 1, "indices": {"bufferView": 0, "componentType": 5123},
                                     "values": {"bufferView": 1}}  # fmt: skip
    _patch_buffer(doc, 0, 0, struct.pack("<H", 12))
    p.write_text(json.dumps(doc))
    _expect(p, r"accessors\[1\] \(meshes\[0\]\.primitives\[0\]\.POSITION\) has sparse index 12 of 10", capsys)
    doc["accessors"][1]["sparse"]["count"] = 11
    p.write_text(json.dumps(doc))
    _expect(p, r"accessors\[1\]\.sparse\.count = 11 is outside 1\.\.10", capsys)


def test_glb_chunk_longer_than_the_file(assets, tmp_path, capsys):
    data = bytearray((assets / "RiggedSimple" / "RiggedSimple.glb").read_bytes())
    json_len = struct.unpack_from("<I", data, 12)[0]
    struct.pack_into("<I", data, 20 + json_len, 10**6)  # the BIN chunk's length
    p = tmp_path / "chunk.glb"
    p.write_bytes(bytes(data))
    _expect(p, r"truncated GLB: a chunk at byte \d+ runs past the end", capsys)


def test_buffer_beside_the_gltf_and_data_uris_still_load(assets, tmp_path):
    """Negative control: the checks refuse escapes, not the ordinary layouts (same numbers as the originals)."""
    src = assets / "RiggedSimple" / "glTF"
    sub = tmp_path / "model"
    (sub / "bin").mkdir(parents=True)
    shutil.copy(src / "RiggedSimple0.bin", sub / "bin" / "RiggedSimple0.bin")
    doc = json.loads((src / "RiggedSimple.gltf").read_text())
    doc["buffers"][0]["uri"] = "bin/../bin/RiggedSimple0.bin"  # a subfolder, through '..' that stays inside
    (sub / "a.gltf").write_text(json.dumps(doc))
    ref = load_gltf(src / "RiggedSimple.gltf")
    got = load_gltf(sub / "a.gltf")
    assert np.array_equal(got.mesh.positions, ref.mesh.positions)
    assert np.array_equal(got.mesh.inverse_bind, ref.mesh.inverse_bind)
    emb = load_gltf(assets / "SimpleSkin" / "SimpleSkin.gltf")  # data URIs
    assert np.allclose(emb.mesh.positions[:, 1].max(), 2.0) and emb.mesh.inverse_bind.shape == (2, 4, 4)


def test_every_asset_still_loads_with_its_counts(assets):
    """Negative control for the limits: each real character loads, with the vertex counts its SOURCE.md gives."""
    counts = {"SimpleSkin/SimpleSkin.gltf": 10, "RiggedSimple/RiggedSimple.glb": 160,
              "RiggedFigure/RiggedFigure.glb": 370, "CesiumMan/CesiumMan.glb": 3273, "Fox/glTF/Fox.gltf": 1728,
              "RobotExpressive/RobotExpressive.glb": 7214}  # fmt: skip
    for rel, n in counts.items():
        c = load_gltf(assets / rel)
        assert c.mesh.n_vertices == n, rel
        assert np.all(np.isfinite(c.mesh.inverse_bind)) and c.animations


def test_key_times_beyond_an_hour_are_refused(assets, tmp_path, capsys):
    doc = _simple_skin(assets)
    view = doc["bufferViews"][doc["accessors"][5]["bufferView"]]
    _patch_buffer(doc, view["buffer"], view.get("byteOffset", 0) + 4 * 11, struct.pack("<f", 1e6))  # last key
    p = tmp_path / "long.gltf"
    p.write_text(json.dumps(doc))
    _expect(p, r"samplers\[0\]\.input times are not increasing seconds within ±3600", capsys)


def test_texture_over_the_pixel_limit_is_refused_before_decoding(assets, tmp_path, capsys):
    from PIL import Image

    src = assets / "Fox" / "glTF"
    for name in ("Fox.gltf", "Fox.bin"):
        shutil.copy(src / name, tmp_path / name)
    Image.new("L", (5000, 5000)).save(tmp_path / "Texture.png")  # 25 Mpx in a few kilobytes
    assert (tmp_path / "Texture.png").stat().st_size < 100_000
    _expect(tmp_path / "Fox.gltf", r"images\[0\] is 5000x5000 pixels, over the limit of 16777216 pixels", capsys)


def test_a_part_hidden_with_scale_zero_loads_and_renders(assets, tmp_path):
    """Files hide parts with a scale of 0 (8e-28 from a flipped byte, too): it loads, and its normals are finite
    (a LinAlgError at render before); the rotations of the clip read exactly as in the file."""
    from drawover.rig.fk import forward_kinematics
    from drawover.rig.skinning import skin_normals

    src = assets / "RiggedSimple" / "glTF"
    doc = json.loads((src / "RiggedSimple.gltf").read_text())
    anim = doc["animations"][0]
    ch = next(c for c in anim["channels"] if c["target"]["path"] == "scale")
    acc = doc["accessors"][anim["samplers"][ch["sampler"]]["output"]]
    view = doc["bufferViews"][acc["bufferView"]]
    data = bytearray((src / "RiggedSimple0.bin").read_bytes())
    base = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    struct.pack_into("<f", data, base + 4, 8e-28)  # key 0: a near-zero y
    struct.pack_into("<fff", data, base + 12, 0.0, 0.0, 0.0)  # key 1: a whole scale of 0
    (tmp_path / "RiggedSimple0.bin").write_bytes(bytes(data))
    (tmp_path / "RiggedSimple.gltf").write_text(json.dumps(doc))
    c = load_gltf(tmp_path / "RiggedSimple.gltf")
    clip = c.clip(0, 24)
    n = skin_normals(c.mesh, forward_kinematics(c.skeleton, clip), c.mesh.normals)
    assert np.isfinite(n).all() and np.allclose(np.linalg.norm(n, axis=-1)[n.any(axis=-1)], 1.0)
    np.testing.assert_array_equal(clip.rotation, load_gltf(src / "RiggedSimple.gltf").clip(0, 24).rotation)
