"""Write a :class:`~drawover.rig.character.Character` as a glTF 2.0 binary (``.glb``).

Layout of the file:

* one node per skeleton node, in skeleton order (glTF node ``i`` is skeleton node ``i``), with its rest
  translation / rotation / scale; then one extra node holding the skinned mesh, at the scene root with
  an identity transform (the spec ignores a skinned mesh node's transform; we keep it identity so
  every viewer agrees);
* one mesh with one primitive: ``POSITION`` (float32, with min/max), ``NORMAL``, ``TEXCOORD_0``,
  ``COLOR_0`` (float32 RGBA, linear light), ``JOINTS_n`` (uint16) and ``WEIGHTS_n`` (float32, each row
  summing to 1), uint16/uint32 indices, and one morph target per existing and extra target (an extra
  one mostly zero is stored sparse);
* one skin whose joints are the mesh's bones, with column-major ``inverseBindMatrices``;
* one material that multiplies ``COLOR_0`` by a white ``baseColorFactor``;
* one glTF animation per :class:`~drawover.rig.animation.Animation`, keeping each channel's keys
  and interpolation (``weights`` channels drive the mesh node and list every morph target).

Every buffer view starts on a 4-byte boundary. The file is written to a temporary file in the same
folder and renamed over ``path`` only when complete.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pygltflib as g

from drawover.io.files import atomic_path
from drawover.io.gltf_read import srgb_to_linear
from drawover.rig.animation import Animation
from drawover.rig.character import Character

_ARRAY_BUFFER = 34962
_ELEMENT_ARRAY_BUFFER = 34963
_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
_COMPONENT = {np.dtype(np.float32): g.FLOAT, np.dtype(np.uint16): g.UNSIGNED_SHORT, np.dtype(np.uint32): g.UNSIGNED_INT}


class _Builder:
    """Accumulates buffer views and accessors in one binary blob."""

    def __init__(self) -> None:
        self.gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="drawover"))
        self.chunks: list[bytes] = []
        self.offset = 0

    def accessor(
        self, data: np.ndarray, *, target: int | None = None, minmax: bool = False, width: int | None = None
    ) -> int:
        """Add ``data`` ``(N, C)`` or ``(N,)`` as a tightly packed view plus an accessor; its index."""
        a = np.ascontiguousarray(data)
        n_comp = width if width is not None else (1 if a.ndim == 1 else int(np.prod(a.shape[1:])))
        count = a.size // n_comp
        raw = a.tobytes()
        view = g.BufferView(buffer=0, byteOffset=self.offset, byteLength=len(raw), target=target)
        self.chunks.append(raw)
        pad = (-len(raw)) % 4
        self.chunks.append(b"\0" * pad)
        self.offset += len(raw) + pad
        self.gltf.bufferViews.append(view)
        acc = g.Accessor(
            bufferView=len(self.gltf.bufferViews) - 1,
            byteOffset=0,
            componentType=_COMPONENT[a.dtype],
            count=count,
            type=_TYPES[n_comp],
        )
        if minmax and count:
            flat = a.reshape(count, n_comp)
            cast = float if a.dtype == np.float32 else int
            acc.min = [cast(x) for x in flat.min(axis=0)]
            acc.max = [cast(x) for x in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def _view(self, raw: bytes, target: int | None = None) -> int:
        self.gltf.bufferViews.append(g.BufferView(buffer=0, byteOffset=self.offset, byteLength=len(raw), target=target))
        pad = (-len(raw)) % 4
        self.chunks += [raw, b"\0" * pad]
        self.offset += len(raw) + pad
        return len(self.gltf.bufferViews) - 1

    def delta_accessor(self, delta: np.ndarray) -> int:
        """A morph target's POSITION deltas ``(V, 3)``: sparse (only the moving vertices) when that is smaller."""
        d = np.ascontiguousarray(delta, dtype=np.float32)
        moving = np.flatnonzero(np.any(d != 0, axis=1))
        index = np.dtype(np.uint16 if len(d) <= 65535 else np.uint32)
        if len(moving) * (12 + index.itemsize) >= 12 * len(d):
            return self.accessor(d, target=_ARRAY_BUFFER, minmax=True)
        acc = g.Accessor(componentType=g.FLOAT, count=len(d), type="VEC3", min=[0.0] * 3, max=[0.0] * 3)
        acc.byteOffset = None  # no buffer view: zeros (a byteOffset would need one)
        if len(moving):
            acc.sparse = g.Sparse(
                count=len(moving),
                indices=g.AccessorSparseIndices(
                    bufferView=self._view(moving.astype(index).tobytes()), componentType=_COMPONENT[index]
                ),
                values=g.AccessorSparseValues(bufferView=self._view(d[moving].tobytes())),
            )
            # the other vertices keep the zero base
            acc.min = [float(x) for x in np.minimum(d[moving].min(axis=0), 0)]
            acc.max = [float(x) for x in np.maximum(d[moving].max(axis=0), 0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def blob(self) -> bytes:
        return b"".join(self.chunks)


def _packed_skin(bone_index: np.ndarray, bone_weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pad influences to a multiple of 4 and renormalise in float32. ``(V, K) -> (V, 4n) uint16, float32``."""
    k = bone_index.shape[1]
    k4 = max(4, -(-k // 4) * 4)
    idx = np.zeros((len(bone_index), k4), dtype=np.uint16)
    w = np.zeros((len(bone_index), k4), dtype=np.float64)
    idx[:, :k] = bone_index
    w[:, :k] = np.where(bone_weight > 0, bone_weight, 0.0)
    idx[w == 0] = 0
    w /= np.maximum(w.sum(axis=1, keepdims=True), 1e-30)
    w32 = w.astype(np.float32)
    # make the float32 rows sum to 1 as closely as float32 allows: put the residual on the largest
    big = np.argmax(w32, axis=1)
    rows = np.arange(len(w32))
    w32[rows, big] += np.float32(1.0) - w32.sum(axis=1, dtype=np.float32)
    return idx, w32


def _add_animation(b: _Builder, anim: Animation, mesh_node: int, n_morph: int, morph_default: np.ndarray) -> None:
    samplers, channels = [], []
    for ch in anim.channels:  # a loop over channels, each written as two arrays
        times = np.asarray(ch.times, dtype=np.float32)
        values = np.asarray(ch.values, dtype=np.float64)
        cubic = ch.interpolation == "CUBICSPLINE"
        node = ch.node
        if ch.path == "weights":
            node = mesh_node
            comps = values.shape[-1]
            targets = np.arange(comps) if ch.targets is None else np.asarray(ch.targets, dtype=np.int64)
            full = np.broadcast_to(morph_default, values.shape[:-1] + (n_morph,)).copy()
            if cubic:
                full[..., 0, :] = 0.0
                full[..., 2, :] = 0.0
            full[..., targets] = values[..., : len(targets)]
            out = full.reshape(-1).astype(np.float32)
            width = 1
        else:
            width = {"translation": 3, "rotation": 4, "scale": 3}[ch.path]
            out = values.reshape(-1, width).astype(np.float32)
        inp = b.accessor(times, minmax=True)
        outp = b.accessor(out, width=width)
        samplers.append(g.AnimationSampler(input=inp, output=outp, interpolation=ch.interpolation))
        channels.append(
            g.AnimationChannel(sampler=len(samplers) - 1, target=g.AnimationChannelTarget(node=node, path=ch.path))
        )
    b.gltf.animations.append(g.Animation(name=anim.name, samplers=samplers, channels=channels))


def _write_chunks(f, data: bytes) -> None:  # noqa: ANN001 - a binary file object
    """Write ``data`` in pieces (a seam the tests use to simulate a failure mid-write)."""
    step = 1 << 20
    for i in range(0, len(data), step):  # a loop over megabytes
        f.write(data[i : i + step])


def glb_bytes(
    character: Character,
    *,
    animations: Sequence[Animation] | None = None,
    extra_morph_targets: Sequence[tuple[str, np.ndarray]] | None = None,
) -> bytes:
    """The ``.glb`` file contents of :func:`write_glb` (same parameters), as bytes."""
    sk, mesh = character.skeleton, character.mesh
    anims = tuple(character.animations if animations is None else animations)
    extra = list(extra_morph_targets or ())
    n_nodes, n_v = sk.n_nodes, mesh.n_vertices
    if len(np.unique(mesh.bone_node)) != mesh.n_bones:
        raise ValueError(
            "write_glb: two bones share one joint node with different inverse bind matrices; "
            "one glTF skin cannot hold them (split the mesh per skin first)"
        )
    b = _Builder()
    gl = b.gltf
    # nodes: the skeleton, then the mesh node
    children: list[list[int]] = [[] for _ in range(n_nodes)]
    for i, p in enumerate(sk.parents):
        if p >= 0:
            children[int(p)].append(i)
    for i in range(n_nodes):  # a loop over nodes, not vertices
        gl.nodes.append(
            g.Node(
                name=sk.names[i],
                translation=[float(x) for x in sk.rest_translation[i]],
                rotation=[float(x) for x in sk.rest_rotation[i] / np.linalg.norm(sk.rest_rotation[i])],
                scale=[float(x) for x in sk.rest_scale[i]],
                children=children[i] or None,
            )
        )
    mesh_node = n_nodes
    gl.nodes.append(g.Node(name=f"{character.name}_mesh", mesh=0, skin=0))
    roots = [int(i) for i in np.flatnonzero(sk.parents < 0)]
    gl.scenes.append(g.Scene(name=character.name, nodes=roots + [mesh_node]))
    gl.scene = 0
    # mesh
    attrs = g.Attributes()
    attrs.POSITION = b.accessor(mesh.positions.astype(np.float32), target=_ARRAY_BUFFER, minmax=True)
    if mesh.normals is not None:
        n = mesh.normals / np.maximum(np.linalg.norm(mesh.normals, axis=1, keepdims=True), 1e-12)
        attrs.NORMAL = b.accessor(n.astype(np.float32), target=_ARRAY_BUFFER)
    if mesh.uv is not None:
        attrs.TEXCOORD_0 = b.accessor(mesh.uv.astype(np.float32), target=_ARRAY_BUFFER)
    rgb_linear = srgb_to_linear(np.clip(mesh.colors[:, :3], 0, 1))  # COLOR_0 is linear light
    color = np.concatenate([rgb_linear, np.clip(mesh.colors[:, 3:4], 0, 1)], axis=1)
    attrs.COLOR_0 = b.accessor(color.astype(np.float32), target=_ARRAY_BUFFER)
    idx, w = _packed_skin(mesh.bone_index, mesh.bone_weight)
    for k in range(idx.shape[1] // 4):  # JOINTS_0/WEIGHTS_0 (and _1 ... for more than 4 influences)
        setattr(attrs, f"JOINTS_{k}", b.accessor(idx[:, 4 * k : 4 * k + 4].copy(), target=_ARRAY_BUFFER))
        setattr(attrs, f"WEIGHTS_{k}", b.accessor(w[:, 4 * k : 4 * k + 4].copy(), target=_ARRAY_BUFFER))
    index_dtype = np.uint16 if n_v <= 65535 else np.uint32
    indices = b.accessor(mesh.faces.astype(index_dtype).reshape(-1), target=_ELEMENT_ARRAY_BUFFER, minmax=False)
    targets, names, defaults = [], list(mesh.morph_names), list(mesh.morph_default)
    for m in range(mesh.n_morph):  # a loop over morph targets
        targets.append(
            g.Attributes(
                POSITION=b.accessor(mesh.morph_positions[m].astype(np.float32), target=_ARRAY_BUFFER, minmax=True)
            )
        )
    for name, delta in extra:
        d = np.asarray(delta, dtype=np.float64)
        if d.shape != (n_v, 3):
            raise ValueError(f"write_glb: morph target {name!r} must have shape ({n_v}, 3), got {d.shape}")
        targets.append(g.Attributes(POSITION=b.delta_accessor(d)))
        names.append(name)
        defaults.append(0.0)
    prim = g.Primitive(attributes=attrs, indices=indices, material=0, mode=g.TRIANGLES, targets=targets or None)
    gl.meshes.append(
        g.Mesh(
            name=character.name,
            primitives=[prim],
            weights=[float(x) for x in defaults] or None,
            extras={"targetNames": names} if names else {},
        )
    )
    gl.materials.append(
        g.Material(
            name=mesh.parts[0].material if mesh.parts else "body",
            pbrMetallicRoughness=g.PbrMetallicRoughness(
                baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0, roughnessFactor=1.0
            ),
        )
    )
    # skin: column-major inverse bind matrices
    ibm = np.ascontiguousarray(np.swapaxes(mesh.inverse_bind, 1, 2)).astype(np.float32).reshape(-1, 16)
    gl.skins.append(
        g.Skin(
            name=f"{character.name}_skin", joints=[int(j) for j in mesh.bone_node], inverseBindMatrices=b.accessor(ibm)
        )
    )
    n_morph = len(names)
    for anim in anims:
        _add_animation(b, anim, mesh_node, n_morph, np.asarray(defaults, dtype=np.float64))
    blob = b.blob()
    gl.buffers.append(g.Buffer(byteLength=len(blob)))
    gl.set_binary_blob(blob)
    return b"".join(gl.save_to_bytes())


def write_glb(
    character: Character,
    path: str | os.PathLike,
    *,
    animations: Sequence[Animation] | None = None,
    extra_morph_targets: Sequence[tuple[str, np.ndarray]] | None = None,
) -> None:
    """Write ``character`` as a glTF 2.0 binary, atomically.

    Parameters
    ----------
    character : Character
        Skeleton (one glTF node per node), skinned mesh, existing morph targets.
    path : str or path-like
        Output ``.glb``; written to a temporary file beside it, then renamed over it.
    animations : sequence of Animation, optional
        Keyframed clips to store; default the character's own. Channel ``node`` indices are skeleton
        node indices (= glTF node indices); ``weights`` channels drive the mesh node.
    extra_morph_targets : sequence of (name, (V, 3) float), optional
        Extra morph targets (bind-space position deltas, metres) appended after the existing ones
        with default weight 0; animations address them by global target index. One whose deltas are
        mostly zero is stored sparse.
    """
    data = glb_bytes(character, animations=animations, extra_morph_targets=extra_morph_targets)
    with atomic_path(Path(path)) as tmp:
        with open(tmp, "wb") as f:
            _write_chunks(f, data)
            f.flush()
            os.fsync(f.fileno())
