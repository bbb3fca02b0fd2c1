"""Put drawover's result onto the user's own objects: a new action on the armature, shape keys on the meshes.

``stylized.glb`` holds the ``stylized`` clip (every joint, one key per shot frame) and one morph target per
drawing. Nothing of it is imported as a second character:

- **Pose.** The exporter turns a bone's pose matrix ``A_b`` (armature space) into its glTF joint's world matrix
  ``J_b`` by a fixed change of frame on each side: ``A_b = L @ J_b @ K_b`` with ``L`` the armature's inverse
  world matrix after glTF's +Y-up world, and ``K_b`` per bone. ``K_b`` comes from the rest pose (the file's
  node transforms against ``bone.matrix_local``), so no bone-axis convention is assumed. Each frame's
  ``A_b`` becomes the bone's local location, rotation (in the bone's own rotation mode) and scale, keyed into
  a new action; the user's action is kept (fake user) and can be assigned back at any time.
- **Drawings.** Each new morph target's offsets are taken from the glTF vertices back to the Blender vertices
  through the ``_DRAWOVER_VERTEX`` attribute (split copies of one vertex carry the same offset; they are
  averaged), turned into the mesh's local frame, and added as a shape key whose value is keyed from the
  clip's morph weights. Blender applies shape keys before the Armature modifier, as glTF applies morph
  targets before skinning.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np
from mathutils import Matrix

from .camera import GLTF_FROM_BLENDER
from .character import VERTEX_ATTRIBUTE
from .clip_eval import pose_nodes
from .glb import Glb

#: Custom properties the add-on leaves on the user's objects, so a second Stylize replaces its own results
#: (:mod:`.previous`).
GENERATED = "drawover_generated"
SOURCE_ACTION = "drawover_source_action"
SHAPE_KEYS = "drawover_shape_keys"
SOURCE_SLOT = "drawover_source_slot"


class ApplyError(Exception):
    """The result cannot be put on these objects; the message says why."""


@dataclass(frozen=True)
class Applied:
    """What was made: the armature's new action, the shape keys per mesh, the largest split-vertex spread."""

    action: str
    shape_keys: dict[str, list[str]]
    split_spread: float


def new_clip_index(character: Glb, stylized: Glb) -> int:
    """The clip drawover added: the last one whose name starts ``stylized`` and the character did not have."""
    old = {a.get("name") for a in character.doc.get("animations", [])}
    for i in range(len(stylized.doc.get("animations", [])) - 1, -1, -1):
        name = stylized.doc["animations"][i].get("name", "")
        if name.startswith("stylized") and name not in old:
            return i
    raise ApplyError(f"{stylized.path}: no stylized clip in drawover's output")


def _fcurves(action: bpy.types.Action, id_type: str, owner: str) -> tuple[bpy.types.ActionSlot, object]:
    """A slot for ``owner`` and its channelbag in a one-layer, one-strip action (Blender 4.4+ layered actions)."""
    slot = action.slots.new(id_type=id_type, name=owner)
    layer = action.layers.new("Layer")
    strip = layer.strips.new(type="KEYFRAME")
    return slot, strip.channelbag(slot, ensure=True)


def _key(bag, path: str, index: int, frames: np.ndarray, values: np.ndarray, group: str | None = None) -> None:
    fc = bag.fcurves.new(path, index=index, group_name=group) if group else bag.fcurves.new(path, index=index)
    fc.keyframe_points.add(len(frames))
    fc.keyframe_points.foreach_set("co", np.stack([frames, values], 1).astype(np.float32).ravel())
    fc.keyframe_points.foreach_set("interpolation", np.ones(len(frames), np.int32))  # LINEAR, as glTF plays it
    fc.update()


def _channelbag(action: bpy.types.Action, slot: bpy.types.ActionSlot):
    """The channelbag of ``slot`` in ``action``'s first keyframe strip that has one, else None."""
    for layer in action.layers:
        for strip in layer.strips:
            bag = strip.channelbag(slot)
            if bag is not None:
                return bag
    return None


def _copy_fcurves(src, dst) -> None:
    """Copy every F-curve of channelbag ``src`` into ``dst``: keys, handles, interpolation, extrapolation."""
    for fc in src.fcurves:
        new = dst.fcurves.new(fc.data_path, index=fc.array_index)
        n = len(fc.keyframe_points)
        new.keyframe_points.add(n)
        for prop, width, dtype in (("co", 2, np.float32), ("handle_left", 2, np.float32),
                                   ("handle_right", 2, np.float32), ("interpolation", 1, np.int32),
                                   ("handle_left_type", 1, np.int32), ("handle_right_type", 1, np.int32)):  # fmt: skip
            buf = np.empty(n * width, dtype)
            fc.keyframe_points.foreach_get(prop, buf)
            new.keyframe_points.foreach_set(prop, buf)
        new.extrapolation = fc.extrapolation
        new.update()


def _bone_local(arm: bpy.types.Object, A: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each bone's ``matrix_basis`` per frame from its armature-space pose matrices ``A`` ``(T, 4, 4)``."""
    out = {}
    for pb in arm.pose.bones:
        if pb.name not in A:
            continue
        bone = pb.bone
        if not (bone.use_inherit_rotation and bone.inherit_scale == "FULL" and bone.use_local_location):
            raise ApplyError(
                f"bone {bone.name!r}: set Inherit Rotation on, Inherit Scale to Full and Local Location on "
                "(Bone Properties › Relations / Transform) so the pose can be keyed exactly"
            )
        R = np.array(bone.matrix_local)
        if bone.parent is None:
            out[pb.name] = np.linalg.inv(R) @ A[pb.name]
        elif bone.parent.name in A:
            R_parent_bone = np.linalg.inv(np.array(bone.parent.matrix_local)) @ R
            out[pb.name] = np.linalg.inv(R_parent_bone) @ np.linalg.inv(A[bone.parent.name]) @ A[pb.name]
    return out


def apply_pose(arm: bpy.types.Object, stylized: Glb, clip: int, times: np.ndarray, frames: np.ndarray) -> str:
    """Key the stylized clip's skeleton into a new action on ``arm``; returns the action's name."""
    T_world, _ = pose_nodes(stylized, clip, times)
    T_rest, _ = pose_nodes(stylized, None, times[:1])
    # A bone's node: named like it and holding no mesh (a rigid part is often named like its bone, and
    # bones that deform nothing are nodes too, outside every skin's joints).
    names = {n.get("name"): i for i, n in enumerate(stylized.doc.get("nodes", [])) if "mesh" not in n}
    L = np.linalg.inv(np.array(arm.matrix_world)) @ np.linalg.inv(GLTF_FROM_BLENDER)
    A = {}
    for b in arm.data.bones:
        i = names.get(b.name)
        if i is None:
            continue
        K = np.linalg.inv(L @ T_rest[0, i]) @ np.array(b.matrix_local)
        A[b.name] = L @ T_world[:, i] @ K
    if not A:
        raise ApplyError(f"{stylized.path}: no joint is named like a bone of {arm.name!r}")
    basis = _bone_local(arm, A)
    source = arm.animation_data.action
    source.use_fake_user = True  # the user's own action stays in the file when the new one replaces it
    action = bpy.data.actions.new(f"{source.name}_drawover")
    action[GENERATED] = True
    slot, bag = _fcurves(action, "OBJECT", arm.name)
    for pb in arm.pose.bones:
        if pb.name not in basis:
            continue
        loc, rot, scale = [], [], []
        prev = None
        for M in basis[pb.name]:  # frames × bones decompositions, a few thousand at most
            t, q, s = Matrix(M.tolist()).decompose()
            if pb.rotation_mode == "QUATERNION":
                if prev is not None and q.dot(prev) < 0:
                    q.negate()  # keep the keys on one hemisphere so linear keys turn the short way
                prev = q.copy()
                r = tuple(q)
            elif pb.rotation_mode == "AXIS_ANGLE":
                axis, angle = q.to_axis_angle()
                r = (angle, *axis)
            else:
                e = q.to_euler(pb.rotation_mode, prev) if prev is not None else q.to_euler(pb.rotation_mode)
                prev = e
                r = tuple(e)
            loc.append(tuple(t))
            rot.append(r)
            scale.append(tuple(s))
        path = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(
            pb.rotation_mode, "rotation_euler"
        )
        for prop, values in (("location", loc), (path, rot), ("scale", scale)):
            values = np.asarray(values)
            for k in range(values.shape[1]):
                _key(bag, f'pose.bones["{pb.name}"].{prop}', k, frames, values[:, k], group=pb.name)
    if not source.get(GENERATED):
        arm[SOURCE_ACTION] = source.name
    arm.animation_data.action = action
    arm.animation_data.action_slot = slot
    return action.name


def _mesh_targets(ob: bpy.types.Object, character: Glb, stylized: Glb) -> list[tuple[dict, int, int]]:
    """``(primitive, its target count in character.glb, mesh index)`` for each primitive of ``ob``'s glTF node."""
    out = []
    for node in stylized.doc.get("nodes", []):
        if node.get("name") != ob.name or "mesh" not in node:
            continue
        prims = stylized.doc["meshes"][node["mesh"]]["primitives"]
        old = character.doc["meshes"][node["mesh"]]["primitives"] if node["mesh"] < len(character.doc["meshes"]) else []
        for p_i, prim in enumerate(prims):
            n_old = len(old[p_i].get("targets", [])) if p_i < len(old) else 0
            out.append((prim, n_old, node["mesh"]))
    return out


def apply_shape_keys(
    ob: bpy.types.Object, character: Glb, stylized: Glb, clip: int, times: np.ndarray, frames: np.ndarray
) -> tuple[list[str], float]:
    """Add one shape key per drawing to ``ob`` with its keyed weight; returns the names and the split spread."""
    prims = _mesh_targets(ob, character, stylized)
    if not prims:
        raise ApplyError(f"{stylized.path}: no mesh node named {ob.name!r}")
    _, weights = pose_nodes(stylized, clip, times)
    node_index = next(i for i, n in enumerate(stylized.doc["nodes"]) if n.get("name") == ob.name and "mesh" in n)
    me = ob.data
    n_v = len(me.vertices)
    basis = np.empty(n_v * 3, np.float32)
    (me.shape_keys.reference_key.data if me.shape_keys else me.vertices).foreach_get("co", basis)
    basis = basis.reshape(-1, 3).astype(np.float64)
    mesh = stylized.doc["meshes"][prims[0][2]]
    names = (mesh.get("extras") or {}).get("targetNames") or []
    # glTF vertices -> Blender vertices, and glTF mesh space -> the object's local space (fitted, exact affine)
    vid, pos = [], []
    for prim, _, _ in prims:
        att = prim["attributes"]
        if VERTEX_ATTRIBUTE not in att:
            raise ApplyError(f"{stylized.path}: mesh {ob.name!r} lost its {VERTEX_ATTRIBUTE} attribute")
        vid.append(np.round(stylized.accessor(att[VERTEX_ATTRIBUTE])[:, 0]).astype(np.int64))
        pos.append(stylized.accessor(att["POSITION"]))
    vid_all, pos_all = np.concatenate(vid), np.concatenate(pos)
    X = np.c_[pos_all, np.ones(len(pos_all))]
    affine, *_ = np.linalg.lstsq(X, basis[vid_all], rcond=None)  # (4, 3): local = [p, 1] @ affine
    n_old, n_all = prims[0][1], len(prims[0][0].get("targets", []))
    count = np.bincount(vid_all, minlength=n_v).astype(np.float64)
    made, spread = [], 0.0
    if me.shape_keys is None:
        ob.shape_key_add(name="Basis", from_mix=False)
    bag = None
    for j in range(n_old, n_all):
        d = np.concatenate([stylized.accessor(prim["targets"][j]["POSITION"]) for prim, _, _ in prims]) @ affine[:3]
        d_v = np.zeros((n_v, 3))
        np.add.at(d_v, vid_all, d)
        d_v /= np.maximum(count, 1)[:, None]
        spread = max(spread, float(np.abs(d - d_v[vid_all]).max(initial=0.0)))
        name = names[j] if j < len(names) else f"drawover_{j}"
        kb = ob.shape_key_add(name=name, from_mix=False)
        kb.data.foreach_set("co", (basis + d_v).astype(np.float32).ravel())
        w = weights.get(node_index, np.zeros((len(times), n_all)))[:, j]
        kb.slider_min, kb.slider_max = min(0.0, float(w.min()) - 1e-3), max(1.0, float(w.max()) + 1e-3)
        made.append(kb.name)
        ob[SHAPE_KEYS] = made  # as each is made, so a failure half-way can still be taken off
        if bag is None:
            key = me.shape_keys
            ad = key.animation_data_create()
            action = bpy.data.actions.new(f"{ob.name}_drawover_weights")
            action[GENERATED] = True
            slot, bag = _fcurves(action, "KEY", key.name)
            if ad.action is not None and ad.action_slot is not None:  # the user's shape-key animation plays on
                source = _channelbag(ad.action, ad.action_slot)
                if source is not None:
                    _copy_fcurves(source, bag)
                ad.action.use_fake_user = True
                ob[SOURCE_ACTION] = ad.action.name
                ob[SOURCE_SLOT] = ad.action_slot.identifier
            ad.action = action
            ad.action_slot = slot
        _key(bag, f'key_blocks["{kb.name}"].value', 0, frames, w)
    return made, spread
