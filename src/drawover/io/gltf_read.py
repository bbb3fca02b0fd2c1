"""glTF 2.0 reader for skinned, animated characters (.glb, .gltf + .bin, embedded data URIs).

The document model comes from pygltflib; buffers, accessors and the GLB container are read and
checked here so that every problem is reported as a :class:`~drawover.errors.BadFileError` naming the
file and the offending field.

What becomes of the file (see docs/conventions.md):

- The :class:`~drawover.rig.skeleton.Skeleton` holds every node of the scene that matters for
  posing: all skin joints, every node that holds a mesh or a camera, and all their ancestors (a
  ``Z_UP`` root with a ``matrix``, an ``Armature`` node ...). Forward kinematics of that tree gives
  every world transform, so nodes defined by ``matrix`` and animated ancestors just work.
- Every mesh instance of the scene becomes parts of one :class:`~drawover.rig.character.SkinnedMesh`,
  ordered by mesh index, then instancing node index, then primitive index. A skinned mesh node's own
  transform is ignored (glTF spec: only the joints place a skinned mesh). A rigid mesh becomes a
  part weighted 1 on its own node with an identity inverse bind matrix, so it follows that node.
- Weights are dequantised (normalised integer types) and renormalised to sum to one.
- Colours: ``baseColorFactor`` x base-colour texture (bilinear sample at each vertex's UV) x
  ``COLOR_0``, multiplied in linear light and stored sRGB-encoded.
"""

from __future__ import annotations

import base64
import io
import json
import struct
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pygltflib

from drawover.errors import BadFileError, file_error
from drawover.geometry.transforms import matrix_to_trs, quat_normalize, trs_residual
from drawover.rig.animation import INTERPOLATIONS, Animation, Channel
from drawover.rig.character import Character, GltfCamera, Part, SkinnedMesh
from drawover.rig.skeleton import Skeleton

_COMPONENT = {
    5120: (np.int8, 127.0),
    5121: (np.uint8, 255.0),
    5122: (np.int16, 32767.0),
    5123: (np.uint16, 65535.0),
    5125: (np.uint32, None),
    5126: (np.float32, None),
}
_N_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942


def load_gltf(path: str | Path) -> Character:
    """Read a skinned glTF 2.0 character.

    Parameters
    ----------
    path : str or Path
        A ``.glb`` or ``.gltf`` file; external buffers and images are resolved relative to it.

    Returns
    -------
    Character
        Skeleton, concatenated mesh, keyframed animations and cameras.

    Raises
    ------
    BadFileError
        When the file is missing, truncated, not glTF 2.0, refers to missing or too-short buffers,
        has accessors out of bounds, non-finite positions, or no mesh.
    """
    path = Path(path)
    doc, raw, blob = _read_document(path)
    return _Reader(path, doc, raw, blob).character()


# ----------------------------------------------------------------------------- container


def _read_document(path: Path) -> tuple[pygltflib.GLTF2, dict, bytes | None]:
    if not path.is_file():
        raise file_error(path, "file not found", "check the path")
    data = path.read_bytes()
    if len(data) == 0:
        raise file_error(path, "the file is empty", "export the character again")
    blob: bytes | None = None
    if data[:4] == _GLB_MAGIC:
        json_bytes, blob = _split_glb(path, data)
    elif path.suffix.lower() == ".glb":
        raise file_error(
            path, f"not a binary glTF: the file starts with {data[:4]!r}, not b'glTF'", "export it as glTF 2.0 (.glb)"
        )
    else:
        json_bytes = data
    try:
        text = json_bytes.decode("utf-8-sig")
        raw = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise file_error(path, f"the glTF JSON cannot be parsed ({e})", "export the file again") from None
    if not isinstance(raw, dict) or "asset" not in raw:
        raise file_error(path, "this JSON is not a glTF document (no 'asset' field)", "give a glTF 2.0 file")
    version = str(raw.get("asset", {}).get("version", ""))
    if not version.startswith("2"):
        raise file_error(path, f"asset.version is {version!r}, only glTF 2.0 is supported", "re-export as glTF 2.0")
    try:
        doc = pygltflib.GLTF2.from_json(text)
    except Exception as e:  # pygltflib raises assorted errors on malformed documents
        raise file_error(path, f"the glTF document is malformed ({type(e).__name__}: {e})", "re-export it") from None
    return doc, raw, blob


def _split_glb(path: Path, data: bytes) -> tuple[bytes, bytes | None]:
    if len(data) < 20:
        raise file_error(path, f"truncated GLB: {len(data)} bytes is shorter than the 20-byte header", "re-export it")
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise file_error(path, f"GLB container version {version}, only 2 is supported", "re-export as glTF 2.0")
    if length > len(data):
        raise file_error(
            path, f"truncated GLB: the header says {length} bytes but the file has {len(data)}", "download it again"
        )
    offset, json_bytes, blob = 12, None, None
    while offset + 8 <= length:
        chunk_len, chunk_type = struct.unpack_from("<II", data, offset)
        start, stop = offset + 8, offset + 8 + chunk_len
        if stop > length:
            raise file_error(path, f"truncated GLB: a chunk at byte {offset} runs past the end", "download it again")
        if chunk_type == _CHUNK_JSON and json_bytes is None:
            json_bytes = data[start:stop]
        elif chunk_type == _CHUNK_BIN and blob is None:
            blob = data[start:stop]
        offset = stop + (-chunk_len % 4)
    if json_bytes is None:
        raise file_error(path, "GLB has no JSON chunk", "re-export it")
    return json_bytes, blob


# ----------------------------------------------------------------------------- reader


class _Reader:
    """One pass over a glTF document; private, use :func:`load_gltf`."""

    def __init__(self, path: Path, doc: pygltflib.GLTF2, raw: dict, blob: bytes | None) -> None:
        self.path, self.doc, self.raw, self.blob = path, doc, raw, blob
        self._buffers: dict[int, bytes] = {}
        self._images: dict[int, np.ndarray] = {}

    # -- raw data

    def fail(self, problem: str, fix: str = "re-export the file from your DCC tool") -> BadFileError:
        return file_error(self.path, problem, fix)

    def buffer(self, index: int) -> bytes:
        if index in self._buffers:
            return self._buffers[index]
        if not (0 <= index < len(self.doc.buffers)):
            raise self.fail(f"buffers[{index}] does not exist")
        buf = self.doc.buffers[index]
        uri = buf.uri
        if uri is None:
            if self.blob is None or index != 0:
                raise self.fail(f"buffers[{index}] has no uri and there is no GLB binary chunk")
            data = self.blob
        elif uri.startswith("data:"):
            try:
                data = base64.b64decode(uri.split(",", 1)[1])
            except (IndexError, ValueError):
                raise self.fail(f"buffers[{index}] has a malformed data URI") from None
        else:
            file = self.path.parent / unquote(uri)
            if not file.is_file():
                raise self.fail(f"buffers[{index}] refers to {uri!r}, which is missing next to the file",
                                f"put {file.name} beside {self.path.name}")  # fmt: skip
            data = file.read_bytes()
        if buf.byteLength is not None and len(data) < buf.byteLength:
            raise self.fail(f"buffers[{index}] is {len(data)} bytes but byteLength says {buf.byteLength} (truncated?)")
        self._buffers[index] = data
        return data

    def buffer_view(self, index: int) -> tuple[bytes, int, int, int | None]:
        if index is None or not (0 <= index < len(self.doc.bufferViews)):
            raise self.fail(f"bufferViews[{index}] does not exist")
        bv = self.doc.bufferViews[index]
        data = self.buffer(bv.buffer)
        start = bv.byteOffset or 0
        if start + bv.byteLength > len(data):
            raise self.fail(
                f"bufferViews[{index}] spans bytes {start}..{start + bv.byteLength} "
                f"but buffers[{bv.buffer}] has only {len(data)}"
            )
        return data, start, bv.byteLength, bv.byteStride

    def accessor(self, index: int | None, what: str) -> np.ndarray:
        """Accessor data as ``(count, n_components)`` (float64 if normalised or float)."""
        if index is None or not (0 <= index < len(self.doc.accessors)):
            raise self.fail(f"accessors[{index}] ({what}) does not exist")
        acc = self.doc.accessors[index]
        if acc.componentType not in _COMPONENT or acc.type not in _N_COMPONENTS:
            raise self.fail(f"accessors[{index}] ({what}) has componentType {acc.componentType} / type {acc.type!r}")
        dtype, norm = _COMPONENT[acc.componentType]
        n_comp = _N_COMPONENTS[acc.type]
        count = acc.count
        item = np.dtype(dtype).itemsize * n_comp
        if acc.bufferView is None:
            out = np.zeros((count, n_comp), dtype=dtype)
        else:
            data, start, length, stride = self.buffer_view(acc.bufferView)
            stride = stride or item
            offset = acc.byteOffset or 0
            nbytes = (count - 1) * stride + item if count else 0
            need = offset + nbytes
            if need > length:
                raise self.fail(
                    f"accessors[{index}] ({what}) is out of bounds: it needs {need} bytes of "
                    f"bufferViews[{acc.bufferView}], which has {length}"
                )
            raw = np.frombuffer(data, dtype=np.uint8, count=nbytes, offset=start + offset) if count else np.zeros(0)
            if stride == item:
                out = raw.view(dtype).reshape(count, n_comp).copy() if count else np.zeros((0, n_comp), dtype)
            else:
                rows = np.lib.stride_tricks.as_strided(raw, shape=(count, item), strides=(stride, 1))
                out = np.ascontiguousarray(rows).view(dtype).reshape(count, n_comp)
        if acc.sparse is not None and acc.sparse.count:
            out = out.copy()
            sp = acc.sparse
            idx = self._sparse_part(sp.indices, sp.count, 1, what).ravel().astype(np.int64)
            vals = self._sparse_part(sp.values, sp.count, n_comp, what, dtype)
            if idx.size and (idx.min() < 0 or idx.max() >= count):
                raise self.fail(f"accessors[{index}] ({what}) has sparse indices out of range")
            out[idx] = vals
        if norm is not None and acc.normalized:
            return np.maximum(out.astype(np.float64) / norm, -1.0)
        return out.astype(np.float64) if dtype == np.float32 else out

    def _sparse_part(self, part, count: int, n_comp: int, what: str, dtype=None) -> np.ndarray:
        data, start, length, _ = self.buffer_view(part.bufferView)
        dt = np.dtype(dtype if dtype is not None else _COMPONENT[part.componentType][0])
        offset = part.byteOffset or 0
        need = offset + count * n_comp * dt.itemsize
        if need > length:
            raise self.fail(f"sparse accessor data for {what} is out of bounds")
        return np.frombuffer(data, dtype=dt, count=count * n_comp, offset=start + offset).reshape(count, n_comp)

    def image(self, index: int) -> np.ndarray | None:
        """Decoded image ``(H, W, 4)`` float64 in [0, 1] (sRGB-encoded), or None if unreadable."""
        if index in self._images:
            return self._images[index]
        from PIL import Image

        img = self.doc.images[index]
        try:
            if img.bufferView is not None:
                data, start, length, _ = self.buffer_view(img.bufferView)
                raw = data[start : start + length]
            elif img.uri and img.uri.startswith("data:"):
                raw = base64.b64decode(img.uri.split(",", 1)[1])
            elif img.uri:
                file = self.path.parent / unquote(img.uri)
                if not file.is_file():
                    raise self.fail(f"images[{index}] refers to {img.uri!r}, which is missing",
                                    f"put {file.name} beside {self.path.name}")  # fmt: skip
                raw = file.read_bytes()
            else:
                return None
            pixels = np.asarray(Image.open(io.BytesIO(raw)).convert("RGBA"), dtype=np.float64) / 255.0
        except BadFileError:
            raise
        except Exception as e:  # a broken texture should not stop the character loading
            raise self.fail(f"images[{index}] cannot be decoded ({e})") from None
        self._images[index] = pixels
        return pixels

    # -- structure

    def character(self) -> Character:
        doc = self.doc
        n_nodes = len(doc.nodes)
        scene_index = doc.scene if doc.scene is not None else 0
        if doc.scenes and 0 <= scene_index < len(doc.scenes):
            roots = list(doc.scenes[scene_index].nodes or [])
        else:
            children = {c for n in doc.nodes for c in (n.children or [])}
            roots = [i for i in range(n_nodes) if i not in children]
        parent = np.full(n_nodes, -1, dtype=np.int64)
        order: list[int] = []
        seen = np.zeros(n_nodes, dtype=bool)
        stack = list(reversed(roots))
        while stack:  # depth-first pre-order: parents come before children
            i = stack.pop()
            if not (0 <= i < n_nodes):
                raise self.fail(f"a scene or node refers to nodes[{i}], which does not exist")
            if seen[i]:
                raise self.fail(f"nodes[{i}] appears twice in the scene graph (a node may have one parent)")
            seen[i] = True
            order.append(i)
            for c in reversed(doc.nodes[i].children or []):
                if 0 <= c < n_nodes:
                    parent[c] = i
                stack.append(c)
        in_scene = seen
        # nodes that matter: joints, mesh/camera holders, and their ancestors
        wanted = np.zeros(n_nodes, dtype=bool)
        joint_nodes: set[int] = set()
        for skin in doc.skins:
            joint_nodes.update(skin.joints or [])
        for i in order:
            n = doc.nodes[i]
            if n.mesh is not None or n.camera is not None or i in joint_nodes:
                wanted[i] = True
        for j in joint_nodes:
            if not (0 <= j < n_nodes):
                raise self.fail(f"a skin lists joint nodes[{j}], which does not exist")
            if not in_scene[j]:
                wanted[j] = False
        for i in reversed(order):
            if wanted[i] and parent[i] >= 0:
                wanted[parent[i]] = True
        kept = [i for i in order if wanted[i]]
        if not any(doc.nodes[i].mesh is not None for i in kept):
            raise self.fail("the scene has no mesh", "export the character with its mesh")
        skel_of = {g: k for k, g in enumerate(kept)}
        skeleton = self._skeleton(kept, parent, skel_of, joint_nodes)
        mesh = self._mesh(kept, skel_of, skeleton)
        animations = self._animations(skel_of, mesh)
        cameras = self._cameras(kept, skel_of)
        return Character(
            name=self.path.stem,
            source=self.path,
            skeleton=skeleton,
            mesh=mesh,
            animations=animations,
            cameras=cameras,
        )

    def _skeleton(self, kept: list[int], parent: np.ndarray, skel_of: dict[int, int], joints: set[int]) -> Skeleton:
        J = len(kept)
        t = np.zeros((J, 3))
        r = np.tile([0.0, 0.0, 0.0, 1.0], (J, 1))
        s = np.ones((J, 3))
        names = []
        for k, g in enumerate(kept):
            n = self.doc.nodes[g]
            names.append(n.name if n.name else f"node{g}")
            if n.matrix is not None and len(n.matrix) == 16:
                M = np.asarray(n.matrix, dtype=np.float64).reshape(4, 4).T  # column-major in the file
                if not np.all(np.isfinite(M)):
                    raise self.fail(f"nodes[{g}].matrix has non-finite values")
                if trs_residual(M) > 1e-4 * max(1.0, np.abs(M).max()):
                    raise self.fail(f"nodes[{g}].matrix is sheared and cannot be split into translation/rotation/scale")
                t[k], r[k], s[k] = matrix_to_trs(M)
            else:
                if n.translation is not None:
                    t[k] = n.translation
                if n.rotation is not None:
                    r[k] = quat_normalize(np.asarray(n.rotation, dtype=np.float64))
                if n.scale is not None:
                    s[k] = n.scale
        parents = np.array([skel_of.get(int(parent[g]), -1) for g in kept], dtype=np.int64)
        return Skeleton(
            names=tuple(names),
            parents=parents,
            rest_translation=t,
            rest_rotation=r,
            rest_scale=s,
            is_joint=np.array([g in joints for g in kept], dtype=bool),
            source_index=np.asarray(kept, dtype=np.int64),
        )

    def _mesh(self, kept: list[int], skel_of: dict[int, int], skeleton: Skeleton) -> SkinnedMesh:
        doc = self.doc
        instances = sorted((doc.nodes[g].mesh, g) for g in kept if doc.nodes[g].mesh is not None)
        bones: dict[tuple[int, bytes], int] = {}
        bone_node: list[int] = []
        bone_ibm: list[np.ndarray] = []

        def bone_id(node: int, ibm: np.ndarray) -> int:
            key = (node, np.round(ibm, 6).tobytes())
            if key not in bones:
                bones[key] = len(bone_node)
                bone_node.append(node)
                bone_ibm.append(ibm)
            return bones[key]

        pos, nrm, uv, col, fac, bidx, bw = [], [], [], [], [], [], []
        has_normals, has_uv = True, True
        parts: list[Part] = []
        morph_blocks: list[tuple[int, int, int, list[np.ndarray]]] = []  # (node, start, n_targets, deltas)
        morph_meta: list[tuple[int, int, list[str], np.ndarray]] = []  # (skel node, n_targets, names, default)
        v_count = f_count = 0
        for mesh_index, g in instances:
            if not (0 <= mesh_index < len(doc.meshes)):
                raise self.fail(f"nodes[{g}].mesh = {mesh_index} does not exist")
            gm = doc.meshes[mesh_index]
            node = doc.nodes[g]
            sk = skel_of[g]
            skin_bones = None
            if node.skin is not None:
                if not (0 <= node.skin < len(doc.skins)):
                    raise self.fail(f"nodes[{g}].skin = {node.skin} does not exist")
                skin = doc.skins[node.skin]
                jl = list(skin.joints or [])
                if skin.inverseBindMatrices is not None:
                    ibm = self.accessor(skin.inverseBindMatrices, f"skins[{node.skin}].inverseBindMatrices")
                    if ibm.shape != (len(jl), 16):
                        raise self.fail(f"skins[{node.skin}].inverseBindMatrices has {ibm.shape[0]} matrices "
                                        f"for {len(jl)} joints")  # fmt: skip
                    ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)
                else:
                    ibm = np.tile(np.eye(4), (len(jl), 1, 1))
                skin_bones = np.array([bone_id(skel_of[j], ibm[k]) for k, j in enumerate(jl)], dtype=np.int64)
            n_targets = 0
            mesh_deltas: list[np.ndarray] = []
            mesh_start = v_count
            for p_index, prim in enumerate(gm.primitives):
                where = f"meshes[{mesh_index}].primitives[{p_index}]"
                attrs = {k: v for k, v in vars(prim.attributes).items() if v is not None}
                if "POSITION" not in attrs:
                    raise self.fail(f"{where} has no POSITION attribute")
                P = self.accessor(attrs["POSITION"], f"{where}.POSITION").astype(np.float64)
                if not np.all(np.isfinite(P)):
                    bad = int(np.flatnonzero(~np.all(np.isfinite(P), axis=1))[0])
                    raise self.fail(
                        f"{where}.POSITION has NaN/inf values (vertex {bad})", "fix the mesh and export again"
                    )
                n = len(P)
                F = self._faces(prim, n, where)
                if F is None:
                    continue  # points or lines: nothing to render
                if "NORMAL" in attrs:
                    nrm.append(self.accessor(attrs["NORMAL"], f"{where}.NORMAL"))
                else:
                    has_normals = False
                    nrm.append(np.zeros((n, 3)))
                tex = self._uv(prim, attrs, where)
                if "TEXCOORD_0" in attrs:
                    uv.append(self.accessor(attrs["TEXCOORD_0"], f"{where}.TEXCOORD_0"))
                else:
                    has_uv = False
                    uv.append(np.zeros((n, 2)))
                col.append(self._colors(prim, attrs, tex, n, where))
                if skin_bones is not None and "JOINTS_0" in attrs and "WEIGHTS_0" in attrs:
                    bi, bwt = self._weights(attrs, skin_bones, n, where)
                else:
                    if skin_bones is not None:
                        raise self.fail(f"{where} is skinned (nodes[{g}].skin) but has no JOINTS_0/WEIGHTS_0")
                    bi = np.full((n, 1), bone_id(sk, np.eye(4)), dtype=np.int64)
                    bwt = np.ones((n, 1))
                bidx.append(bi)
                bw.append(bwt)
                targets = prim.targets or []
                if p_index == 0:
                    n_targets = len(targets)
                    mesh_deltas = [[] for _ in range(n_targets)]
                for ti in range(n_targets):
                    tgt = targets[ti] if ti < len(targets) else {}
                    acc_i = tgt.get("POSITION") if isinstance(tgt, dict) else getattr(tgt, "POSITION", None)
                    d = (
                        self.accessor(acc_i, f"{where}.targets[{ti}].POSITION")
                        if acc_i is not None
                        else np.zeros((n, 3))
                    )
                    mesh_deltas[ti].append(d.astype(np.float64))
                pos.append(P)
                fac.append(F + v_count)
                parts.append(
                    Part(
                        name=gm.name or f"mesh{mesh_index}",
                        mesh_index=mesh_index,
                        primitive_index=p_index,
                        node=sk,
                        vertex_start=v_count,
                        vertex_stop=v_count + n,
                        face_start=f_count,
                        face_stop=f_count + len(F),
                        material=self._material_name(prim.material),
                        skinned=skin_bones is not None,
                    )
                )
                v_count += n
                f_count += len(F)
            if n_targets:
                names = list((gm.extras or {}).get("targetNames", [])) if isinstance(gm.extras, dict) else []
                names = [str(x) for x in names[:n_targets]]
                names += [f"{gm.name or 'mesh' + str(mesh_index)}_{i}" for i in range(len(names), n_targets)]
                default = np.zeros(n_targets)
                w = self.raw["nodes"][g].get("weights")  # pygltflib's Node has no 'weights' field
                if w is None:
                    w = gm.weights
                if w is not None:
                    default[: min(len(w), n_targets)] = w[:n_targets]
                morph_blocks.append((sk, mesh_start, n_targets, [np.concatenate(d) for d in mesh_deltas]))
                morph_meta.append((sk, n_targets, names, default))
        if v_count == 0:
            raise self.fail("the scene's meshes have no triangles", "export the character with its triangles")
        K = max(b.shape[1] for b in bidx)
        bidx = [np.pad(b, ((0, 0), (0, K - b.shape[1]))) for b in bidx]
        bw = [np.pad(b, ((0, 0), (0, K - b.shape[1]))) for b in bw]
        M = sum(m[2] for m in morph_blocks)
        morph = np.zeros((M, v_count, 3))
        mnames: list[str] = []
        mdefault, mnode = [], []
        m = 0
        for (sk, start, nt, deltas), (_, _, names, default) in zip(morph_blocks, morph_meta, strict=True):
            for ti in range(nt):
                morph[m, start : start + len(deltas[ti])] = deltas[ti]
                m += 1
            mnames += names
            mdefault.append(default)
            mnode += [sk] * nt
        normals = np.concatenate(nrm) if has_normals else None
        if normals is not None:
            normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
        return SkinnedMesh(
            positions=np.concatenate(pos),
            normals=normals,
            faces=np.concatenate(fac).astype(np.int64),
            uv=np.concatenate(uv) if has_uv else None,
            colors=np.concatenate(col),
            bone_index=np.concatenate(bidx).astype(np.int64),
            bone_weight=np.concatenate(bw),
            bone_node=np.asarray(bone_node, dtype=np.int64),
            inverse_bind=np.asarray(bone_ibm, dtype=np.float64).reshape(-1, 4, 4),
            morph_positions=morph,
            morph_names=tuple(mnames),
            morph_default=np.concatenate(mdefault) if mdefault else np.zeros(0),
            morph_node=np.asarray(mnode, dtype=np.int64),
            parts=tuple(parts),
        )

    def _faces(self, prim, n: int, where: str) -> np.ndarray | None:
        mode = 4 if prim.mode is None else prim.mode
        if prim.indices is not None:
            idx = self.accessor(prim.indices, f"{where}.indices").ravel().astype(np.int64)
        else:
            idx = np.arange(n, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise self.fail(f"{where}.indices refer to vertex {int(idx.max())} but there are only {n} vertices")
        if mode == 4:
            if len(idx) % 3:
                raise self.fail(f"{where} has {len(idx)} indices, not a multiple of 3")
            F = idx.reshape(-1, 3)
        elif mode == 5:  # strip: flip every other triangle to keep the winding
            k = np.arange(len(idx) - 2)
            F = np.stack([idx[k], idx[k + 1 + (k % 2)], idx[k + 2 - (k % 2)]], axis=1)
        elif mode == 6:  # fan
            k = np.arange(1, len(idx) - 1)
            F = np.stack([np.full_like(k, idx[0]), idx[k], idx[k + 1]], axis=1)
        else:
            return None
        return F  # degenerate triangles are kept so face ids match the file; they cover no pixel

    def _weights(self, attrs: dict, skin_bones: np.ndarray, n: int, where: str) -> tuple[np.ndarray, np.ndarray]:
        sets = sorted(int(k.split("_")[1]) for k in attrs if k.startswith("JOINTS_"))
        js, ws = [], []
        for s in sets:
            if f"WEIGHTS_{s}" not in attrs:
                continue
            js.append(self.accessor(attrs[f"JOINTS_{s}"], f"{where}.JOINTS_{s}").astype(np.int64))
            w = self.accessor(attrs[f"WEIGHTS_{s}"], f"{where}.WEIGHTS_{s}")
            ws.append(np.asarray(w, dtype=np.float64))
        J = np.concatenate(js, axis=1)
        W = np.concatenate(ws, axis=1)
        if J.shape[0] != n or W.shape != J.shape:
            raise self.fail(f"{where}: JOINTS/WEIGHTS have {J.shape[0]} entries for {n} vertices")
        if not np.all(np.isfinite(W)):
            raise self.fail(f"{where}.WEIGHTS has NaN/inf values")
        W = np.where(W > 0, W, 0.0)
        used = W > 0
        if np.any(J[used] >= len(skin_bones)) or np.any(J < 0):
            raise self.fail(f"{where}.JOINTS refers to joint {int(J[used].max())} but the skin has {len(skin_bones)}")
        J = np.where(used, J, 0)
        total = W.sum(axis=1, keepdims=True)
        empty = total[:, 0] <= 0
        # a vertex with no weight at all follows the skin's first listed joint rather than vanishing
        W[empty, 0] = 1.0
        total[empty] = 1.0
        return skin_bones[J], W / total

    def _material_name(self, index: int | None) -> str:
        if index is None or not (0 <= index < len(self.doc.materials)):
            return ""
        return self.doc.materials[index].name or f"material{index}"

    def _uv(self, prim, attrs: dict, where: str):
        """(image, uv (n, 2), wrap modes) of the primitive's base-colour texture, or None."""
        if prim.material is None or not (0 <= prim.material < len(self.doc.materials)):
            return None
        pbr = self.doc.materials[prim.material].pbrMetallicRoughness
        info = pbr.baseColorTexture if pbr is not None else None
        if info is None or info.index is None or not (0 <= info.index < len(self.doc.textures)):
            return None
        tex = self.doc.textures[info.index]
        source = tex.source
        if source is None or not (0 <= source < len(self.doc.images)):
            return None
        key = f"TEXCOORD_{info.texCoord or 0}"
        if key not in attrs:
            return None
        img = self.image(source)
        if img is None:
            return None
        wrap = (10497, 10497)
        if tex.sampler is not None and 0 <= tex.sampler < len(self.doc.samplers):
            smp = self.doc.samplers[tex.sampler]
            wrap = (smp.wrapS or 10497, smp.wrapT or 10497)
        return img, self.accessor(attrs[key], f"{where}.{key}"), wrap

    def _colors(self, prim, attrs: dict, tex, n: int, where: str) -> np.ndarray:
        lin = np.ones((n, 4))
        if prim.material is not None and 0 <= prim.material < len(self.doc.materials):
            pbr = self.doc.materials[prim.material].pbrMetallicRoughness
            if pbr is not None and pbr.baseColorFactor is not None:
                lin *= np.asarray(pbr.baseColorFactor, dtype=np.float64)[None]
        if tex is not None:
            img, uvs, wrap = tex
            s = _sample_bilinear(img, uvs, wrap)
            lin[:, :3] *= srgb_to_linear(s[:, :3])
            lin[:, 3] *= s[:, 3]
        if "COLOR_0" in attrs:
            c = self.accessor(attrs["COLOR_0"], f"{where}.COLOR_0")
            lin[:, : c.shape[1]] *= c
        out = lin.copy()
        out[:, :3] = linear_to_srgb(np.clip(lin[:, :3], 0.0, 1.0))
        return np.clip(out, 0.0, 1.0)

    def _animations(self, skel_of: dict[int, int], mesh: SkinnedMesh) -> tuple[Animation, ...]:
        morph_of_node: dict[int, np.ndarray] = {}
        for node in np.unique(mesh.morph_node):
            morph_of_node[int(node)] = np.flatnonzero(mesh.morph_node == node)
        out = []
        for a_index, anim in enumerate(self.doc.animations):
            where = f"animations[{a_index}]"
            channels = []
            for c_index, ch in enumerate(anim.channels):
                tgt = ch.target
                if tgt is None or tgt.node is None or tgt.node not in skel_of:
                    continue  # drives a node that does not affect the character
                if not (0 <= ch.sampler < len(anim.samplers)):
                    raise self.fail(f"{where}.channels[{c_index}].sampler = {ch.sampler} does not exist")
                smp = anim.samplers[ch.sampler]
                interp = (smp.interpolation or "LINEAR").upper()
                if interp not in INTERPOLATIONS:
                    raise self.fail(f"{where}.samplers[{ch.sampler}].interpolation {interp!r} is unknown")
                times = self.accessor(smp.input, f"{where}.samplers[{ch.sampler}].input").ravel().astype(np.float64)
                vals = self.accessor(smp.output, f"{where}.samplers[{ch.sampler}].output").astype(np.float64)
                if len(times) == 0:
                    continue
                if not np.all(np.isfinite(times)) or np.any(np.diff(times) < 0):
                    raise self.fail(f"{where}.samplers[{ch.sampler}].input times are not increasing")
                node = skel_of[tgt.node]
                targets = None
                per_key = 3 if interp == "CUBICSPLINE" else 1
                if tgt.path == "weights":
                    targets = morph_of_node.get(node)
                    if targets is None:
                        continue
                    vals = vals.reshape(len(times) * per_key, -1)
                    width = vals.size // (len(times) * per_key)
                    vals = vals.reshape(len(times), per_key, width) if per_key == 3 else vals.reshape(len(times), width)
                elif tgt.path in ("translation", "rotation", "scale"):
                    width = 4 if tgt.path == "rotation" else 3
                    if vals.size != len(times) * per_key * width:
                        raise self.fail(
                            f"{where}.samplers[{ch.sampler}].output has {vals.size} values for "
                            f"{len(times)} keys of {tgt.path}"
                        )
                    vals = vals.reshape((len(times), 3, width) if per_key == 3 else (len(times), width))
                else:
                    continue
                if not np.all(np.isfinite(vals)):
                    raise self.fail(f"{where}.samplers[{ch.sampler}].output has NaN/inf values")
                channels.append(Channel(node, tgt.path, interp, times, vals, targets))
            out.append(Animation(name=anim.name or f"animation{a_index}", channels=tuple(channels)))
        return tuple(out)

    def _cameras(self, kept: list[int], skel_of: dict[int, int]) -> tuple[GltfCamera, ...]:
        out = []
        for g in kept:
            ci = self.doc.nodes[g].camera
            if ci is None or not (0 <= ci < len(self.doc.cameras)):
                continue
            cam = self.doc.cameras[ci]
            name = cam.name or f"camera{ci}"
            if cam.type == "orthographic" and cam.orthographic is not None:
                o = cam.orthographic
                out.append(GltfCamera(name, skel_of[g], True, 0.0, None, o.xmag, o.ymag, o.znear, o.zfar))
            elif cam.perspective is not None:
                p = cam.perspective
                out.append(GltfCamera(name, skel_of[g], False, p.yfov, p.aspectRatio, 0.0, 0.0, p.znear, p.zfar))
        return tuple(out)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] to linear light. Any shape."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear light in [0, 1] to sRGB encoding. Any shape."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * np.power(np.maximum(c, 0.0), 1 / 2.4) - 0.055)


def _sample_bilinear(img: np.ndarray, uv: np.ndarray, wrap: tuple[int, int]) -> np.ndarray:
    """Bilinear texture lookup. ``img (H, W, C)``, ``uv (N, 2)`` glTF UVs -> ``(N, C)``."""
    h, w = img.shape[:2]
    x = uv[:, 0] * w - 0.5
    y = uv[:, 1] * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]

    def fix(i: np.ndarray, size: int, mode: int) -> np.ndarray:
        i = i.astype(np.int64)
        if mode == 33071:  # clamp to edge
            return np.clip(i, 0, size - 1)
        if mode == 33648:  # mirrored repeat
            period = np.mod(i, 2 * size)
            return np.where(period < size, period, 2 * size - 1 - period)
        return np.mod(i, size)

    xs = [fix(x0, w, wrap[0]), fix(x0 + 1, w, wrap[0])]
    ys = [fix(y0, h, wrap[1]), fix(y0 + 1, h, wrap[1])]
    top = img[ys[0], xs[0]] * (1 - fx) + img[ys[0], xs[1]] * fx
    bottom = img[ys[1], xs[0]] * (1 - fx) + img[ys[1], xs[1]] * fx
    return top * (1 - fy) + bottom * fy
