"""export_stylized: the stylized .glb reproduces the internal result and keeps everything the source had.

The truth each asset is held to is written here, not taken from drawover's rig code: forward kinematics
of the edited clip (T @ R @ S per node, parents first) and linear blend skinning of
``v_hat + sum_m mu_m delta_m + sum_k alpha_k d_k`` with the character's bind data. The exported file is read
back with :func:`~drawover.io.gltf_read.load_gltf`, its ``stylized`` clip sampled at its own keys and posed;
the two must agree at every frame to 1e-5 of the character's height. Structure and validity are checked on
the file itself (pygltflib and the raw JSON).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import struct
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from drawover.io import gltf_write
from drawover.io.bvh import load_bvh
from drawover.io.gltf_export import clip_to_animation, export_stylized
from drawover.io.gltf_read import load_gltf
from drawover.rig.animation import sample_animation
from drawover.rig.clip import Clip
from drawover.rig.skinning import pose_clip

NAMES = ["example_f012", "example_f030"]

# name: (path under assets, another clip to compare, extra edit)
CASES = {
    "CesiumMan": ("CesiumMan/CesiumMan.glb", None, "matrix_root"),
    "Fox": ("Fox/Fox.glb", "Walk", "joint"),
    "Fox_gltf": ("Fox/glTF/Fox.gltf", "Run", "joint"),
    "RobotExpressive": ("RobotExpressive/RobotExpressive.glb", "Wave", "joint"),
    "RecursiveSkeletons": ("RecursiveSkeletons/RecursiveSkeletons.glb", None, "joint"),
    "Knight": ("Quaternius_Knight/KnightCharacter.glb", "HumanArmature|Idle", "joint"),
}


# --------------------------------------------------------------------------------------------------
# Plain reference: quaternions, FK and LBS written out here
# --------------------------------------------------------------------------------------------------


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """``(..., 4)`` xyzw -> ``(..., 3, 3)``."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _axis_angle_quat(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    half = np.asarray(angle, dtype=np.float64)[..., None] / 2
    return np.concatenate([np.sin(half) * axis, np.cos(half)], axis=-1)


def _hamilton(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        -1,
    )


def _reference_vertices(character, clip: Clip, offsets: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """World vertices ``(T, V, 3)`` of the stylized mesh: LBS of (v_hat + morphs + sum alpha_k d_k)."""
    sk, mesh = character.skeleton, character.mesh
    T, J = clip.n_frames, sk.n_nodes
    L = np.zeros((T, J, 4, 4))
    L[..., :3, :3] = _quat_matrix(clip.rotation) * clip.scale[..., None, :]
    L[..., :3, 3] = clip.translation
    L[..., 3, 3] = 1
    G = np.zeros_like(L)
    for j in range(J):  # parents first
        p = sk.parents[j]
        G[:, j] = L[:, j] if p < 0 else G[:, p] @ L[:, j]
    base = mesh.positions[None] + np.einsum("tm,mvc->tvc", clip.morph_weights, mesh.morph_positions)
    base = base + np.einsum("tk,kvc->tvc", alpha, offsets)
    out = np.zeros((T, mesh.n_vertices, 3))
    M = G[:, mesh.bone_node] @ mesh.inverse_bind  # (T, B, 4, 4)
    for k in range(mesh.bone_index.shape[1]):
        Mk = M[:, mesh.bone_index[:, k]]
        w = mesh.bone_weight[None, :, k, None]
        out += w * (np.einsum("tvij,tvj->tvi", Mk[..., :3, :3], base) + Mk[..., :3, 3])
    return out


def _height(character) -> float:
    return float(np.ptp(pose_clip(character, character.clip(0, 24.0), frames=slice(0, 1))[0], axis=0).max())


def _raw_json(path: Path) -> tuple[dict, bytes | None]:
    data = path.read_bytes()
    if data[:4] != b"glTF":
        return json.loads(data), None
    n, kind = struct.unpack_from("<II", data, 12)
    assert kind == 0x4E4F534A
    doc = json.loads(data[20 : 20 + n])
    off = 20 + n
    m, kind = struct.unpack_from("<II", data, off)
    assert kind == 0x004E4942
    return doc, data[off + 8 : off + 8 + m]


def _accessor_bytes(gl: dict, blob: bytes | None, path: Path, index: int) -> bytes:
    """The bytes of a tightly packed, non-sparse accessor (the file's own layout, read here)."""
    acc = gl["accessors"][index]
    view = gl["bufferViews"][acc["bufferView"]]
    buf = gl["buffers"][view["buffer"]]
    data = blob if "uri" not in buf else (path.parent / buf["uri"]).read_bytes()
    size = {5126: 4, 5125: 4, 5123: 2, 5122: 2, 5121: 1, 5120: 1}[acc["componentType"]]
    n_comp = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc["type"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return data[start : start + acc["count"] * n_comp * size]


# --------------------------------------------------------------------------------------------------
# The exported cases
# --------------------------------------------------------------------------------------------------


def _edited_clip(character, edit: str) -> Clip:
    """The character's first clip at 24 fps, with a rotation ramp on one node so the edit shows."""
    clip = character.clip(0, 24.0)
    sk = character.skeleton
    T = clip.n_frames
    if edit == "matrix_root":  # a node defined by `matrix` in the file (CesiumMan's Z_UP root)
        node = int(np.flatnonzero(sk.source_index == 0)[0])
    else:  # a joint deep enough to move a limb
        joints = sk.joint_indices
        node = int(joints[len(joints) // 2])
    ramp = _axis_angle_quat([0.3, 1.0, 0.2], np.linspace(0.0, 0.4, T))
    rot = clip.rotation.copy()
    rot[:, node] = _hamilton(rot[:, node], ramp)
    return dataclasses.replace(clip, rotation=rot)


def _offsets(character, rng: np.random.Generator) -> np.ndarray:
    """Two smooth random bind-space offset fields, a few percent of the mesh size. ``(2, V, 3)``."""
    p = character.mesh.positions
    size = float(np.ptp(p, axis=0).max())
    out = []
    for _ in range(2):
        freq = rng.normal(size=(3, 3)) * 2.0 / size
        phase = rng.uniform(0, 2 * np.pi, size=3)
        out.append(0.03 * size * np.sin(p @ freq + phase))
    return np.stack(out)


def _alpha(T: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, T)
    bump = np.clip(1 - np.abs(s - 0.6) / 0.3, 0, 1)
    return np.stack([s, 3 * bump**2 - 2 * bump**3], axis=1)


@dataclasses.dataclass
class Exported:
    name: str
    source: Path
    out: Path
    character: object
    clip: Clip
    offsets: np.ndarray
    alpha: np.ndarray
    other: str | None


@pytest.fixture(scope="module", params=list(CASES))
def exported(request, assets, tmp_path_factory) -> Exported:
    rel, other, edit = CASES[request.param]
    source = assets / rel
    character = load_gltf(source)
    clip = _edited_clip(character, edit)
    offsets = _offsets(character, np.random.default_rng(7))
    alpha = _alpha(clip.n_frames)
    before = hashlib.sha256(source.read_bytes()).hexdigest()
    out = tmp_path_factory.mktemp(request.param) / "stylized.glb"
    export_stylized(character, out, clip=clip, offsets=offsets, alpha=alpha, example_names=NAMES)
    assert hashlib.sha256(source.read_bytes()).hexdigest() == before, "the source file was modified"
    return Exported(request.param, source, out, character, clip, offsets, alpha, other)


def test_stylized_clip_reproduces_internal_result(exported: Exported) -> None:
    ch, clip = exported.character, exported.clip
    truth = _reference_vertices(ch, clip, exported.offsets, exported.alpha)
    back = load_gltf(exported.out)
    anim = back.animation("stylized")
    keys = next(c for c in anim.channels if c.path == "weights").times  # the new targets' weights: every frame
    assert all(c.times[0] >= 0 and c.times[-1] <= keys[-1] + 1e-6 for c in anim.channels)  # within the frames
    assert len(keys) == clip.n_frames
    np.testing.assert_allclose(keys, np.arange(clip.n_frames) / clip.fps, rtol=0, atol=1e-6)  # from t = 0
    # same vertex order as the source (mesh, node, primitive), even where meshes were copied per instance
    src_parts = [(int(ch.skeleton.source_index[p.node]), p.primitive_index, p.vertex_start) for p in ch.mesh.parts]
    out_parts = [(int(back.skeleton.source_index[p.node]), p.primitive_index, p.vertex_start) for p in back.mesh.parts]
    assert src_parts == out_parts
    np.testing.assert_array_equal(back.mesh.positions, ch.mesh.positions)
    # a player evaluates frame k at the file's key k (k / fps rounded to float32)
    played = sample_animation(anim, back.skeleton, clip.fps, back.mesh.morph_default, times=keys)
    got = pose_clip(back, played)
    err = np.abs(got - truth).max() / _height(ch)
    print(f"{exported.name}: max error {err:.2e} x height over {clip.n_frames} frames")
    assert err <= 1e-5
    # the reader's own sampling at the clip's fps finds every frame too
    assert back.clip("stylized", clip.fps).n_frames == clip.n_frames


def test_other_clips_and_assets_are_kept(exported: Exported) -> None:
    src = pygltflib.GLTF2().load(str(exported.source))
    out = pygltflib.GLTF2().load(str(exported.out))
    assert [a.name for a in out.animations] == [a.name for a in src.animations] + ["stylized"]
    assert [n.name for n in out.nodes] == [n.name for n in src.nodes]
    assert [n.children for n in out.nodes] == [n.children for n in src.nodes]
    assert out.materials == src.materials
    assert out.textures == src.textures and out.samplers == src.samplers
    assert out.cameras == src.cameras and out.scenes == src.scenes
    src_raw, src_blob = _raw_json(exported.source)
    out_raw, out_blob = _raw_json(exported.out)
    # skins: the same, up to the index of their matrices' accessor (dropped accessors renumber the rest)
    assert [dataclasses.replace(s, inverseBindMatrices=None) for s in out.skins] == [
        dataclasses.replace(s, inverseBindMatrices=None) for s in src.skins
    ]
    for s_skin, o_skin in zip(src.skins, out.skins, strict=True):
        if s_skin.inverseBindMatrices is not None:
            src_ibm = _accessor_bytes(src_raw, src_blob, exported.source, s_skin.inverseBindMatrices)
            assert _accessor_bytes(out_raw, out_blob, exported.out, o_skin.inverseBindMatrices) == src_ibm
    assert len(out.images) == len(src.images)
    for i, img in enumerate(out.images):  # every image is embedded, byte for byte
        assert img.uri is None and img.bufferView is not None and img.mimeType
        v = out.bufferViews[img.bufferView]
        data = out_blob[v.byteOffset : v.byteOffset + v.byteLength]
        s_img = src.images[i]
        if s_img.uri:
            expected = (exported.source.parent / s_img.uri).read_bytes()
        else:
            sv = src.bufferViews[s_img.bufferView]
            expected = src_blob[(sv.byteOffset or 0) : (sv.byteOffset or 0) + sv.byteLength]
        assert data == expected
    # existing morph targets keep their names, in front of the new ones
    for m, sm in enumerate(src_raw["meshes"]):
        names = (sm.get("extras") or {}).get("targetNames")
        if names:
            assert out.meshes[m].extras["targetNames"] == names + NAMES
    # another clip poses exactly as in the source
    if exported.other is not None:
        a, b = exported.character, load_gltf(exported.out)
        va = pose_clip(a, a.clip(exported.other, 24.0))
        vb = pose_clip(b, b.clip(exported.other, 24.0))
        assert np.abs(va - vb).max() <= 1e-9 * _height(a)


def test_file_follows_gltf_rules(exported: Exported) -> None:
    gl, blob = _raw_json(exported.out)
    data = exported.out.read_bytes()
    assert struct.unpack_from("<4sII", data) == (b"glTF", 2, len(data))
    assert len(gl["buffers"]) == 1 and "uri" not in gl["buffers"][0]
    assert gl["buffers"][0]["byteLength"] <= len(blob) < gl["buffers"][0]["byteLength"] + 4
    for v in gl["bufferViews"]:
        assert v["buffer"] == 0 and v.get("byteOffset", 0) % 4 == 0
        assert v.get("byteOffset", 0) + v["byteLength"] <= gl["buffers"][0]["byteLength"]
    nodes, meshes, accessors = gl["nodes"], gl["meshes"], gl["accessors"]
    for mesh in meshes:
        counts = {len(p.get("targets", [])) for p in mesh["primitives"]}
        assert len(counts) == 1, f"mesh {mesh.get('name')} has primitives with {counts} targets"
        n = counts.pop()
        if n:
            assert len(mesh["extras"]["targetNames"]) == n
            assert mesh.get("weights") is None or len(mesh["weights"]) == n
        for p in mesh["primitives"]:
            for t in p.get("targets", []):
                acc = accessors[t["POSITION"]]
                assert "min" in acc and "max" in acc and acc["count"] == accessors[p["attributes"]["POSITION"]]["count"]
    for node in nodes:
        if "weights" in node:
            assert len(node["weights"]) == len(meshes[node["mesh"]]["primitives"][0].get("targets", []))
    for anim in gl["animations"]:
        for ch in anim["channels"]:
            node = nodes[ch["target"]["node"]]
            assert "matrix" not in node, "an animation targets a node defined by matrix"
            if ch["target"]["path"] != "weights":
                continue
            smp = anim["samplers"][ch["sampler"]]
            per_key = 3 if smp.get("interpolation") == "CUBICSPLINE" else 1
            n_targets = len(meshes[node["mesh"]]["primitives"][0]["targets"])
            assert accessors[smp["output"]]["count"] == accessors[smp["input"]]["count"] * per_key * n_targets
    # every mesh node of the character carries the two new targets, with the test's deltas (min/max of them)
    ch = exported.character
    for part in ch.mesh.parts:
        g = int(ch.skeleton.source_index[part.node])
        prim = meshes[nodes[g]["mesh"]]["primitives"][part.primitive_index]
        for k in range(2):
            acc = accessors[prim["targets"][-2 + k]["POSITION"]]
            d = exported.offsets[k, part.vertex_start : part.vertex_stop].astype(np.float32)
            np.testing.assert_array_equal(acc["min"], np.minimum(d.min(axis=0), 0 if "sparse" in acc else np.inf))
            np.testing.assert_array_equal(acc["max"], np.maximum(d.max(axis=0), 0 if "sparse" in acc else -np.inf))
    if exported.name == "RecursiveSkeletons":  # one mesh, 84 instances: each gets its own copy
        holders = [n["mesh"] for n in nodes if "mesh" in n]
        assert len(holders) == 84 and len(set(holders)) == 84 and len(meshes) == 84


# --------------------------------------------------------------------------------------------------
# Characters without a source glTF, failures, helpers
# --------------------------------------------------------------------------------------------------


def test_bvh_character_is_written_from_scratch(assets, tmp_path) -> None:
    character = load_bvh(assets / "bvh_cmu_jumping_jacks" / "jumping_jacks.bvh")
    clip = _edited_clip(character, "joint").frames(slice(0, 40))
    offsets = _offsets(character, np.random.default_rng(3))
    alpha = _alpha(clip.n_frames)
    out = tmp_path / "bvh_stylized.glb"
    export_stylized(character, out, clip=clip, offsets=offsets, alpha=alpha, example_names=NAMES)
    back = load_gltf(out)
    assert back.clip_names == character.clip_names + ("stylized",)
    assert back.mesh.morph_names[-2:] == tuple(NAMES)
    anim = back.animation("stylized")
    keys = anim.channels[0].times
    played = sample_animation(anim, back.skeleton, clip.fps, back.mesh.morph_default, times=keys)
    truth = _reference_vertices(character, clip, offsets, alpha)
    assert np.abs(pose_clip(back, played) - truth).max() <= 1e-5 * _height(character)


@pytest.mark.parametrize("rel", ["Fox/Fox.glb", "bvh_cmu_jumping_jacks/jumping_jacks.bvh"])
def test_interrupted_export_leaves_nothing(assets, tmp_path, monkeypatch, rel) -> None:
    source = assets / rel
    character = load_bvh(source) if source.suffix == ".bvh" else load_gltf(source)
    clip = character.clip(0, 24.0)
    offsets = _offsets(character, np.random.default_rng(1))
    before = source.read_bytes()
    old = tmp_path / "old.glb"
    old.write_bytes(b"previous export")

    def broken(f, data: bytes) -> None:  # noqa: ANN001
        f.write(data[: len(data) // 2])
        raise OSError("disk full")

    monkeypatch.setattr(gltf_write, "_write_chunks", broken)
    for target in (tmp_path / "new.glb", old):
        with pytest.raises(OSError, match="disk full"):
            export_stylized(
                character, target, clip=clip, offsets=offsets, alpha=_alpha(clip.n_frames), example_names=NAMES
            )
    assert not (tmp_path / "new.glb").exists()
    assert old.read_bytes() == b"previous export"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.glb"]
    assert source.read_bytes() == before


def test_bad_arguments_are_refused(assets, tmp_path) -> None:
    source = assets / "Fox" / "Fox.glb"
    character = load_gltf(source)
    clip = character.clip(0, 24.0)
    T, V = clip.n_frames, character.mesh.n_vertices
    good = {"clip": clip, "offsets": np.zeros((2, V, 3)), "alpha": np.zeros((T, 2)), "example_names": NAMES}
    with pytest.raises(ValueError, match="offsets"):
        export_stylized(character, tmp_path / "a.glb", **{**good, "offsets": np.zeros((2, V - 1, 3))})
    with pytest.raises(ValueError, match="alpha"):
        export_stylized(character, tmp_path / "a.glb", **{**good, "alpha": np.zeros((T + 1, 2))})
    with pytest.raises(ValueError, match="NaN"):
        export_stylized(character, tmp_path / "a.glb", **{**good, "alpha": np.full((T, 2), np.nan)})
    with pytest.raises(ValueError, match="distinct"):
        export_stylized(character, tmp_path / "a.glb", **{**good, "example_names": ["a", "a"]})
    with pytest.raises(ValueError, match=r"\.glb"):
        export_stylized(character, tmp_path / "a.gltf", **good)
    with pytest.raises(ValueError, match="source file"):
        export_stylized(character, source, **good)
    assert list(tmp_path.iterdir()) == []


def test_name_clash_and_reexport(assets, tmp_path) -> None:
    """Stylizing a stylized file again keeps the first result and adds a second clip and targets."""
    character = load_gltf(assets / "Fox" / "Fox.glb")
    clip = character.clip(0, 24.0)
    offsets = _offsets(character, np.random.default_rng(2))
    alpha = _alpha(clip.n_frames)
    first = tmp_path / "first.glb"
    export_stylized(character, first, clip=clip, offsets=offsets, alpha=alpha, example_names=NAMES)
    again = load_gltf(first)
    second = tmp_path / "second.glb"
    restyle = {"clip": again.clip("stylized", 24.0), "offsets": offsets, "alpha": alpha}
    export_stylized(again, second, **restyle, example_names=["more_a", "more_b"])
    back = load_gltf(second)
    assert back.clip_names == ("Survey", "Walk", "Run", "stylized", "stylized_2")
    assert back.mesh.morph_names == (*NAMES, "more_a", "more_b")


def test_clip_to_animation_keys_every_frame_from_zero() -> None:
    from drawover.rig.skeleton import Skeleton

    sk = Skeleton(
        names=("root", "arm"),
        parents=np.array([-1, 0]),
        rest_translation=np.zeros((2, 3)),
        rest_rotation=np.tile([0.0, 0, 0, 1], (2, 1)),
        rest_scale=np.ones((2, 3)),
        is_joint=np.array([True, True]),
        source_index=np.array([0, 1]),
    )
    T = 5
    rot = np.tile([0.0, 0, 0, 1], (T, 2, 1))
    rot[:, 1] = _axis_angle_quat([0, 0, 1], np.linspace(0, 3.0, T))
    rot[2, 1] *= -1  # same rotation, other sign: the keys must be made continuous
    tra = np.zeros((T, 2, 3))
    clip = Clip("c", 10.0, 1.5, rot, tra, np.ones((T, 2, 3)), np.linspace(0, 1, T)[:, None])
    anim = clip_to_animation(clip, sk, morph_node=np.array([0]), force=[(0, "translation")])
    paths = sorted((c.node, c.path) for c in anim.channels)
    assert paths == [(0, "translation"), (0, "weights"), (1, "rotation")]
    for c in anim.channels:
        np.testing.assert_allclose(c.times, np.arange(T) / 10.0)
    r = next(c for c in anim.channels if c.path == "rotation").values
    assert np.all(np.sum(r[1:] * r[:-1], axis=1) > 0)
    np.testing.assert_allclose(np.abs(np.sum(r * rot[:, 1], axis=1)), 1.0)


def test_mostly_zero_offsets_are_sparse_and_exact(assets, tmp_path) -> None:
    """Knight: deltas on a tenth of one primitive only; the rest are sparse or all-zero accessors."""
    character = load_gltf(assets / "Quaternius_Knight" / "KnightCharacter.glb")
    clip = character.clip(0, 24.0)
    part = character.mesh.parts[1]
    offsets = np.zeros((2, character.mesh.n_vertices, 3))
    moving = np.arange(part.vertex_start, part.vertex_stop, 10)
    offsets[:, moving] = _offsets(character, np.random.default_rng(5))[:, moving]
    out = tmp_path / "sparse.glb"
    export_stylized(character, out, clip=clip, offsets=offsets, alpha=_alpha(clip.n_frames), example_names=NAMES)
    gl, _ = _raw_json(out)
    prims = gl["meshes"][part.mesh_index]["primitives"]
    for p, prim in enumerate(prims):
        for t in prim["targets"][-2:]:
            acc = gl["accessors"][t["POSITION"]]
            assert "bufferView" not in acc
            assert ("sparse" in acc) == (p == part.primitive_index)
            if p == part.primitive_index:
                assert acc["sparse"]["count"] == len(moving)
    back = load_gltf(out)
    np.testing.assert_array_equal(back.mesh.morph_positions[-2:], offsets.astype(np.float32))
    keys = back.animation("stylized").channels[0].times
    played = sample_animation(back.animation("stylized"), back.skeleton, 24.0, back.mesh.morph_default, times=keys)
    truth = _reference_vertices(character, clip, offsets, _alpha(clip.n_frames))
    assert np.abs(pose_clip(back, played) - truth).max() <= 1e-5 * _height(character)


def test_character_that_no_longer_matches_its_source_is_refused(assets, tmp_path) -> None:
    from drawover.errors import BadFileError

    fox = load_gltf(assets / "Fox" / "Fox.glb")
    impostor = dataclasses.replace(fox, source=assets / "CesiumMan" / "CesiumMan.glb")
    clip = fox.clip(0, 24.0)
    V, T = fox.mesh.n_vertices, clip.n_frames
    with pytest.raises(BadFileError, match="reload the character"):
        export_stylized(
            impostor,
            tmp_path / "x.glb",
            clip=clip,
            offsets=np.zeros((1, V, 3)),
            alpha=np.zeros((T, 1)),
            example_names=["a"],
        )
    assert list(tmp_path.iterdir()) == []
