"""glTF 2.0 reader for skinned, animated characters (.glb, .gltf + .bin, embedded data URIs).

Every malformed file is refused with one :class:`~drawover.errors.BadFileError` line naming the file and
the offending field, and nothing is allocated from a size before it is checked:

- :mod:`drawover.io.gltf_checks` checks the JSON first (types, required fields, indices in range, finite
  and bounded numbers, buffer views inside their buffers, JSON depth);
- :mod:`drawover.io.gltf_data` reads the bytes (GLB chunks against the file size, buffers only from the
  glTF's own folder or data URIs, accessors inside their views and of the type their use needs, textures
  under a pixel limit);
- here the structure: skin joints must be in the scene and their inverse bind matrices affine and
  invertible, node matrices with scales nonzero, indices below the vertex count, animation outputs as many as their keys
  need, and the scene's total vertices, morph targets and clip length under :data:`MAX_VERTICES`,
  :data:`MAX_MORPH_VALUES`, :data:`MAX_CLIP_SECONDS` and :data:`MAX_NODE_SECONDS`.

The document model comes from pygltflib, read after those checks.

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

from pathlib import Path

import numpy as np

from drawover.geometry.transforms import matrix_to_trs, quat_normalize, trs_residual
from drawover.io.gltf_checks import MAX_ABS, MAX_SCALE, MIN_SCALE
from drawover.io.gltf_data import _GLB_MAGIC, GltfData, read_document, split_glb
from drawover.rig.animation import PATHS, Animation, Channel
from drawover.rig.character import Character, GltfCamera, Part, SkinnedMesh
from drawover.rig.skeleton import Skeleton

__all__ = ["load_gltf", "srgb_to_linear", "linear_to_srgb", "_GLB_MAGIC", "_Reader", "_split_glb"]
_split_glb = split_glb  # the exporter reads GLB containers through these names

MAX_VERTICES = 2**22  # of all mesh instances together
MAX_MORPH_VALUES = 2**24  # morph targets x vertices: the (M, V, 3) float64 deltas stay under 400 MiB
MAX_CLIP_SECONDS = 3600.0  # key times lie in [-MAX, MAX]
MAX_NODE_SECONDS = 2**18  # a clip's duration x skeleton nodes: sampled at 24 fps, 6.3M node poses (500 MiB)
_VEC3, _VEC4, _UINTS = ("VEC3",), ("VEC4",), (5121, 5123, 5125)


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
        When the file is missing, truncated, not glTF 2.0, malformed in any field, refers to missing,
        too-short or outside-the-folder buffers, has accessors out of bounds or of the wrong type,
        non-finite or out-of-range numbers, singular inverse bind matrices, sizes over the limits, or no mesh.
    """
    path = Path(path)
    doc, raw, blob = read_document(path)
    return _Reader(path, doc, raw, blob).character()


class _Reader(GltfData):
    """One pass over a glTF document; private, use :func:`load_gltf`."""

    # -- structure

    def character(self) -> Character:
        doc, raw = self.doc, self.raw
        n_nodes = len(doc.nodes)
        scene_index = raw.get("scene") or 0
        if raw["scenes"]:
            roots = list(raw["scenes"][scene_index].get("nodes") or [])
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
        for skin in raw["skins"]:
            joint_nodes.update(skin["joints"])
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
                M = np.asarray(n.matrix, dtype=np.float64).reshape(4, 4).T  # column-major, finite: check_document
                if np.abs(M[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-6:
                    raise self.fail(f"nodes[{g}].matrix is not affine (its last row is not 0 0 0 1)")
                if trs_residual(M) > 1e-4 * max(1.0, np.abs(M).max()):
                    raise self.fail(f"nodes[{g}].matrix is sheared and cannot be split into translation/rotation/scale")
                t[k], r[k], s[k] = matrix_to_trs(M)
                if not np.all(np.abs(s[k]) >= MIN_SCALE):
                    raise self.fail(f"nodes[{g}].matrix has a scale near zero, which collapses the node",
                                    f"hide a part with a scale of at least {MIN_SCALE:g}")  # fmt: skip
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
        self._check_mesh_budget([m for m, _ in instances])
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
                skin = self.raw["skins"][node.skin]
                jl = list(skin["joints"])
                for k, j in enumerate(jl):
                    if j not in skel_of:
                        raise self.fail(f"skins[{node.skin}].joints[{k}] = nodes[{j}] is not in the scene",
                                        "export the skeleton with the mesh, all joints under a scene root")  # fmt: skip
                ibm = self._inverse_binds(node.skin, skin, len(jl))
                skin_bones = np.array([bone_id(skel_of[j], ibm[k]) for k, j in enumerate(jl)], dtype=np.int64)
            n_targets = 0
            mesh_deltas: list[np.ndarray] = []
            mesh_start = v_count
            raw_prims = self.raw["meshes"][mesh_index]["primitives"]
            for p_index, prim in enumerate(gm.primitives):
                where = f"meshes[{mesh_index}].primitives[{p_index}]"
                attrs = dict(raw_prims[p_index]["attributes"])  # names and indices checked by check_document
                P = self.accessor(attrs["POSITION"], f"{where}.POSITION", _VEC3, finite=False).astype(np.float64)
                for ok, problem in (
                    (np.isfinite(P), "NaN/inf values"),
                    (np.abs(P) <= MAX_ABS, f"values beyond ±{MAX_ABS:g}"),
                ):
                    if not np.all(ok):
                        bad = int(np.flatnonzero(~np.all(ok, axis=1))[0])
                        raise self.fail(
                            f"{where}.POSITION has {problem} (vertex {bad})", "fix the mesh and export again"
                        )
                n = len(P)
                F = self._faces(prim, n, where)
                if F is None:
                    continue  # points or lines: nothing to render
                if "NORMAL" in attrs:
                    nrm.append(self.accessor(attrs["NORMAL"], f"{where}.NORMAL", _VEC3, count=n))
                else:
                    has_normals = False
                    nrm.append(np.zeros((n, 3)))
                tex = self._uv(prim, attrs, n, where)
                if "TEXCOORD_0" in attrs:
                    uv.append(self.accessor(attrs["TEXCOORD_0"], f"{where}.TEXCOORD_0", ("VEC2",), count=n))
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
                targets = raw_prims[p_index].get("targets") or []
                if p_index == 0:
                    n_targets = len(targets)
                    mesh_deltas = [[] for _ in range(n_targets)]
                for ti in range(n_targets):
                    acc_i = targets[ti].get("POSITION") if ti < len(targets) else None
                    d = (
                        self.accessor(acc_i, f"{where}.targets[{ti}].POSITION", _VEC3, count=n)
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
                names = gm.extras.get("targetNames", []) if isinstance(gm.extras, dict) else []
                names = names if isinstance(names, list) else []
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

    def _check_mesh_budget(self, instances: list[int]) -> None:
        """Refuse, before reading any vertex, a scene whose instanced meshes add up past the limits."""
        meshes, accessors = self.raw["meshes"], self.raw["accessors"]
        vertices = corners = targets = 0
        for m in instances:
            prims = meshes[m]["primitives"]
            for prim in prims:
                n = accessors[prim["attributes"]["POSITION"]]["count"]
                vertices += n
                corners += accessors[prim["indices"]]["count"] if prim.get("indices") is not None else n
            targets += len(prims[0].get("targets") or [])
        if vertices > MAX_VERTICES or corners > 3 * MAX_VERTICES:
            raise self.fail(f"the scene's mesh instances add up to {vertices} vertices and {corners} corners, over "
                            f"the limit of {MAX_VERTICES} vertices", "give a lighter character")  # fmt: skip
        if targets * vertices > MAX_MORPH_VALUES:
            raise self.fail(f"the scene has {targets} morph targets over {vertices} vertices, over the limit of "
                            f"{MAX_MORPH_VALUES} target vertices", "remove unused morph targets")  # fmt: skip

    def _inverse_binds(self, s_index: int, skin: dict, n_joints: int) -> np.ndarray:
        """``(n_joints, 4, 4)`` inverse bind matrices, refused unless finite, affine and invertible."""
        where = f"skins[{s_index}].inverseBindMatrices"
        if skin.get("inverseBindMatrices") is None:
            return np.tile(np.eye(4), (n_joints, 1, 1))
        ibm = self.accessor(skin["inverseBindMatrices"], where, ("MAT4",), (5126,), n_joints)
        ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major in the file
        affine = np.abs(ibm[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) <= 1e-6
        sv = np.linalg.svd(ibm[:, :3, :3], compute_uv=False)  # (n, 3), descending
        invertible = (sv[:, 2] > 1e-9 * sv[:, 0]) & (sv[:, 0] > 0)
        bad = np.flatnonzero(~(affine & invertible))
        if bad.size:
            k = int(bad[0])
            why = "is not affine (last row not 0 0 0 1)" if not affine[k] else "is singular (cannot be inverted)"
            raise self.fail(f"{where}: the matrix of joint {k} {why}", "re-export the skin with its bind pose")
        return ibm

    def _faces(self, prim, n: int, where: str) -> np.ndarray | None:
        mode = 4 if prim.mode is None else prim.mode
        if prim.indices is not None:
            idx = self.accessor(prim.indices, f"{where}.indices", ("SCALAR",), _UINTS).ravel().astype(np.int64)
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
            j = self.accessor(attrs[f"JOINTS_{s}"], f"{where}.JOINTS_{s}", _VEC4, (5121, 5123), n)
            js.append(j.astype(np.int64))
            w = self.accessor(attrs[f"WEIGHTS_{s}"], f"{where}.WEIGHTS_{s}", _VEC4, (5126, 5121, 5123), n)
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

    def _uv(self, prim, attrs: dict, n: int, where: str):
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
        return img, self.accessor(attrs[key], f"{where}.{key}", ("VEC2",), count=n), wrap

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
            c = self.accessor(attrs["COLOR_0"], f"{where}.COLOR_0", ("VEC3", _VEC4[0]), (5126, 5121, 5123), n)
            lin[:, : c.shape[1]] *= c
        out = lin.copy()
        out[:, :3] = linear_to_srgb(np.clip(lin[:, :3], 0.0, 1.0))
        return np.clip(out, 0.0, 1.0)

    def _animations(self, skel_of: dict[int, int], mesh: SkinnedMesh) -> tuple[Animation, ...]:
        morph_of_node: dict[int, np.ndarray] = {}
        for node in np.unique(mesh.morph_node):
            morph_of_node[int(node)] = np.flatnonzero(mesh.morph_node == node)
        out = []
        for a_index, anim in enumerate(self.raw["animations"]):
            where = f"animations[{a_index}]"
            channels = []
            for ch in anim["channels"]:  # indices checked by check_document
                tgt = ch["target"]
                node_g, path = tgt.get("node"), tgt["path"]
                if node_g is None or node_g not in skel_of or path not in PATHS:
                    continue  # drives a node that does not affect the character, or a property we do not use
                node = skel_of[node_g]
                targets = morph_of_node.get(node) if path == "weights" else None
                if path == "weights" and targets is None:
                    continue
                ch_where = f"{where}.samplers[{ch['sampler']}]"
                times, vals, interp = self._sampler(anim["samplers"][ch["sampler"]], ch_where, path,
                                                    len(targets) if targets is not None else 0)  # fmt: skip
                channels.append(Channel(node, path, interp, times, vals, targets))
            name = anim.get("name") or f"animation{a_index}"
            animation = Animation(name=name, channels=tuple(channels))
            if animation.duration * len(skel_of) > MAX_NODE_SECONDS:
                raise self.fail(f"{where} lasts {animation.duration:.6g} s over {len(skel_of)} nodes, over the limit "
                                f"of {MAX_NODE_SECONDS} node-seconds", "shorten the clip")  # fmt: skip
            out.append(animation)
        return tuple(out)

    def _sampler(self, smp: dict, where: str, path: str, n_targets: int) -> tuple[np.ndarray, np.ndarray, str]:
        """Key times ``(K,)``, values ``(K, C)`` or ``(K, 3, C)`` and interpolation of one sampler."""
        interp = smp.get("interpolation") or "LINEAR"
        per_key = 3 if interp == "CUBICSPLINE" else 1
        n_keys = self.accessor_spec(smp["input"], f"{where}.input", ("SCALAR",), (5126,))["count"]
        width = {"translation": 3, "rotation": 4, "scale": 3}.get(path, 1)
        out_acc = self.accessor_spec(smp["output"], f"{where}.output", (("SCALAR",) if path == "weights"
                                     else ("VEC4",) if path == "rotation" else _VEC3))  # fmt: skip
        need = n_keys * per_key * (n_targets if path == "weights" else 1)
        if out_acc["count"] != need:
            raise self.fail(f"{where}.output has {out_acc['count']} values for {n_keys} {interp} keys of {path}"
                            f"{f' ({n_targets} targets)' if path == 'weights' else ''}; it needs {need}")  # fmt: skip
        times = self.accessor(smp["input"], f"{where}.input").ravel()
        if np.any(np.diff(times) < 0) or np.abs(times).max() > MAX_CLIP_SECONDS:
            raise self.fail(f"{where}.input times are not increasing seconds within ±{MAX_CLIP_SECONDS:g}")
        vals = self.accessor(smp["output"], f"{where}.output", bound=MAX_SCALE if path == "scale" else MAX_ABS)
        if path == "weights":
            width = n_targets
        vals = vals.reshape((n_keys, 3, width) if per_key == 3 else (n_keys, width))
        return times, vals, interp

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
