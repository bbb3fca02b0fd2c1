"""drawover for Blender: draw over a frame with Grease Pencil, stylize the action, get it back on your rig.

This package runs inside Blender. It does not import drawover: it runs the installed ``drawover`` command
(its path is a preference) and reads and writes files in a work folder beside the .blend.
"""

from __future__ import annotations

import bpy

from .operators import CLASSES


class DrawoverPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    drawover_path: bpy.props.StringProperty(
        name="drawover command",
        description="Path to the installed 'drawover' command (empty: find it on the PATH)",
        subtype="FILE_PATH",
        default="",
    )

    def draw(self, context):
        self.layout.prop(self, "drawover_path")


def _is_grease_pencil(_self, ob) -> bool:
    return ob.type == "GREASEPENCIL"


class DrawoverSettings(bpy.types.PropertyGroup):
    folder: bpy.props.StringProperty(
        name="Work folder",
        description="Where the character, shot, drawings and result are written (// is the .blend's folder)",
        subtype="DIR_PATH",
        default="//drawover",
    )
    grease_pencil: bpy.props.PointerProperty(
        name="Grease Pencil", type=bpy.types.Object, poll=_is_grease_pencil,
        description="The Grease Pencil object you draw on in camera view",
    )  # fmt: skip
    layer: bpy.props.StringProperty(name="Layer", description="The layer to rasterise (empty: the active one)")
    before: bpy.props.IntProperty(name="Ease in", description="Frames the change grows over", default=6, min=0)
    after: bpy.props.IntProperty(name="Ease out", description="Frames the change fades over", default=6, min=0)
    pose: bpy.props.EnumProperty(
        name="Pose",
        items=[("AUTO", "Fit to drawing", "drawover fits the pose to the drawing (pose: auto)"),
               ("NONE", "Keep", "No pose change; only the shape follows the drawing")],
        default="AUTO",
    )  # fmt: skip
    anchors: bpy.props.EnumProperty(
        name="Lines",
        items=[("AUTO", "Match to ink", "drawover matches the character's lines to the drawing (anchors: auto)"),
               ("NONE", "Pose only", "No line correspondence: only the pose follows the drawing, no shape change")],
        default="AUTO",
    )  # fmt: skip
    render_preview: bpy.props.BoolProperty(
        name="Preview video", description="Also render drawover's frames and preview.mp4 (slower)", default=False
    )


class DRAWOVER_PT_panel(bpy.types.Panel):
    bl_label = "drawover"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "drawover"

    def draw(self, context):
        s = context.scene.drawover
        col = self.layout.column()
        col.prop(s, "folder")
        col.operator("drawover.frame_to_draw_over", icon="OUTLINER_OB_CAMERA")
        col.separator()
        col.prop(s, "grease_pencil")
        col.prop(s, "layer")
        col.operator("drawover.drawing", icon="GREASEPENCIL")
        col.separator()
        row = col.row(align=True)
        row.prop(s, "before")
        row.prop(s, "after")
        col.prop(s, "pose")
        col.prop(s, "anchors")
        col.prop(s, "render_preview")
        col.operator("drawover.stylize", icon="ARMATURE_DATA")


_ALL = (DrawoverPreferences, DrawoverSettings, *CLASSES, DRAWOVER_PT_panel)


def register() -> None:
    for cls in _ALL:
        bpy.utils.register_class(cls)
    bpy.types.Scene.drawover = bpy.props.PointerProperty(type=DrawoverSettings)


def unregister() -> None:
    del bpy.types.Scene.drawover
    for cls in reversed(_ALL):
        bpy.utils.unregister_class(cls)
