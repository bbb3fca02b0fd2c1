"""Export the stylized result as one self-contained glTF 2.0 binary (``stylized.glb``).

The stylized mesh is ordinary linear blend skinning of ``v_hat + existing morphs + sum_k alpha_k(t) d_k``
(../shared/DESIGN.md, stages 5 and 6), and ``d_k`` is a bind-space offset field: exactly a glTF morph
target, which the format applies before skinning. So the result is stored as

* one new morph target per example on every mesh instance of the character, named after the example
  (with ``_2``, ``_3`` ... where the mesh already has a target of that name, as a re-stylized file does);
  a vertex whose offset is at most ``ZERO_OFFSET`` of the mesh's size counts as still;
* one new animation (``clip_name``) holding the edited clip (LINEAR keys at ``k / fps``, starting at
  t = 0) and the ``weights`` of every mesh node: its existing targets' weights followed by
  ``alpha[:, k]`` for the new ones. A channel the edit left as the source clip had it keeps the
  source's keys (shared, or the ones inside the clip's span); a channel holding one value gets two keys.

When the character came from a ``.glb`` / ``.gltf`` file, the **source document is patched** rather than
rebuilt, so everything else the user had survives untouched: materials, textures, cameras, other clips,
existing morph targets, node and mesh names, extras and extensions. The JSON is edited as plain
dictionaries (pygltflib's classes drop fields such as ``node.weights``); the source's accessors are read
with the same code as :func:`drawover.io.gltf_read.load_gltf`. What changes, and why:

* All buffers the file uses (the GLB binary chunk, external ``.bin`` files, data URIs) are merged into the
  one binary chunk of the output, each at a 4-byte boundary, and images given by URI become buffer views,
  so the ``.glb`` stands alone.
* A mesh instanced by several nodes of the character gets one copy per instancing node (placed right
  after the original, so the vertex order of the file — mesh, node, primitive — is unchanged), because
  each instance carries its own offsets.
* Every primitive of a patched mesh gets the same number of targets (a glTF rule): existing targets
  first, then the new ones; a primitive without deltas gets an all-zero accessor (no buffer view), a
  target whose deltas are mostly zero is stored sparse.
* Existing ``weights`` channels are rewritten with zeros for the new targets, and ``mesh.weights`` /
  ``node.weights`` defaults are extended with zeros, so every other clip plays exactly as before. The
  outputs they replace are removed (:mod:`drawover.io.gltf_tidy`), with their bytes.
* A node defined by ``matrix`` that the new clip has to animate is rewritten as the equivalent
  translation / rotation / scale (the spec forbids animating ``matrix`` nodes).

A character without a source glTF (a BVH clip on a generated body) is written from scratch with
:func:`drawover.io.gltf_write.write_glb`. Either way the file is written atomically and the source file
is never modified.
"""

from __future__ import annotations

import base64
import copy
import dataclasses
import json
import mimetypes
import os
import struct
from collections.abc import Collection, Iterable, Sequence
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from drawover.errors import file_error
from drawover.io import gltf_tidy, gltf_write
from drawover.io.files import atomic_path
from drawover.io.gltf_keys import clip_to_animation, kept_keys
from drawover.io.gltf_read import _GLB_MAGIC, _Reader, _split_glb
from drawover.rig.animation import Animation, Channel
from drawover.rig.character import Character
from drawover.rig.clip import Clip

__all__ = ["ZERO_OFFSET", "clip_to_animation", "export_stylized"]

_ARRAY_BUFFER = 34962
_FLOAT, _UNSIGNED_SHORT, _UNSIGNED_INT = 5126, 5123, 5125
_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}
_TRS_PATHS = ("translation", "rotation", "scale")
_UNSUPPORTED_EXTENSIONS = ("EXT_meshopt_compression", "KHR_meshopt_compression", "KHR_draco_mesh_compression")
ZERO_OFFSET = 1e-5
"""A vertex whose offset is at most this fraction of the mesh's size does not move (its delta is stored as 0)."""


# ----------------------------------------------------------------------------- public entry point


def export_stylized(
    character: Character,
    out_path: str | os.PathLike,
    *,
    clip: Clip,
    offsets: np.ndarray,
    alpha: np.ndarray,
    example_names: Sequence[str],
    clip_name: str = "stylized",
) -> list[str]:
    """Write the stylized character as a self-contained ``.glb`` that plays in any glTF viewer.

    Parameters
    ----------
    character : Character
        The character as read; when ``character.source`` is a ``.glb`` / ``.gltf`` file, that document
        is patched (everything in it is kept), otherwise the character is written from scratch.
    out_path : str or path-like
        The ``.glb`` to write (atomically); it must not be the source file.
    clip : Clip
        The edited clip, ``T`` frames over the character's skeleton, with its ``(T, M)`` morph weights.
    offsets : (K, V, 3) float
        Bind-space offset of every vertex for each example (the new morph targets' POSITION deltas).
    alpha : (T, K) float
        Weight of each example at each frame of ``clip``.
    example_names : sequence of str, length K
        Names of the new morph targets (``mesh.extras.targetNames``; Blender shape-key names); a name
        some mesh of the character already has gets ``_2``, ``_3`` ... (the same suffix on every mesh).
    clip_name : str
        Name of the new animation; made unique (``_2``, ``_3`` ...) if the file already has one by that
        name. Its keys sit at ``k / clip.fps`` from t = 0, whatever ``clip.start_time`` is.

    Returns
    -------
    list of str
        The names the new morph targets got, in the order of ``example_names``.

    Raises
    ------
    ValueError
        For arrays of the wrong shape or non-finite values, an output that is not ``.glb`` or is the
        source file.
    BadFileError
        When the source file is missing, unreadable, no longer matches ``character``, or uses a
        compression extension this exporter cannot patch.
    """
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".glb":
        raise ValueError(f"export_stylized: {out_path} must end in .glb (the export is always a binary glTF)")
    offsets, alpha, names = _checked_inputs(character, clip, offsets, alpha, example_names)
    offsets = _without_tiny(offsets, character.mesh.positions)
    source = character.source
    if source is not None and Path(source).suffix.lower() in (".glb", ".gltf"):
        source = Path(source)
        if out_path.resolve() == source.resolve():
            raise ValueError(f"export_stylized: {out_path} is the source file; write the export somewhere else")
        patch = _Patch(character, source)
        names = _unique_names(names, patch.target_names())
        data = patch.glb(clip, offsets, alpha, names, clip_name)
        with atomic_path(out_path) as tmp:
            with open(tmp, "wb") as f:
                gltf_write._write_chunks(f, data)
                f.flush()
                os.fsync(f.fileno())
        return names
    sk, mesh = character.skeleton, character.mesh
    names = _unique_names(names, mesh.morph_names)
    full = dataclasses.replace(clip, morph_weights=np.concatenate([clip.morph_weights, alpha], axis=1))
    stylized = clip_to_animation(
        full,
        sk,
        force=_driven(character.animations),
        morph_node=np.zeros(mesh.n_morph + len(names), dtype=np.int64),  # write_glb: one mesh node
        name=_unique_name(clip_name, [a.name for a in character.animations]),
    )
    gltf_write.write_glb(
        character,
        out_path,
        animations=[*character.animations, stylized],
        extra_morph_targets=[(n, offsets[k]) for k, n in enumerate(names)],
    )
    return names


def _checked_inputs(
    character: Character, clip: Clip, offsets: np.ndarray, alpha: np.ndarray, example_names: Sequence[str]
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    mesh, sk = character.mesh, character.skeleton
    offsets = np.asarray(offsets, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    names = [str(n) for n in example_names]
    K, T, V = len(names), clip.n_frames, mesh.n_vertices
    if offsets.shape != (K, V, 3):
        raise ValueError(
            f"export_stylized: offsets must be (K={K}, V={V}, 3) for {K} example names, got {offsets.shape}"
        )
    if alpha.shape != (T, K):
        raise ValueError(f"export_stylized: alpha must be (T={T}, K={K}), got {alpha.shape}")
    if clip.rotation.shape != (T, sk.n_nodes, 4) or clip.translation.shape != (T, sk.n_nodes, 3):
        raise ValueError(
            f"export_stylized: the clip poses {clip.rotation.shape[1]} nodes, the skeleton has {sk.n_nodes}"
        )
    if clip.morph_weights.shape != (T, mesh.n_morph):
        raise ValueError(
            f"export_stylized: clip.morph_weights must be (T={T}, M={mesh.n_morph}), got {clip.morph_weights.shape}"
        )
    if T == 0 or not clip.fps > 0:
        raise ValueError(f"export_stylized: the clip needs frames and a positive fps (T={T}, fps={clip.fps})")
    if len(set(names)) != K:
        raise ValueError(f"export_stylized: example names must be distinct, got {names}")
    for what, a in (
        ("offsets", offsets),
        ("alpha", alpha),
        ("clip.rotation", clip.rotation),
        ("clip.translation", clip.translation),
        ("clip.scale", clip.scale),
        ("clip.morph_weights", clip.morph_weights),
    ):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"export_stylized: {what} has NaN/inf values")
    return offsets, alpha, names


def _without_tiny(offsets: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """``offsets`` with every vertex offset of length at most ``ZERO_OFFSET`` x the mesh's size set to 0.

    A solver's offset field decays smoothly but never reaches an exact zero; without this a drawing of
    the hand would store the whole body's vertices. A player's positions move by at most the tolerance.
    """
    size = float(np.ptp(positions, axis=0).max()) if len(positions) else 0.0
    tiny = np.linalg.norm(offsets, axis=-1) <= ZERO_OFFSET * size
    return np.where(tiny[..., None], 0.0, offsets)


def _unique_names(names: Sequence[str], taken: Iterable[str]) -> list[str]:
    """``names`` with a ``_2``, ``_3`` ... suffix on each one already ``taken`` (or taken by an earlier one)."""
    used = {str(t) for t in taken}
    out = []
    for n in names:
        u = _unique_name(n, used)
        used.add(u)
        out.append(u)
    return out


def _driven(animations: Iterable[Animation]) -> set[tuple[int, str]]:
    """Every ``(node, path)`` translation / rotation / scale that one of ``animations`` drives."""
    return {(c.node, c.path) for a in animations for c in a.channels if c.path in _TRS_PATHS}


def _unique_name(name: str, taken: Collection[str]) -> str:
    if name not in taken:
        return name
    k = 2
    while f"{name}_{k}" in taken:
        k += 1
    return f"{name}_{k}"


# ----------------------------------------------------------------------------- patching a source glTF


class _Patch:
    """The source document as dictionaries plus the one binary chunk of the output; private."""

    def __init__(self, character: Character, path: Path) -> None:
        self.character, self.path = character, path
        raw, blob = _read_json(path)
        self.reader = _Reader(path, _JsonView(raw), raw, blob)  # the reader's buffer and accessor decoding
        self.gl: dict = copy.deepcopy(raw)
        self.chunks: list[bytes] = []
        self.offset = 0
        self.replaced: set[int] = set()  # accessors the patch stopped using (dropped at the end)
        self.shifted: dict[int, int] = {}  # source key-time accessor -> its copy starting at the clip's t = 0
        used = set(self.gl.get("extensionsUsed", [])) | set(self.gl.get("extensionsRequired", []))
        for ext in _UNSUPPORTED_EXTENSIONS:
            if ext in used:
                raise file_error(
                    path,
                    f"uses {ext}, which the stylized export cannot patch",
                    "decompress it first (e.g. gltfpack -noq, or gltf-transform copy) and reload",
                )

    # -- binary data

    def _append(self, data: bytes, *, target: int | None = None) -> int:
        """Append ``data`` at a 4-byte boundary as a new buffer view; its index."""
        view = {"buffer": 0, "byteOffset": self._append_raw(data), "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.gl.setdefault("bufferViews", []).append(view)
        return len(self.gl["bufferViews"]) - 1

    def _append_raw(self, data: bytes) -> int:
        start = self.offset
        self.chunks.append(bytes(data))
        pad = -len(data) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
        self.offset += len(data) + pad
        return start

    def _accessor(self, acc: dict) -> int:
        self.gl.setdefault("accessors", []).append(acc)
        return len(self.gl["accessors"]) - 1

    def _float_accessor(self, data: np.ndarray, *, minmax: bool = False, target: int | None = None) -> int:
        """A float32 accessor of ``data`` ``(N,)`` or ``(N, C)``."""
        a = np.ascontiguousarray(data, dtype=np.float32)
        flat = a.reshape(len(a), -1)
        acc = {
            "bufferView": self._append(a.tobytes(), target=target),
            "componentType": _FLOAT,
            "count": int(flat.shape[0]),
            "type": _TYPES[flat.shape[1]],
        }
        if minmax and len(flat):
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
        return self._accessor(acc)

    def _delta_accessor(self, delta: np.ndarray) -> int:
        """A morph-target POSITION accessor ``(n, 3)``: dense, sparse or all-zero (no buffer view)."""
        d = np.ascontiguousarray(delta, dtype=np.float32)
        n = len(d)
        moving = np.flatnonzero(np.any(d != 0, axis=1))
        index_type = np.uint16 if n <= 65535 else np.uint32
        if len(moving) * (12 + np.dtype(index_type).itemsize) >= 12 * n:  # sparse would not be smaller
            return self._float_accessor(d, minmax=True, target=_ARRAY_BUFFER)
        acc: dict = {"componentType": _FLOAT, "count": n, "type": "VEC3", "min": [0.0] * 3, "max": [0.0] * 3}
        if len(moving):
            vals = d[moving]
            idx = moving.astype(index_type)
            acc["sparse"] = {
                "count": int(len(moving)),
                "indices": {
                    "bufferView": self._append(idx.tobytes()),
                    "componentType": _UNSIGNED_SHORT if idx.dtype == np.uint16 else _UNSIGNED_INT,
                },
                "values": {"bufferView": self._append(vals.tobytes())},
            }
            lo, hi = vals.min(axis=0), vals.max(axis=0)
            if len(moving) < n:  # the other vertices keep the zero base
                lo, hi = np.minimum(lo, 0), np.maximum(hi, 0)
            acc["min"] = [float(x) for x in lo]
            acc["max"] = [float(x) for x in hi]
        return self._accessor(acc)

    def _merge_buffers(self) -> None:
        """Copy every buffer the views use into the output chunk and point the views at it."""
        views = self.gl.get("bufferViews", [])
        base: dict[int, int] = {}
        for b in sorted({int(v["buffer"]) for v in views}):
            length = self.gl["buffers"][b].get("byteLength", 0) if 0 <= b < len(self.gl.get("buffers", [])) else 0
            base[b] = self._append_raw(self.reader.buffer(b)[:length])
        for v in views:
            v["byteOffset"] = int(v.get("byteOffset", 0)) + base[int(v["buffer"])]
            v["buffer"] = 0
        self.gl["buffers"] = []

    def _embed_images(self) -> None:
        """Turn every image given by a URI (file or data URI) into a buffer view."""
        for i, img in enumerate(self.gl.get("images", [])):
            uri = img.get("uri")
            if uri is None:
                continue
            if uri.startswith("data:"):
                head, _, payload = uri.partition(",")
                data = base64.b64decode(payload) if head.endswith(";base64") else unquote(payload).encode("latin-1")
                mime = head[5:].split(";")[0] or None
            else:
                file = self.path.parent / unquote(uri)
                if not file.is_file():
                    raise file_error(
                        self.path,
                        f"images[{i}] refers to {uri!r}, which is missing",
                        f"put {file.name} beside {self.path.name}",
                    )
                data = file.read_bytes()
                mime = None
            mime = img.get("mimeType") or _sniff_mime(data) or mime or mimetypes.guess_type(uri)[0]
            img["bufferView"] = self._append(data)
            img["mimeType"] = mime or "application/octet-stream"
            del img["uri"]

    # -- structure

    def target_names(self) -> list[str]:
        """Every morph-target name some mesh of the character already has (the new ones must differ)."""
        meshes = self.gl.get("meshes", [])
        taken = list(self.character.mesh.morph_names)
        for m in {p.mesh_index for p in self.character.mesh.parts}:  # a loop over meshes
            extras = meshes[m].get("extras") if 0 <= m < len(meshes) else None
            if isinstance(extras, dict) and isinstance(extras.get("targetNames"), list):
                taken += [str(x) for x in extras["targetNames"]]
        return taken

    def _check_matches(self) -> None:
        """The character must still describe this file (same meshes, nodes and vertex counts)."""
        gl, sk = self.gl, self.character.skeleton
        nodes, meshes = gl.get("nodes", []), gl.get("meshes", [])
        if np.any(sk.source_index < 0) or np.any(sk.source_index >= len(nodes)):
            raise file_error(
                self.path,
                "the character's skeleton does not match the file's nodes",
                "reload the character from this file before exporting",
            )
        for part in self.character.mesh.parts:
            g = int(sk.source_index[part.node])
            m, p = part.mesh_index, part.primitive_index
            ok = nodes[g].get("mesh") == m and 0 <= m < len(meshes) and 0 <= p < len(meshes[m]["primitives"])
            if ok:
                pos = meshes[m]["primitives"][p].get("attributes", {}).get("POSITION")
                ok = pos is not None and gl["accessors"][pos]["count"] == part.vertex_stop - part.vertex_start
            if not ok:
                raise file_error(
                    self.path,
                    f"meshes[{m}].primitives[{p}] on nodes[{g}] no longer matches the "
                    "character (edited file or modified mesh)",
                    "reload the character from this file before exporting",
                )

    def _patch_meshes(self, offsets: np.ndarray, names: list[str]) -> dict[int, int]:
        """Add the new targets; one mesh copy per extra instancing node. Returns {node: old target count}."""
        gl, character = self.gl, self.character
        sk, mesh = character.skeleton, character.mesh
        nodes, meshes = gl.get("nodes", []), gl.get("meshes", [])
        K = len(names)
        old_count = {i: _n_targets(meshes[n["mesh"]]) for i, n in enumerate(nodes) if "mesh" in n}
        parts = {(p.mesh_index, int(sk.source_index[p.node]), p.primitive_index): p for p in mesh.parts}
        instances: dict[int, list[int]] = {}
        for m, g, _ in parts:
            instances.setdefault(m, [])
            if g not in instances[m]:
                instances[m].append(g)
        if K == 0:
            return old_count
        new_meshes: list[dict] = []
        new_index: dict[int, int] = {}  # old mesh index -> index of the original in the new list
        owner: dict[int, tuple[int, int]] = {}  # instancing node -> (old mesh index, its mesh in the new list)
        for m, gm in enumerate(meshes):  # a loop over meshes; copies follow their original
            new_index[m] = len(new_meshes)
            insts = sorted(instances.get(m, []))
            copies = [copy.deepcopy(gm) for _ in insts[1:]]
            new_meshes.append(gm)
            if insts:
                owner[insts[0]] = (m, new_index[m])
            for g, c in zip(insts[1:], copies, strict=True):
                label = nodes[g].get("name") or f"node{g}"
                c["name"] = f"{gm.get('name') or f'mesh{m}'}_{label}"
                owner[g] = (m, len(new_meshes))
                new_meshes.append(c)
        for g, node in enumerate(nodes):
            if "mesh" in node:
                node["mesh"] = owner[g][1] if g in owner else new_index[node["mesh"]]
        gl["meshes"] = new_meshes
        patched = set()
        for g, (m, mi) in owner.items():  # a loop over mesh instances
            gm = new_meshes[mi]
            patched.add(mi)
            n_old = _n_targets(gm)
            for p, prim in enumerate(gm["primitives"]):  # a loop over primitives
                n = gl["accessors"][prim["attributes"]["POSITION"]]["count"]
                targets = prim.setdefault("targets", [])
                while len(targets) < n_old:  # an inconsistent source: give short primitives zero targets
                    targets.append({"POSITION": self._delta_accessor(np.zeros((n, 3)))})
                part = parts.get((m, g, p))
                for k in range(K):
                    d = offsets[k, part.vertex_start : part.vertex_stop] if part is not None else np.zeros((n, 3))
                    targets.append({"POSITION": self._delta_accessor(d)})
            self._extend_names(gm, g, n_old, names)
        for node in nodes:  # node-level default weights follow their mesh's target count
            if "mesh" in node and "weights" in node and node["mesh"] in patched:
                w = list(node["weights"])
                node["weights"] = w + [0.0] * (_n_targets(new_meshes[node["mesh"]]) - len(w))
        return old_count

    def _extend_names(self, gm: dict, g: int, n_old: int, names: list[str]) -> None:
        extras = gm.get("extras")
        if extras is None:
            extras = gm["extras"] = {}
        sk, mesh = self.character.skeleton, self.character.mesh
        if isinstance(extras, dict):
            have = [str(x) for x in extras.get("targetNames", [])][:n_old]
            if len(have) < n_old:
                mine = [mesh.morph_names[i] for i in np.flatnonzero(sk.source_index[mesh.morph_node] == g)]
                have += [mine[i] if i < len(mine) else f"target_{i}" for i in range(len(have), n_old)]
            extras["targetNames"] = have + names
        if "weights" in gm:
            w = [float(x) for x in gm["weights"]][:n_old]
            gm["weights"] = w + [0.0] * (n_old - len(w)) + [0.0] * len(names)

    def _pad_weight_channels(self, old_count: dict[int, int]) -> None:
        """Existing ``weights`` outputs get zeros for the new targets (keys x targets values)."""
        gl = self.gl
        nodes = gl.get("nodes", [])
        for a_index, anim in enumerate(gl.get("animations", [])):
            done: set[int] = set()
            for ch in anim.get("channels", []):
                tgt = ch.get("target", {})
                g = tgt.get("node")
                if tgt.get("path") != "weights" or g is None or "mesh" not in nodes[g]:
                    continue
                old, new = old_count.get(g, 0), _n_targets(gl["meshes"][nodes[g]["mesh"]])
                if old == 0 or new == old:
                    continue
                s = ch["sampler"]
                if s in done:  # a sampler shared by two channels is padded once
                    continue
                smp = anim["samplers"][s]
                where = f"animations[{a_index}].samplers[{s}]"
                keys = self.reader.accessor(smp["input"], f"{where}.input").size
                per_key = 3 if smp.get("interpolation", "LINEAR") == "CUBICSPLINE" else 1
                vals = self.reader.accessor(smp["output"], f"{where}.output").ravel()
                if vals.size != keys * per_key * old:
                    raise file_error(
                        self.path,
                        f"{where}.output has {vals.size} values for {keys} keys of {old} morph weights",
                        "re-export the file",
                    )
                padded = np.zeros((keys * per_key, new))
                padded[:, :old] = vals.reshape(keys * per_key, old)
                self.replaced.add(int(smp["output"]))
                smp["output"] = self._float_accessor(padded.ravel())
                done.add(s)

    def _add_animation(self, clip: Clip, alpha: np.ndarray, clip_name: str) -> None:
        gl, character = self.gl, self.character
        sk, mesh = character.skeleton, character.mesh
        nodes = gl.get("nodes", [])
        anim = clip_to_animation(
            clip,
            sk,
            nodes=np.flatnonzero(sk.source_index >= 0),
            force=_driven(character.animations),
            name=_unique_name(clip_name, [a.get("name") for a in gl.get("animations", [])]),
        )
        times = np.arange(clip.n_frames) / clip.fps
        t_acc = self._float_accessor(times, minmax=True)
        samplers, channels = [], []
        source = self._source_samplers(clip.name)
        ends: list[int] = []  # key times [0, last frame] of the channels that hold one value
        outputs: dict[bytes, int] = {}  # one accessor for equal outputs (e.g. the weights of 84 instances)

        def add(g: int, path: str, values: np.ndarray) -> None:
            inp = t_acc
            if path != "weights" and len(values) > 2 and np.all(values == values[:1]):
                if not ends:  # e.g. a node another clip drives, held at rest here: two keys say as much
                    ends.append(self._float_accessor(times[[0, -1]], minmax=True))
                inp, values = ends[0], values[:2]
            data = np.ascontiguousarray(values, dtype=np.float32)
            key = f"{inp} {data.shape}".encode() + data.tobytes()
            if key not in outputs:
                outputs[key] = self._float_accessor(data)
            samplers.append({"input": inp, "output": outputs[key], "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": g, "path": path}})

        for ch in anim.channels:  # a loop over channels, each one array
            g = int(sk.source_index[ch.node])
            if "matrix" in nodes[g]:  # animated nodes must be TRS (glTF 2.0, 3.11)
                del nodes[g]["matrix"]
                nodes[g]["translation"] = [float(x) for x in sk.rest_translation[ch.node]]
                nodes[g]["rotation"] = [float(x) for x in sk.rest_rotation[ch.node]]
                nodes[g]["scale"] = [float(x) for x in sk.rest_scale[ch.node]]
            kept = None
            if (g, ch.path) in source:
                kept = self._kept_sampler(*source[(g, ch.path)], ch.path, clip, ch.values)
            if kept is None:
                add(g, ch.path, ch.values)
            else:  # the edit left this channel as the source clip had it: its own keys, not every frame
                samplers.append(kept)
                channels.append({"sampler": len(samplers) - 1, "target": {"node": g, "path": ch.path}})
        K = alpha.shape[1]
        mesh_nodes = sorted({int(sk.source_index[p.node]) for p in mesh.parts})
        for g in mesh_nodes:  # a loop over mesh nodes
            n = _n_targets(gl["meshes"][nodes[g]["mesh"]])
            if n == 0:
                continue
            own = np.flatnonzero(sk.source_index[mesh.morph_node] == g) if mesh.n_morph else np.zeros(0, np.int64)
            w = np.zeros((clip.n_frames, n))
            n_own = min(len(own), n - K)
            w[:, :n_own] = clip.morph_weights[:, own[:n_own]]
            w[:, n - K :] = alpha
            add(g, "weights", w.ravel())
        gl.setdefault("animations", []).append({"name": anim.name, "samplers": samplers, "channels": channels})

    def _source_samplers(self, name: str) -> dict[tuple[int, str], tuple[dict, str]]:
        """The translation / rotation / scale samplers of the file's clip ``name``, by (glTF node, path).

        Empty unless exactly one animation has that name (as the reader names them).
        """
        anims = self.gl.get("animations", [])
        match = [i for i, a in enumerate(anims) if (a.get("name") or f"animation{i}") == name]
        if len(match) != 1:
            return {}
        a_index = match[0]
        anim, out = anims[a_index], {}
        samplers = anim.get("samplers", [])
        for ch in anim.get("channels", []):  # a loop over channels; a later one overrides, as when played
            tgt, s = ch.get("target") or {}, ch.get("sampler")
            if tgt.get("path") in _TRS_PATHS and isinstance(tgt.get("node"), int) and isinstance(s, int):
                if 0 <= s < len(samplers):
                    out[(tgt["node"], tgt["path"])] = (samplers[s], f"animations[{a_index}].samplers[{s}]")
        return out

    def _kept_sampler(self, smp: dict, where: str, path: str, clip: Clip, values: np.ndarray) -> dict | None:
        """A sampler playing the source's keys of one channel over the clip's frames, or None (see ``kept_keys``)."""
        interp = smp.get("interpolation", "LINEAR")
        if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
            return None
        cubic, width = interp == "CUBICSPLINE", 4 if path == "rotation" else 3
        times = self.reader.accessor(smp.get("input"), f"{where}.input").ravel().astype(np.float64)
        vals = self.reader.accessor(smp.get("output"), f"{where}.output").astype(np.float64)
        if len(times) == 0 or vals.size != len(times) * (3 if cubic else 1) * width or np.any(np.diff(times) <= 0):
            return None
        src = Channel(0, path, interp, times, vals.reshape((len(times), 3, width) if cubic else (len(times), width)))
        kept = kept_keys(src, clip, values)
        if kept is None:
            return None
        key_t, key_v, shared = kept
        if not shared:
            inp, out = self._float_accessor(key_t, minmax=True), self._float_accessor(key_v)
        else:  # the source's own data; its key times too when the clip starts at 0 as the source does
            inp, out = int(smp["input"]), int(smp["output"])
            if not np.array_equal(key_t, times):
                if inp not in self.shifted:
                    self.shifted[inp] = self._float_accessor(key_t, minmax=True)
                inp = self.shifted[inp]
        return {"input": inp, "output": out, "interpolation": interp}

    def glb(self, clip: Clip, offsets: np.ndarray, alpha: np.ndarray, names: list[str], clip_name: str) -> bytes:
        """The patched document as ``.glb`` bytes."""
        self._check_matches()
        self._merge_buffers()
        self._embed_images()
        old_count = self._patch_meshes(offsets, names)
        self._pad_weight_channels(old_count)
        self._add_animation(clip, alpha, clip_name)
        blob = b"".join(self.chunks)
        if gltf_tidy.tidy_safe(self.gl):  # no accessor the patch replaced stays behind, nor its bytes
            gltf_tidy.drop_unused(self.gl, self.replaced)
            blob = gltf_tidy.compact_blob(self.gl, blob)
        self.gl["buffers"] = [{"byteLength": len(blob)}]
        text = json.dumps(self.gl, separators=(",", ":"), allow_nan=False, ensure_ascii=False).encode("utf-8")
        text += b" " * (-len(text) % 4)
        total = 12 + 8 + len(text) + 8 + len(blob)
        return b"".join(
            [
                struct.pack("<4sII", b"glTF", 2, total),
                struct.pack("<II", len(text), 0x4E4F534A),
                text,
                struct.pack("<II", len(blob), 0x004E4942),
                blob,
            ]
        )


def _read_json(path: Path) -> tuple[dict, bytes | None]:
    """The document as plain JSON and the GLB binary chunk (checks as strict as the reader's, less parsing)."""
    if not path.is_file():
        raise file_error(path, "the character's source file is missing", "put it back or reload the character")
    data = path.read_bytes()
    blob = None
    if data[:4] == _GLB_MAGIC:
        data, blob = _split_glb(path, data)
    try:
        raw = json.loads(data.decode("utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise file_error(path, f"the glTF JSON cannot be parsed ({e})", "export the file again") from None
    if not isinstance(raw, dict) or not str(raw.get("asset", {}).get("version", "")).startswith("2"):
        raise file_error(path, "this is not a glTF 2.0 document", "give a glTF 2.0 file")
    return raw, blob


class _JsonView:
    """Attribute access to a JSON object, missing keys reading as None (what ``_Reader`` expects of pygltflib).

    Parsing a large document into pygltflib's classes takes seconds (RecursiveSkeletons: 5 s); the
    exporter only needs buffers, views and accessors, so it wraps the dictionaries instead.
    """

    def __init__(self, d: dict) -> None:
        self._d = d

    def __getattr__(self, name: str):  # noqa: ANN204 - JSON value
        value = _wrap(self._d.get(name))
        self.__dict__[name] = value  # wrap each field once (accessor lists are looked up per call)
        return value


def _wrap(v):  # noqa: ANN001, ANN202 - JSON value
    if isinstance(v, dict):
        return _JsonView(v)
    if isinstance(v, list):
        return [_wrap(x) for x in v]
    return v


def _n_targets(gm: dict) -> int:
    """Morph targets of a mesh (the most any of its primitives has)."""
    return max((len(p.get("targets") or []) for p in gm.get("primitives", [])), default=0)


def _sniff_mime(data: bytes) -> str | None:
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "image/webp"
    if data[:12] == b"\xabKTX 20\xbb\r\n\x1a\n":
        return "image/ktx2"
    return None
