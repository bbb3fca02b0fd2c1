"""The add-on's three operators: Frame to draw over, The Drawing, Stylize."""

from __future__ import annotations

import tempfile
from pathlib import Path

import bpy
import numpy as np

from .apply import GENERATED, ApplyError, apply_pose, apply_shape_keys, new_clip_index
from .character import CharacterError, character_meshes, export_character, selected_armature
from .drawing import DrawingError, rasterise_layer
from .glb import Glb, GlbError
from .previous import Previous
from .raster import write_png
from .run import DrawoverRunError, find_drawover, run_drawover
from .shot import MARKER, Layout, ShotError, camera_at, scene_fps, write_shot

#: What the operators turn into one-line reports instead of tracebacks.
USER_ERRORS = (CharacterError, ShotError, DrawingError, DrawoverRunError, ApplyError, GlbError, OSError)
#: Name of the camera background image the lines are loaded into.
LINES_IMAGE = "drawover lines"


def layout_of(context: bpy.types.Context) -> Layout:
    """The scene's work folder: the panel's setting (relative to the .blend), or a temporary folder when unsaved."""
    folder = context.scene.drawover.folder
    if folder.startswith("//") and not bpy.data.filepath:
        return Layout(Path(tempfile.gettempdir()) / f"drawover_{bpy.path.clean_name(context.scene.name)}")
    return Layout(Path(bpy.path.abspath(folder)).resolve())


def _executable(context: bpy.types.Context) -> str:
    addon = context.preferences.addons.get(__package__)
    return find_drawover(addon.preferences.drawover_path if addon is not None else "")


class DRAWOVER_OT_frame_to_draw_over(bpy.types.Operator):
    """Render the character's lines from the scene camera at this frame and show them in the camera's background"""

    bl_idname = "drawover.frame_to_draw_over"
    bl_label = "Frame to Draw Over"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        scene = context.scene
        frame = scene.frame_current
        try:
            exe = _executable(context)
            arm = selected_armature(context)
            layout = layout_of(context)
            ch = export_character(context, arm, layout.character)
            write_shot(scene, layout, ch, examples=False, before=0, after=0, pose_auto=False, anchors_auto=False)
            k = frame - ch.frame_offset
            if not 0 <= k < ch.n_frames:
                last = ch.frame_offset + ch.n_frames - 1
                raise ShotError(f"frame {frame} is outside the action's frames {ch.frame_offset}..{last}; go to one")
            out = layout.draw_over(frame)
            out.parent.mkdir(parents=True, exist_ok=True)
            run_drawover(exe, ["render", str(layout.draw_over_shot), "--frame", str(k), "--lines-only", "--out",
                               str(out)], layout.folder)  # fmt: skip
        except USER_ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        cam = scene.camera.data
        image = bpy.data.images.get(LINES_IMAGE)
        if image is None:
            image = bpy.data.images.load(str(out))
            image.name = LINES_IMAGE
        else:
            image.filepath = str(out)
            image.reload()
        bg = next((b for b in cam.background_images if b.image == image), None) or cam.background_images.new()
        bg.image = image
        bg.frame_method = "FIT"
        bg.display_depth = "FRONT"
        bg.alpha = 0.5
        cam.show_background_images = True
        self.report({"INFO"}, f"lines of frame {frame} in {cam.name!r}'s background ({out})")
        return {"FINISHED"}


class DRAWOVER_OT_drawing(bpy.types.Operator):
    """Rasterise the chosen Grease Pencil layer at this frame as the frame's drawing, and mark the frame"""

    bl_idname = "drawover.drawing"
    bl_label = "The Drawing"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        scene = context.scene
        frame = scene.frame_current
        settings = scene.drawover
        try:
            camera = camera_at(scene, frame)
            rgba = rasterise_layer(settings.grease_pencil, settings.layer, frame, camera)
            path = layout_of(context).drawing(frame)
            write_png(path, rgba)
        except USER_ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        if not any(m.frame == frame and m.name.startswith(MARKER) for m in scene.timeline_markers):
            scene.timeline_markers.new(MARKER, frame=frame)
        inked = int((rgba[..., 3] > 0).sum())
        self.report({"INFO"}, f"drawing of frame {frame}: {path} ({rgba.shape[1]}x{rgba.shape[0]}, {inked} inked px)")
        return {"FINISHED"}


def _settle_names(anim_datas) -> list[str]:
    """Give the new actions their plain names (``walk_drawover``, not ``walk_drawover.001``) once the previous
    result's actions are gone; returns the names."""
    names = []
    for ad in anim_datas:
        action = ad.action if ad is not None else None
        if action is None:
            continue
        base, dot, n = action.name.rpartition(".")
        if dot and n.isdigit() and action.get(GENERATED) and base not in bpy.data.actions:
            action.name = base
        names.append(action.name)
    return names


def _apply_result(scene, arm, meshes, layout: Layout, ch, shot: dict) -> tuple[dict[str, list[str]], float]:
    """Key drawover's ``stylized`` clip onto ``arm`` and its drawings onto ``meshes``.

    Returns each mesh's new shape keys and the largest spread between split copies of one vertex.
    """
    character, stylized = Glb(layout.character), Glb(layout.result / "stylized.glb")
    clip = new_clip_index(character, stylized)
    first, last = shot["frames"]
    keys = np.arange(last - first + 1)  # key k of the clip is the shot's frame first + k
    times = keys / scene_fps(scene)
    frames = (keys + first + ch.frame_offset).astype(np.float64)
    apply_pose(arm, stylized, clip, times, frames)
    made, spread = {}, 0.0
    for ob in meshes:
        made[ob.name], s = apply_shape_keys(ob, character, stylized, clip, times, frames)
        spread = max(spread, s)
    return made, spread


class DRAWOVER_OT_stylize(bpy.types.Operator):
    """Stylize the armature's action with the marked drawings; key the result onto the armature and its meshes"""

    bl_idname = "drawover.stylize"
    bl_label = "Stylize"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        scene = context.scene
        settings = scene.drawover
        try:
            exe = _executable(context)
            arm = selected_armature(context)
            meshes = character_meshes(arm)
            layout = layout_of(context)
        except USER_ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        previous = Previous(arm, meshes)  # a second Stylize replaces the first, from the user's own action
        wm = context.window_manager
        wm.progress_begin(0, 3)  # Blender waits for drawover; the cursor and the progress say so
        try:
            ch = export_character(context, arm, layout.character)
            shot = write_shot(scene, layout, ch, examples=True, before=settings.before, after=settings.after,
                              pose_auto=settings.pose == "AUTO", anchors_auto=settings.anchors == "AUTO")  # fmt: skip
            wm.progress_update(1)
            args = ["stylize", str(layout.shot), "--out", str(layout.result), "--no-progress"]
            if not settings.render_preview:
                args.append("--no-render")
            run_drawover(exe, args, layout.folder)
            wm.progress_update(2)
            made, spread = _apply_result(scene, arm, meshes, layout, ch, shot)
        except Exception as e:  # a bug too: the objects are left as they were before, then it is reported
            Previous(arm, meshes).discard()  # whatever this run put on before it failed
            previous.restore()  # and the earlier result back, as it was
            if not isinstance(e, USER_ERRORS):
                raise
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        finally:
            wm.progress_end()
        previous.discard()
        action = _settle_names([arm.animation_data] + [o.data.shape_keys.animation_data for o in meshes
                                                       if o.data.shape_keys])[0]  # fmt: skip
        n = sum(len(v) for v in made.values())
        self.report({"INFO"}, f"stylized: action {action!r} on {arm.name!r}, {n} shape key(s); {layout.result}")
        constrained = [pb.name for pb in arm.pose.bones if any(c.enabled and c.influence > 0 for c in pb.constraints)]
        if constrained:  # the exporter baked their effect into the clip; left on, they would act twice
            names = ", ".join(constrained[:4]) + (", …" if len(constrained) > 4 else "")
            self.report({"WARNING"}, f"bones with constraints ({names}): the new action keys "
                        "the constrained pose; mute the constraints to play it as drawover computed it")  # fmt: skip
        if spread > 1e-4:  # split copies of one vertex that drawover moved apart (a seam the drawing tore)
            self.report({"WARNING"}, f"copies of a vertex split at a seam differed by up to {spread:.2g}; averaged")
        return {"FINISHED"}


CLASSES = (DRAWOVER_OT_frame_to_draw_over, DRAWOVER_OT_drawing, DRAWOVER_OT_stylize)
