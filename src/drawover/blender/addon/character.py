"""Export the user's armature and its meshes as the glTF character drawover reads, tagged so results map back.

Blender's glTF exporter may split a vertex (UV seams, sharp edges) and reorders them, so each mesh gets a
temporary point attribute ``_DRAWOVER_VERTEX`` holding its Blender vertex index (the exporter writes attributes
whose name starts with an underscore). Every glTF vertex of ``character.glb`` — and of drawover's
``stylized.glb``, which keeps the attribute — thus names the Blender vertex it came from. The attribute is
removed again after the export; the user's mesh is left as it was.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from .glb import Glb

VERTEX_ATTRIBUTE = "_DRAWOVER_VERTEX"


class CharacterError(Exception):
    """The selection cannot be exported as a character; the message says what to select or change."""


@dataclass(frozen=True)
class ExportedCharacter:
    """What the export wrote and how its clip's frames line up with the scene's.

    Attributes
    ----------
    path : Path
    clip : str or int
        The glTF animation the shot plays (the armature's action): its name, or its index if it has none.
    frame_offset : int
        The scene frame of drawover's frame 0 (the clip's first key): scene frame = drawover frame + offset.
    n_frames : int
        Frames of the clip at the scene's frame rate.
    """

    path: Path
    clip: str | int
    frame_offset: int
    n_frames: int


def selected_armature(context: bpy.types.Context) -> bpy.types.Object:
    """The active object if it is an armature, else the one selected armature, else the scene's only armature.

    The last lets Stylize run while the animator is still in the Grease Pencil object's Draw mode.
    """
    ob = context.active_object
    if ob is not None and ob.type == "ARMATURE":
        return ob
    for candidates in (context.selected_objects, context.scene.objects):
        arms = [o for o in candidates if o.type == "ARMATURE"]
        if len(arms) == 1:
            return arms[0]
        if len(arms) > 1:
            break
    raise CharacterError("select the character's armature (the scene has several, or none)")


def character_meshes(arm: bpy.types.Object) -> list[bpy.types.Object]:
    """The character's mesh objects, by name: those an Armature modifier binds to ``arm`` and those parented to
    it (to a bone or to the armature object: rigid parts, which the exporter writes under their joint)."""
    out = [
        o
        for o in bpy.data.objects
        if o.type == "MESH"
        and (o.parent == arm or any(m.type == "ARMATURE" and m.object == arm for m in o.modifiers))
    ]
    if not out:
        raise CharacterError(
            f"armature {arm.name!r} moves no mesh (no mesh has an Armature modifier using it or is parented to it)"
        )
    return sorted(out, key=lambda o: o.name)


def export_character(context: bpy.types.Context, arm: bpy.types.Object, path: Path) -> ExportedCharacter:
    """Write ``arm``, its meshes and its active action to ``path`` (``.glb``) with Blender's glTF exporter.

    Raises
    ------
    CharacterError
        Without an action on the armature, or when the exporter writes no clip.
    """
    if arm.animation_data is None or arm.animation_data.action is None:
        raise CharacterError(f"armature {arm.name!r} has no action; give it the animation to stylize")
    meshes = character_meshes(arm)
    path.parent.mkdir(parents=True, exist_ok=True)
    selected = list(context.selected_objects)
    active = context.view_layer.objects.active
    tmp = path.with_name(f".{path.name}.tmp.glb")
    try:
        for me in {o.data for o in meshes}:
            if VERTEX_ATTRIBUTE in me.attributes:
                me.attributes.remove(me.attributes[VERTEX_ATTRIBUTE])
            att = me.attributes.new(VERTEX_ATTRIBUTE, "FLOAT", "POINT")  # exact up to 2**24 vertices
            att.data.foreach_set("value", np.arange(len(me.vertices), dtype=np.float32))
        for o in context.view_layer.objects:
            o.select_set(o == arm or o in meshes)
        context.view_layer.objects.active = arm
        bpy.ops.export_scene.gltf(
            filepath=str(tmp),
            export_format="GLB",
            use_selection=True,
            export_attributes=True,
            export_apply=False,  # the Armature modifier must stay a skin, not be baked into the mesh
            export_animations=True,
            export_animation_mode="ACTIVE_ACTIONS",
            export_force_sampling=True,
            export_cameras=False,
            export_lights=False,
            export_image_format="NONE",  # drawover reads base colours; textures only slow the export
        )
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
        for me in {o.data for o in meshes}:
            if VERTEX_ATTRIBUTE in me.attributes:
                me.attributes.remove(me.attributes[VERTEX_ATTRIBUTE])
        for o in context.view_layer.objects:
            o.select_set(o in selected)
        context.view_layer.objects.active = active
    glb = Glb(path)
    anims = glb.doc.get("animations", [])
    if not anims:
        raise CharacterError(f"the glTF exporter wrote no animation for {arm.name!r}; check its action has keys")
    # The armature's clip: the one moving the most nodes (a mesh's shape-key action may come out separately)
    anim = max(anims, key=lambda a: sum(c["target"].get("path") != "weights" for c in a["channels"]))
    times = np.concatenate([glb.accessor(s["input"])[:, 0] for s in anim["samplers"]])
    fps = context.scene.render.fps / context.scene.render.fps_base
    offset = int(round(float(times.min()) * fps))
    n_frames = int(np.floor((times.max() - times.min()) * fps + 1e-6)) + 1
    return ExportedCharacter(path, anim.get("name", anims.index(anim)), offset, n_frames)
