"""write_glb: a valid glTF 2.0 binary whose skinning, re-evaluated from the file alone, matches ours."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from drawover.demo.creature import build_creature
from drawover.io import gltf_write
from drawover.io.gltf_write import write_glb
from drawover.rig.skinning import pose_clip

_NP = {5126: np.float32, 5123: np.uint16, 5125: np.uint32, 5121: np.uint8}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


@pytest.fixture(scope="module")
def creature():
    return build_creature()


@pytest.fixture(scope="module")
def glb(creature, tmp_path_factory):
    path = tmp_path_factory.mktemp("glb") / "creature.glb"
    delta = np.zeros((creature.mesh.n_vertices, 3))
    delta[:, 2] = 0.05
    write_glb(creature, path, extra_morph_targets=[("example_0", delta)])
    return path


def _read(gl: pygltflib.GLTF2, blob: bytes, i: int) -> np.ndarray:
    a = gl.accessors[i]
    v = gl.bufferViews[a.bufferView]
    w = _WIDTH[a.type]
    dt = np.dtype(_NP[a.componentType])
    start = (v.byteOffset or 0) + (a.byteOffset or 0)
    out = np.frombuffer(blob, dtype=dt, count=a.count * w, offset=start)
    return out.reshape(a.count, w) if w > 1 else out


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])  # fmt: skip


def _sample(times: np.ndarray, values: np.ndarray, t: float, rotation: bool) -> np.ndarray:
    k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))
    u = float(np.clip((t - times[k]) / (times[k + 1] - times[k]), 0, 1))
    a, b = values[k].astype(np.float64), values[k + 1].astype(np.float64)
    if rotation:  # slerp
        if a @ b < 0:
            b = -b
        th = np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))
        if th < 1e-9:
            return a
        return (np.sin((1 - u) * th) * a + np.sin(u * th) * b) / np.sin(th)
    return a + u * (b - a)


def test_file_is_valid_gltf(glb, creature) -> None:
    data = glb.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data)
    assert magic == b"glTF" and version == 2 and length == len(data)
    gl = pygltflib.GLTF2().load(str(glb))
    blob = gl.binary_blob()
    assert gl.asset.version == "2.0"
    assert (
        gl.buffers[0].byteLength == len(blob) or gl.buffers[0].byteLength + 3 >= len(blob) >= gl.buffers[0].byteLength
    )
    for v in gl.bufferViews:
        assert (v.byteOffset or 0) % 4 == 0
        assert (v.byteOffset or 0) + v.byteLength <= gl.buffers[0].byteLength
    for a in gl.accessors:
        v = gl.bufferViews[a.bufferView]
        size = a.count * _WIDTH[a.type] * np.dtype(_NP[a.componentType]).itemsize
        assert (a.byteOffset or 0) + size <= v.byteLength
    n_sk = creature.skeleton.n_nodes
    assert len(gl.nodes) == n_sk + 1
    mesh_node = [i for i, n in enumerate(gl.nodes) if n.mesh is not None]
    assert mesh_node == [n_sk]
    node = gl.nodes[n_sk]
    assert node.translation is None and node.rotation is None and node.scale is None and node.matrix is None
    assert n_sk in gl.scenes[gl.scene].nodes
    skin = gl.skins[node.skin]
    assert n_sk not in skin.joints
    prim = gl.meshes[node.mesh].primitives[0]
    att = prim.attributes
    pos = gl.accessors[att.POSITION]
    assert pos.componentType == 5126 and pos.type == "VEC3" and pos.min is not None and pos.max is not None
    P = _read(gl, blob, att.POSITION)
    np.testing.assert_allclose(pos.min, P.min(0))
    np.testing.assert_allclose(pos.max, P.max(0))
    assert gl.accessors[att.NORMAL].type == "VEC3"
    assert gl.accessors[att.COLOR_0].type == "VEC4" and gl.accessors[att.COLOR_0].componentType == 5126
    J = _read(gl, blob, att.JOINTS_0)
    W = _read(gl, blob, att.WEIGHTS_0)
    assert gl.accessors[att.JOINTS_0].componentType in (5121, 5123) and J.shape[1] == 4
    assert gl.accessors[att.WEIGHTS_0].componentType == 5126
    assert J.max() < len(skin.joints)
    np.testing.assert_allclose(W.sum(axis=1), 1.0, atol=2e-7)
    idx = gl.accessors[prim.indices]
    assert idx.componentType in (5123, 5125) and idx.type == "SCALAR" and idx.count == 3 * creature.mesh.n_faces
    assert len(prim.targets) == creature.mesh.n_morph + 1
    for t in prim.targets:
        acc = gl.accessors[t["POSITION"] if isinstance(t, dict) else t.POSITION]
        assert acc.min is not None and acc.max is not None
    assert gl.meshes[0].extras["targetNames"][-1] == "example_0"
    mat = gl.materials[prim.material]
    assert mat.pbrMetallicRoughness.baseColorFactor == [1.0, 1.0, 1.0, 1.0]
    for anim in gl.animations:
        for s in anim.samplers:
            inp = gl.accessors[s.input]
            assert inp.min is not None and inp.max is not None and s.interpolation == "LINEAR"
            assert gl.accessors[s.output].componentType == 5126
    ibm = gl.accessors[skin.inverseBindMatrices]
    assert ibm.type == "MAT4" and ibm.count == len(skin.joints)


def test_skinning_from_file_matches_pose_clip(glb, creature) -> None:
    """Plain per-vertex LBS from the file alone (own hierarchy walk, own sampling) vs pose_clip."""
    gl = pygltflib.GLTF2().load(str(glb))
    blob = gl.binary_blob()
    anim = gl.animations[0]
    tracks = {}
    for ch in anim.channels:
        s = anim.samplers[ch.sampler]
        tracks[(ch.target.node, ch.target.path)] = (_read(gl, blob, s.input), _read(gl, blob, s.output))
    parent = {c: i for i, n in enumerate(gl.nodes) for c in (n.children or [])}
    mesh_node = next(i for i, n in enumerate(gl.nodes) if n.mesh is not None)
    skin = gl.skins[gl.nodes[mesh_node].skin]
    ibm = _read(gl, blob, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)
    prim = gl.meshes[0].primitives[0]
    V = _read(gl, blob, prim.attributes.POSITION).astype(np.float64)
    J = _read(gl, blob, prim.attributes.JOINTS_0).astype(np.int64)
    W = _read(gl, blob, prim.attributes.WEIGHTS_0).astype(np.float64)
    clip = creature.clip("dance", fps=24)
    frames = [0, 17, 40, 63, 96]
    ours = pose_clip(creature, clip, np.array(frames))
    height = np.ptp(creature.mesh.positions[:, 1])
    for f, X in zip(frames, ours, strict=True):
        t = f / 24.0

        def local(i: int, t: float = t) -> np.ndarray:
            n = gl.nodes[i]
            tr = np.array(n.translation or [0, 0, 0], float)
            q = np.array(n.rotation or [0, 0, 0, 1], float)
            sc = np.array(n.scale or [1, 1, 1], float)
            if (i, "translation") in tracks:
                tr = _sample(*tracks[(i, "translation")], t, False)
            if (i, "rotation") in tracks:
                q = _sample(*tracks[(i, "rotation")], t, True)
            M = np.eye(4)
            M[:3, :3] = _quat_matrix(q) * sc
            M[:3, 3] = tr
            return M

        def world(i: int) -> np.ndarray:
            return local(i) if i not in parent else world(parent[i]) @ local(i)

        Gs = np.array([world(j) for j in skin.joints]) @ ibm  # (B, 4, 4)
        Vh = np.concatenate([V, np.ones((len(V), 1))], axis=1)
        ref = np.zeros((len(V), 3))
        for k in range(4):  # v = sum_k w_k * G_k * IBM_k * v_hat
            ref += W[:, k, None] * np.einsum("vij,vj->vi", Gs[J[:, k]], Vh)[:, :3]
        np.testing.assert_allclose(ref, X, atol=1e-5 * height)


def test_interrupted_write_leaves_target_untouched(creature, tmp_path, monkeypatch) -> None:
    target = tmp_path / "out.glb"
    target.write_bytes(b"previous contents")

    def broken(f, data):  # noqa: ANN001
        f.write(data[: len(data) // 2])
        raise OSError("disk full")

    monkeypatch.setattr(gltf_write, "_write_chunks", broken)
    with pytest.raises(OSError, match="disk full"):
        write_glb(creature, target)
    assert target.read_bytes() == b"previous contents"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.glb"]


def test_round_trip_through_reader(glb, creature) -> None:
    gltf_read = pytest.importorskip("drawover.io.gltf_read")
    back = gltf_read.load_gltf(glb)
    assert back.mesh.n_vertices == creature.mesh.n_vertices
    assert back.mesh.n_morph == creature.mesh.n_morph + 1
    np.testing.assert_allclose(back.mesh.colors, creature.mesh.colors, atol=2e-6)
    clip_a, clip_b = creature.clip("dance"), back.clip("dance")
    a, b = pose_clip(creature, clip_a), pose_clip(back, clip_b)
    np.testing.assert_allclose(b, a, atol=1e-5 * np.ptp(creature.mesh.positions[:, 1]))
    delta = back.mesh.morph_positions[-1]
    np.testing.assert_allclose(delta[:, 2], 0.05, atol=1e-7)


def test_bad_morph_shape(creature, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="morph target"):
        write_glb(creature, tmp_path / "x.glb", extra_morph_targets=[("bad", np.zeros((3, 3)))])
    assert not any(tmp_path.iterdir())
