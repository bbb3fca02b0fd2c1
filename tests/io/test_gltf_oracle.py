"""Skinning oracle for the glTF reader: drawover's posed vertices against an independent reference.

The reference below reads each file with pygltflib, decodes the accessors itself (byteStride, normalized
integers, sparse substitution, data URIs, external .bin files, the GLB binary chunk), walks the node
hierarchy itself (TRS or column-major ``matrix``), samples the animation itself (LINEAR with its own
slerp, STEP, CUBICSPLINE) and skins by the glTF formula

    v = sum_k w_k * G(joint_k) @ IBM_k @ (v_hat + sum_i m_i * target_i)      (weights renormalised to 1)

ignoring the transform of the skinned mesh's own node (glTF 2.0, section 3.7.3.3); a rigid mesh under a
joint is ``G(node) @ (v_hat + morph)``. Nothing here imports drawover's transforms, FK or skinning: only
the loader, ``Character.clip`` and ``pose_clip`` are exercised, and their output is compared with the
reference at the clip's first frame, two inner frames and its last frame.
"""

from __future__ import annotations

import base64
import json
import struct
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib
import pytest

# --------------------------------------------------------------------------------------------------
# Independent reference implementation
# --------------------------------------------------------------------------------------------------

_COMPONENT_DTYPE = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
_N_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def _raw_json(path: Path) -> dict:
    """The file's JSON, read without pygltflib (which drops ``node.weights``)."""
    data = path.read_bytes()
    if data[:4] == b"glTF":
        length, kind = struct.unpack_from("<II", data, 12)
        assert kind == 0x4E4F534A, "first GLB chunk must be JSON"
        return json.loads(data[20 : 20 + length])
    return json.loads(data)


def _decode_normalized(raw: np.ndarray) -> np.ndarray:
    """glTF 2.0 section 3.11: normalized integer -> float."""
    kind = raw.dtype
    if kind == np.uint8:
        return raw / 255.0
    if kind == np.uint16:
        return raw / 65535.0
    if kind == np.int8:
        return np.maximum(raw / 127.0, -1.0)
    if kind == np.int16:
        return np.maximum(raw / 32767.0, -1.0)
    raise ValueError(f"normalized accessor of {kind} is not allowed")


class RefGltf:
    """A glTF file decoded by the test's own code."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.g = pygltflib.GLTF2().load(str(self.path))
        self.json = _raw_json(self.path)
        self._buffers: dict[int, bytes] = {}
        self._accessors: dict[int, np.ndarray] = {}
        n = len(self.g.nodes)
        self.parent = np.full(n, -1, dtype=np.int64)
        for i, node in enumerate(self.g.nodes):
            for c in node.children or []:
                self.parent[c] = i
        scene = self.g.scenes[self.g.scene if self.g.scene is not None else 0]
        self.order: list[int] = []  # scene nodes, parents before children
        stack = list(reversed(scene.nodes))
        while stack:
            i = stack.pop()
            self.order.append(i)
            stack.extend(reversed(self.g.nodes[i].children or []))
        self.joints = sorted({j for s in self.g.skins for j in s.joints})

    # ---- binary data ----------------------------------------------------------------------------
    def buffer(self, index: int) -> bytes:
        if index not in self._buffers:
            buf = self.g.buffers[index]
            if buf.uri is None:
                data = self.g.binary_blob()
            elif buf.uri.startswith("data:"):
                data = base64.b64decode(buf.uri.split(",", 1)[1])
            else:
                data = (self.path.parent / urllib.parse.unquote(buf.uri)).read_bytes()
            assert len(data) >= buf.byteLength, f"buffer {index} is short"
            self._buffers[index] = data
        return self._buffers[index]

    def _view_elements(self, view_index: int, byte_offset: int, count: int, dtype: np.dtype, n: int) -> np.ndarray:
        view = self.g.bufferViews[view_index]
        data = np.frombuffer(self.buffer(view.buffer), dtype=np.uint8)
        elem = dtype.itemsize * n
        stride = view.byteStride or elem
        start = (view.byteOffset or 0) + byte_offset
        idx = start + np.arange(count)[:, None] * stride + np.arange(elem)[None, :]
        assert count == 0 or idx.max() < (view.byteOffset or 0) + view.byteLength, "accessor overruns its view"
        return data[idx].copy().view(dtype).reshape(count, n)

    def accessor(self, index: int, *, as_float: bool = True) -> np.ndarray:
        """Accessor ``index`` as ``(count, n_components)``: float64 (normalized decoded) or raw ints."""
        key = index if as_float else -1 - index
        if key in self._accessors:
            return self._accessors[key]
        a = self.g.accessors[index]
        dtype = _COMPONENT_DTYPE[a.componentType]
        n = _N_COMPONENTS[a.type]
        if a.type in ("MAT2", "MAT3") and dtype.itemsize < 4:
            raise NotImplementedError("column-padded matrices are not used by the assets")
        if a.bufferView is None:
            raw = np.zeros((a.count, n), dtype=dtype)
        else:
            raw = self._view_elements(a.bufferView, a.byteOffset or 0, a.count, dtype, n)
        if a.sparse is not None:
            sp = a.sparse
            ind = self._view_elements(
                sp.indices.bufferView,
                sp.indices.byteOffset or 0,
                sp.count,
                _COMPONENT_DTYPE[sp.indices.componentType],
                1,
            )[:, 0]
            vals = self._view_elements(sp.values.bufferView, sp.values.byteOffset or 0, sp.count, dtype, n)
            raw = raw.copy()
            raw[ind.astype(np.int64)] = vals
        if not as_float:
            out = raw.astype(np.int64)
        elif a.normalized:
            out = _decode_normalized(raw)
        else:
            out = raw.astype(np.float64)
        self._accessors[key] = out
        return out

    def matrices(self, index: int) -> np.ndarray:
        """A MAT4 accessor as ``(count, 4, 4)`` row-major matrices (glTF stores columns)."""
        return self.accessor(index).reshape(-1, 4, 4).transpose(0, 2, 1)

    # ---- nodes ------------------------------------------------------------------------------------
    def rest_trs(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        node = self.g.nodes[i]
        if node.matrix is not None:
            return None
        t = np.array(node.translation if node.translation is not None else [0.0, 0.0, 0.0], dtype=np.float64)
        r = np.array(node.rotation if node.rotation is not None else [0.0, 0.0, 0.0, 1.0], dtype=np.float64)
        s = np.array(node.scale if node.scale is not None else [1.0, 1.0, 1.0], dtype=np.float64)
        return t, r, s

    def default_weights(self, node_index: int) -> np.ndarray:
        node = self.json["nodes"][node_index]
        mesh = self.json["meshes"][node["mesh"]]
        n_targets = len(mesh["primitives"][0].get("targets", []))
        w = node.get("weights", mesh.get("weights", [0.0] * n_targets))
        return np.array(w, dtype=np.float64)


def ref_quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def ref_trs_matrix(t: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``T @ R @ S`` (glTF 2.0 section 3.5.3)."""
    m = np.eye(4)
    m[:3, :3] = ref_quat_matrix(r) * np.asarray(s, dtype=np.float64)[None, :]
    m[:3, 3] = t
    return m


def ref_slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    """glTF 2.0 Appendix C slerp: the shortest arc, ``a = acos|q0.q1|``, ``s = sign(q0.q1)``."""
    q0 = q0 / np.linalg.norm(q0)  # keys denote rotations: files store them rounded (SimpleSkin: |q| = 1.00024)
    q1 = q1 / np.linalg.norm(q1)
    d = float(np.dot(q0, q1))
    s = -1.0 if d < 0 else 1.0
    a = np.arccos(min(abs(d), 1.0))
    if np.sin(a) < 1e-9:
        q = (1 - u) * q0 + u * s * q1
    else:
        q = np.sin(a * (1 - u)) / np.sin(a) * q0 + s * np.sin(a * u) / np.sin(a) * q1
    return q / np.linalg.norm(q)


def ref_sample(times: np.ndarray, values: np.ndarray, interpolation: str, path: str, t: float) -> np.ndarray:
    """One channel at time ``t``; ``values`` is ``(K, C)`` or for CUBICSPLINE ``(K, 3, C)``."""
    cubic = interpolation == "CUBICSPLINE"
    pts = values[:, 1] if cubic else values
    if t <= times[0] or len(times) == 1:
        out = pts[0].copy()
    elif t >= times[-1]:
        out = pts[-1].copy()
    else:
        k = int(np.searchsorted(times, t, side="right") - 1)
        td = times[k + 1] - times[k]
        u = (t - times[k]) / td
        if interpolation == "STEP":
            out = pts[k].copy()
        elif cubic:
            out = (
                (2 * u**3 - 3 * u**2 + 1) * pts[k]
                + td * (u**3 - 2 * u**2 + u) * values[k, 2]
                + (-2 * u**3 + 3 * u**2) * pts[k + 1]
                + td * (u**3 - u**2) * values[k + 1, 0]
            )
        elif path == "rotation":
            out = ref_slerp(pts[k], pts[k + 1], u)
        else:
            out = (1 - u) * pts[k] + u * pts[k + 1]
    if path == "rotation":
        out = out / np.linalg.norm(out)
    return out


@dataclass
class RefPose:
    world: dict[int, np.ndarray]  # glTF node -> 4x4 world matrix
    weights: dict[int, np.ndarray]  # glTF mesh node -> morph weights


def ref_anim_range(ref: RefGltf, anim_index: int) -> tuple[float, float]:
    """First and last key time over all the animation's samplers (from the data, not accessor.min/max)."""
    anim = ref.g.animations[anim_index]
    ts = [ref.accessor(s.input)[:, 0] for s in anim.samplers]
    return float(min(t[0] for t in ts)), float(max(t[-1] for t in ts))


def ref_pose(ref: RefGltf, anim_index: int | None, t: float) -> RefPose:
    """World matrices of every scene node and morph weights of every mesh node at time ``t``."""
    trs = {i: ref.rest_trs(i) for i in ref.order}
    trs = {i: None if v is None else [x.copy() for x in v] for i, v in trs.items()}
    weights = {i: ref.default_weights(i) for i in ref.order if ref.g.nodes[i].mesh is not None}
    if anim_index is not None:
        anim = ref.g.animations[anim_index]
        for ch in anim.channels:
            smp = anim.samplers[ch.sampler]
            node, path = ch.target.node, ch.target.path
            times = ref.accessor(smp.input)[:, 0]
            vals = ref.accessor(smp.output)
            k = len(times)
            if path == "weights":
                vals = vals.reshape(k, 3, -1) if smp.interpolation == "CUBICSPLINE" else vals.reshape(k, -1)
                weights[node] = ref_sample(times, vals, smp.interpolation, path, t)
                continue
            if smp.interpolation == "CUBICSPLINE":
                vals = vals.reshape(k, 3, vals.shape[1])
            assert trs[node] is not None, "an animated node must not carry a matrix"
            trs[node][("translation", "rotation", "scale").index(path)] = ref_sample(
                times, vals, smp.interpolation, path, t
            )
    world: dict[int, np.ndarray] = {}
    for i in ref.order:  # parents come first
        node = ref.g.nodes[i]
        if trs[i] is None:
            local = np.array(node.matrix, dtype=np.float64).reshape(4, 4).T  # column-major
        else:
            local = ref_trs_matrix(*trs[i])
        world[i] = local if ref.parent[i] < 0 else world[ref.parent[i]] @ local
    return RefPose(world, weights)


@dataclass
class RefInstance:
    mesh: int
    node: int
    primitive: int
    skinned: bool
    n_vertices: int


def ref_instances(ref: RefGltf) -> list[RefInstance]:
    """Skinned primitive instances and rigid ones under a joint: by mesh, then node, then primitive."""
    joint_set = set(ref.joints)

    def under_joint(i: int) -> bool:
        while i >= 0:
            if i in joint_set:
                return True
            i = int(ref.parent[i])
        return False

    out = []
    mesh_nodes = sorted((n.mesh, i) for i, n in enumerate(ref.g.nodes) if n.mesh is not None and i in set(ref.order))
    for m, i in mesh_nodes:
        skinned = ref.g.nodes[i].skin is not None
        if not skinned and not under_joint(i):
            continue
        for p, prim in enumerate(ref.g.meshes[m].primitives):
            n_v = ref.g.accessors[prim.attributes.POSITION].count
            out.append(RefInstance(m, i, p, skinned, n_v))
    return out


def _attribute_sets(prim, stem: str) -> list[int]:
    out, k = [], 0
    while getattr(prim.attributes, f"{stem}_{k}", None) is not None:
        out.append(getattr(prim.attributes, f"{stem}_{k}"))
        k += 1
    return out


def ref_morphed(ref: RefGltf, inst: RefInstance, weights: np.ndarray) -> np.ndarray:
    prim = ref.g.meshes[inst.mesh].primitives[inst.primitive]
    p = ref.accessor(prim.attributes.POSITION).copy()
    for w, target in zip(weights, prim.targets or [], strict=False):
        if target.get("POSITION") is not None and w != 0:
            p += w * ref.accessor(target["POSITION"])
    return p


def ref_skin_data(ref: RefGltf, inst: RefInstance):
    """Joint nodes, IBMs, per-vertex joint slots and renormalised weights of a skinned instance."""
    prim = ref.g.meshes[inst.mesh].primitives[inst.primitive]
    skin = ref.g.skins[ref.g.nodes[inst.node].skin]
    n_j = len(skin.joints)
    ibm = (
        ref.matrices(skin.inverseBindMatrices)
        if skin.inverseBindMatrices is not None
        else np.tile(np.eye(4), (n_j, 1, 1))
    )
    joints = np.concatenate([ref.accessor(a, as_float=False) for a in _attribute_sets(prim, "JOINTS")], axis=1)
    w = np.concatenate([ref.accessor(a) for a in _attribute_sets(prim, "WEIGHTS")], axis=1)
    w = w / w.sum(axis=1, keepdims=True)
    return np.asarray(skin.joints), ibm, joints, w


def ref_vertices(ref: RefGltf, pose: RefPose, instances: list[RefInstance] | None = None) -> np.ndarray:
    """World positions of all instances, concatenated, in straightforward numpy. ``(V, 3)``."""
    out = []
    for inst in ref_instances(ref) if instances is None else instances:
        p = ref_morphed(ref, inst, pose.weights[inst.node])
        if inst.skinned:
            joint_nodes, ibm, jj, w = ref_skin_data(ref, inst)
            m = np.stack([pose.world[int(j)] for j in joint_nodes]) @ ibm  # (J, 4, 4)
            blend = np.einsum("vk,vkab->vab", w, m[jj])
            out.append(np.einsum("vab,vb->va", blend[:, :3, :3], p) + blend[:, :3, 3])
        else:
            g = pose.world[inst.node]
            out.append(p @ g[:3, :3].T + g[:3, 3])
    return np.concatenate(out, axis=0)


def ref_vertices_loop(ref: RefGltf, pose: RefPose) -> np.ndarray:
    """The same formula, one vertex and one influence at a time (for small meshes only)."""
    out = []
    for inst in ref_instances(ref):
        p = ref_morphed(ref, inst, pose.weights[inst.node])
        if not inst.skinned:
            for v in p:
                out.append((pose.world[inst.node] @ np.append(v, 1.0))[:3])
            continue
        joint_nodes, ibm, jj, w = ref_skin_data(ref, inst)
        for v in range(len(p)):
            acc = np.zeros(4)
            for k in range(jj.shape[1]):
                if w[v, k] != 0:
                    j = int(jj[v, k])
                    acc += w[v, k] * (pose.world[int(joint_nodes[j])] @ ibm[j] @ np.append(p[v], 1.0))
            out.append(acc[:3])
    return np.array(out)


# --------------------------------------------------------------------------------------------------
# The cases
# --------------------------------------------------------------------------------------------------

# (file, animation indices to test); at least two clips where the file has several.
CASES = {
    "SimpleSkin/SimpleSkin.gltf": [0],
    "RiggedSimple/RiggedSimple.glb": [0],
    "RiggedSimple/glTF/RiggedSimple.gltf": [0],
    "RiggedFigure/RiggedFigure.glb": [0],
    "CesiumMan/CesiumMan.glb": [0],
    "Fox/Fox.glb": [0, 1, 2],
    "Fox/glTF/Fox.gltf": [1, 2],
    "RecursiveSkeletons/RecursiveSkeletons.glb": [0],
    "RobotExpressive/RobotExpressive.glb": [0, 13, 12],  # Dance, Yes, Wave (all drive Head morph weights)
    "Quaternius_Knight/KnightCharacter.glb": [5, 11],  # Roll (has a scale channel), Walking
    "Quaternius_PlatformerCharacter/Character.glb": [14, 16],  # Walk, Wave
}
SMALL = {"SimpleSkin/SimpleSkin.gltf", "RiggedSimple/RiggedSimple.glb", "RiggedFigure/RiggedFigure.glb"}
# SOURCE.md says "rest pose equals bind pose" (or "= bind pose") for these, and "not the bind pose" for the others.
SOURCE_REST_IS_BIND = {
    "SimpleSkin/SimpleSkin.gltf": True,
    "RiggedSimple/RiggedSimple.glb": True,
    "RiggedSimple/glTF/RiggedSimple.gltf": True,
    "RiggedFigure/RiggedFigure.glb": True,
    "CesiumMan/CesiumMan.glb": True,
    "Fox/Fox.glb": True,
    "Fox/glTF/Fox.gltf": True,
    "RobotExpressive/RobotExpressive.glb": False,
    "Quaternius_Knight/KnightCharacter.glb": False,
    "Quaternius_PlatformerCharacter/Character.glb": False,
}
CLIP_CASES = [(f, a) for f, anims in CASES.items() for a in anims]
FRAMES_PER_SECOND = 30.0


_REF_CACHE: dict[str, RefGltf] = {}
_CHAR_CACHE: dict[str, object] = {}


def _ref(assets: Path, rel: str) -> RefGltf:
    if rel not in _REF_CACHE:
        _REF_CACHE[rel] = RefGltf(assets / rel)
    return _REF_CACHE[rel]


def _character(assets: Path, rel: str):
    if rel not in _CHAR_CACHE:
        gltf_read = pytest.importorskip("drawover.io.gltf_read", reason="the glTF reader is not written yet")
        _CHAR_CACHE[rel] = gltf_read.load_gltf(assets / rel)
    return _CHAR_CACHE[rel]


def _tol(ref_vertices_over_frames: np.ndarray) -> float:
    """1e-5 of the character's height (its vertical extent over the compared frames)."""
    y = ref_vertices_over_frames[..., 1]
    return 1e-5 * float(y.max() - y.min())


def _describe(ref: RefGltf, diff: np.ndarray) -> str:
    """Where the largest error sits: vertex, its instance, its dominant joints."""
    v = int(np.argmax(diff))
    start = 0
    for inst in ref_instances(ref):
        if v < start + inst.n_vertices:
            local = v - start
            msg = f"vertex {v} (mesh {inst.mesh} node {inst.node} prim {inst.primitive} local {local}"
            if inst.skinned:
                joint_nodes, _, jj, w = ref_skin_data(ref, inst)
                infl = [(int(joint_nodes[jj[local, k]]), round(float(w[local, k]), 3)) for k in range(jj.shape[1])]
                names = [(ref.g.nodes[n].name or f"node{n}", wk) for n, wk in infl if wk > 0]
                msg += f", joints {names}"
            else:
                msg += f", rigid on {ref.g.nodes[inst.node].name}"
            n_bad = int((diff > 0).sum())
            return msg + f"); {n_bad} vertices over tolerance"
        start += inst.n_vertices
    return f"vertex {v}"


# --------------------------------------------------------------------------------------------------
# Tests of the reference itself (so that the oracle is trustworthy)
# --------------------------------------------------------------------------------------------------


def test_reference_slerp_and_quaternion() -> None:
    z90 = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    ident = np.array([0.0, 0.0, 0.0, 1.0])
    half = ref_slerp(ident, z90, 0.5)
    np.testing.assert_allclose(half, [0, 0, np.sin(np.pi / 8), np.cos(np.pi / 8)], atol=1e-12)
    # the shortest arc: -z90 is the same rotation, so the halfway point is the same rotation
    np.testing.assert_allclose(ref_quat_matrix(ref_slerp(ident, -z90, 0.5)), ref_quat_matrix(half), atol=1e-12)
    # +90 degrees about z takes +x to +y (right-handed, column vectors)
    np.testing.assert_allclose(ref_quat_matrix(z90) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    m = ref_trs_matrix(np.array([1.0, 2, 3]), z90, np.array([2.0, 1, 1]))
    np.testing.assert_allclose(m @ [1, 0, 0, 1], [1, 4, 3, 1], atol=1e-12)  # scale, then rotate, then move


def test_reference_interpolation_modes() -> None:
    times = np.array([0.0, 1.0, 3.0])
    vals = np.array([[0.0], [2.0], [6.0]])
    assert ref_sample(times, vals, "LINEAR", "translation", 2.0)[0] == pytest.approx(4.0)
    assert ref_sample(times, vals, "STEP", "translation", 2.9)[0] == pytest.approx(2.0)
    assert ref_sample(times, vals, "LINEAR", "translation", -1.0)[0] == pytest.approx(0.0)  # clamped
    assert ref_sample(times, vals, "LINEAR", "translation", 9.0)[0] == pytest.approx(6.0)
    # cubic Hermite with zero tangents: smoothstep between the keys
    cub = np.stack([np.zeros_like(vals), vals, np.zeros_like(vals)], axis=1)
    assert ref_sample(times, cub, "CUBICSPLINE", "translation", 0.5)[0] == pytest.approx(1.0)
    assert ref_sample(times, cub, "CUBICSPLINE", "translation", 0.25)[0] == pytest.approx(2 * (3 / 16 - 2 / 64))


@pytest.mark.parametrize("rel", sorted(SMALL))
def test_reference_numpy_matches_per_vertex_loop(assets: Path, rel: str) -> None:
    ref = _ref(assets, rel)
    t0, t1 = ref_anim_range(ref, 0)
    pose = ref_pose(ref, 0, 0.37 * t0 + 0.63 * t1)
    np.testing.assert_allclose(ref_vertices(ref, pose), ref_vertices_loop(ref, pose), atol=1e-9)


def test_reference_normalized_strided_accessors(assets: Path) -> None:
    """RecursiveSkeletons interleaves POSITION, COLOR_0 (normalized UNSIGNED_BYTE), JOINTS_0 (UNSIGNED_BYTE) and
    WEIGHTS_0 in one 36-byte-stride view: the decoded data must agree with the accessors' min/max and ranges."""
    ref = _ref(assets, "RecursiveSkeletons/RecursiveSkeletons.glb")
    prim = ref.g.meshes[0].primitives[0]
    col = ref.g.accessors[prim.attributes.COLOR_0]
    assert col.normalized and col.componentType == 5121
    assert ref.g.bufferViews[col.bufferView].byteStride == 36
    np.testing.assert_array_equal(ref.accessor(prim.attributes.COLOR_0), 1.0)  # 255 / 255, all white
    joints = ref.accessor(prim.attributes.JOINTS_0, as_float=False)
    assert set(np.unique(joints[:, 0])) == set(range(10))
    w = ref.accessor(prim.attributes.WEIGHTS_0)
    np.testing.assert_array_equal(w, np.tile([1.0, 0, 0, 0], (len(w), 1)))  # one influence per vertex
    for name in ("POSITION", "WEIGHTS_0"):
        acc = ref.g.accessors[getattr(prim.attributes, name)]
        data = ref.accessor(getattr(prim.attributes, name))
        np.testing.assert_allclose(data.min(axis=0), acc.min, atol=1e-6)
        np.testing.assert_allclose(data.max(axis=0), acc.max, atol=1e-6)


# --------------------------------------------------------------------------------------------------
# The oracle
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("rel", list(CASES))
def test_parts_follow_instance_order(assets: Path, rel: str) -> None:
    """``mesh.parts``: by mesh, then instancing node, then primitive; rigid parts under joints included."""
    ref, ch = _ref(assets, rel), _character(assets, rel)
    expected = [(i.mesh, i.node, i.primitive, i.skinned, i.n_vertices) for i in ref_instances(ref)]
    src = ch.skeleton.source_index
    got = [
        (p.mesh_index, int(src[p.node]), p.primitive_index, bool(p.skinned), p.vertex_stop - p.vertex_start)
        for p in ch.mesh.parts
    ]
    assert got == expected
    stops = [p.vertex_stop for p in ch.mesh.parts]
    assert [p.vertex_start for p in ch.mesh.parts] == [0, *stops[:-1]]
    assert ch.mesh.n_vertices == sum(e[-1] for e in expected)


@pytest.mark.parametrize("rel", list(CASES))
def test_bind_positions_are_the_file_positions(assets: Path, rel: str) -> None:
    ref, ch = _ref(assets, rel), _character(assets, rel)
    insts = ref_instances(ref)
    raw = np.concatenate(
        [ref.accessor(ref.g.meshes[i.mesh].primitives[i.primitive].attributes.POSITION) for i in insts]
    )
    np.testing.assert_allclose(ch.mesh.positions, raw, rtol=0, atol=1e-7 * max(1.0, np.abs(raw).max()))


@pytest.mark.parametrize(("rel", "anim"), CLIP_CASES)
def test_posed_vertices_match_reference(assets: Path, rel: str, anim: int) -> None:
    from drawover.rig.skinning import pose_clip

    ref, ch = _ref(assets, rel), _character(assets, rel)
    gl_anim = ref.g.animations[anim]
    if gl_anim.name:
        assert ch.animations[anim].name == gl_anim.name
    t0, t1 = ref_anim_range(ref, anim)
    n = max(2, round((t1 - t0) * FRAMES_PER_SECOND))
    fps = n / (t1 - t0)  # frame n lands on the last key exactly
    clip = ch.clip(anim, fps)
    assert clip.n_frames == n + 1, f"expected {n + 1} frames covering {t0}..{t1} s at {fps} fps"
    frames = np.array([0, round(0.3 * n), n // 2, n])
    times = t0 + frames / fps
    np.testing.assert_allclose(clip.times[frames], times, atol=1e-9)
    assert times[-1] == pytest.approx(t1, abs=1e-9)

    expected = np.stack([ref_vertices(ref, ref_pose(ref, anim, float(t))) for t in times])
    got = pose_clip(ch, clip, frames)
    assert got.shape == expected.shape
    tol = _tol(expected)
    err = np.linalg.norm(got - expected, axis=-1)
    for f, t, e in zip(frames, times, err, strict=True):
        assert e.max() <= tol, (
            f"{rel} clip {anim} ({gl_anim.name}) frame {f} t={t:.6f}s: max error {e.max():.3g} > tol {tol:.3g}; "
            + _describe(ref, np.where(e > tol, e, 0.0))
        )
    # the clip really moves the mesh between the tested frames (or the test would prove little)
    assert np.abs(expected - expected[:1]).max() > 100 * tol


@pytest.mark.parametrize(("rel", "anim"), CLIP_CASES)
def test_node_world_transforms_match_reference(assets: Path, rel: str, anim: int) -> None:
    """Diagnostic companion of the vertex test: FK of every skeleton node against the reference's world matrix."""
    from drawover.rig.fk import forward_kinematics

    ref, ch = _ref(assets, rel), _character(assets, rel)
    t0, _ = ref_anim_range(ref, anim)
    fps = 24.0
    clip = ch.clip(anim, fps)
    frames = np.array([0, clip.n_frames // 2, clip.n_frames - 1])
    g = forward_kinematics(ch.skeleton, clip.frames(frames))
    src = ch.skeleton.source_index
    nodes = np.flatnonzero(src >= 0)
    for f, k in enumerate(frames):
        t = t0 + k / fps
        pose = ref_pose(ref, anim, t)
        expected = np.stack([pose.world[int(src[j])] for j in nodes])
        tol_t = _tol(ref_vertices(ref, pose)[None])
        err_t = np.linalg.norm(g[f, nodes, :3, 3] - expected[:, :3, 3], axis=-1)
        lin = np.linalg.norm(expected[:, :3, :3], axis=(1, 2))
        err_r = np.linalg.norm(g[f, nodes, :3, :3] - expected[:, :3, :3], axis=(1, 2)) / np.maximum(lin, 1e-12)
        bad = np.flatnonzero((err_t > tol_t) | (err_r > 1e-6))
        assert len(bad) == 0, f"{rel} clip {anim} frame {k} (t={t:.4f}s): node world matrices differ at " + str(
            [(ch.skeleton.names[nodes[b]], int(src[nodes[b]]), float(err_t[b]), float(err_r[b])) for b in bad[:8]]
        )


def _rest_skinning_matrices(ref: RefGltf, pose: RefPose, skin_index: int) -> np.ndarray:
    skin = ref.g.skins[skin_index]
    return np.stack([pose.world[j] for j in skin.joints]) @ ref.matrices(skin.inverseBindMatrices)


@pytest.mark.parametrize("rel", list(CASES))
def test_rest_pose(assets: Path, rel: str) -> None:
    """The rest clip poses the mesh as the file's default node transforms do (reference at rest).

    Where every ``world(joint) @ IBM`` of a skin is one common matrix C (checked here; SOURCE.md's "rest pose equals
    bind pose"), the rest-posed instance is the bind mesh carried by C, and where C is the identity (SimpleSkin, Fox)
    it is the bind mesh itself. COLLADA2GLTF files have C = their Z-up-to-Y-up rotation.
    """
    from drawover.rig.clip import rest_clip
    from drawover.rig.skinning import pose_clip

    ref, ch = _ref(assets, rel), _character(assets, rel)
    pose = ref_pose(ref, None, 0.0)
    expected = ref_vertices(ref, pose)
    got = pose_clip(ch, rest_clip(ch.skeleton, ch.mesh.n_morph))[0]
    tol = _tol(expected[None])
    err = np.linalg.norm(got - expected, axis=-1)
    assert err.max() <= tol, f"{rel} rest pose: max error {err.max():.3g}; " + _describe(
        ref, np.where(err > tol, err, 0)
    )

    uniform = {}
    for si in range(len(ref.g.skins)):
        m = _rest_skinning_matrices(ref, pose, si)
        uniform[si] = m[0] if np.abs(m - m[0]).max() <= 1e-4 * max(1.0, np.abs(m[0]).max()) else None
    if rel in SOURCE_REST_IS_BIND:
        assert all(c is not None for c in uniform.values()) == SOURCE_REST_IS_BIND[rel], (
            "SOURCE.md and the file disagree about rest = bind"
        )
    start = 0
    n_checked = 0
    for inst in ref_instances(ref):
        stop = start + inst.n_vertices
        c = uniform.get(ref.g.nodes[inst.node].skin) if inst.skinned else None
        if c is not None:
            bind = ref.accessor(ref.g.meshes[inst.mesh].primitives[inst.primitive].attributes.POSITION)
            np.testing.assert_allclose(got[start:stop], bind @ c[:3, :3].T + c[:3, 3], rtol=0, atol=tol)
            np.testing.assert_allclose(
                ch.mesh.positions[start:stop], bind, rtol=0, atol=1e-9 * max(1, np.abs(bind).max())
            )
            if np.allclose(c, np.eye(4), atol=1e-4):
                np.testing.assert_allclose(got[start:stop], bind, rtol=0, atol=tol)
            n_checked += 1
        start = stop
    assert (n_checked > 0) == bool(SOURCE_REST_IS_BIND.get(rel, n_checked > 0))


def test_morph_targets_match_reference(assets: Path) -> None:
    """RobotExpressive's clips hold the Head weights at zero, so pose non-zero weights explicitly: the rigid Head
    part must become ``G(head) @ (v_hat + sum_i w_i * target_i)``."""
    import dataclasses

    from drawover.rig.skinning import pose_clip

    rel = "RobotExpressive/RobotExpressive.glb"
    ref, ch = _ref(assets, rel), _character(assets, rel)
    head_node = [i for i, n in enumerate(ref.g.nodes) if n.mesh is not None and ref.g.meshes[n.mesh].name == "Head"][0]
    names = ref.json["meshes"][ref.g.nodes[head_node].mesh]["extras"]["targetNames"]
    assert list(ch.mesh.morph_names) == names
    anim = 12  # Wave
    t0, t1 = ref_anim_range(ref, anim)
    fps = 24.0
    clip = ch.clip(anim, fps)
    frames = np.array([0, clip.n_frames // 2])
    weights = np.array([[0.7, 0.0, 0.4], [0.2, 0.9, 0.5]])
    mw = clip.morph_weights.copy()
    mw[frames] = weights
    clip = dataclasses.replace(clip, morph_weights=mw)
    got = pose_clip(ch, clip, frames)
    expected = []
    for k, w in zip(frames, weights, strict=True):
        pose = ref_pose(ref, anim, t0 + k / fps)
        pose.weights[head_node] = w
        expected.append(ref_vertices(ref, pose))
    expected = np.stack(expected)
    tol = _tol(expected)
    err = np.linalg.norm(got - expected, axis=-1)
    assert err.max() <= tol, f"{rel} morphs: max error {err.max():.3g}; " + _describe(
        ref, np.where(err[-1] > tol, err[-1], 0)
    )
    # the morphs do move the face by far more than the tolerance
    no_morph = ref_vertices(ref, ref_pose(ref, anim, t0 + frames[-1] / fps))
    assert np.abs(expected[-1] - no_morph).max() > 100 * tol
