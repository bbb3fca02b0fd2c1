"""The Blender side of the add-on's tests, run as ``python blender_session.py STEP JSON_ARGS`` with ``bpy``.

It runs in its own process (bpy keeps global state and brings its own build of Blender), with an isolated
user config folder so the extension is installed from the zip as a user would, without touching theirs.

Steps:
``setup``   factory scene, install + enable the zip, import CesiumMan, add a camera, run *Frame to draw over*,
            write Blender's own projection of the mesh through the camera, save the .blend.
``draw``    open the .blend, make Grease Pencil strokes from the given world points, run *The Drawing* and
            *Stylize*, then write the evaluated mesh (world, +Y up, per Blender vertex) at every shot frame,
            and the same at te with the shape keys muted and with the user's own action back (controls).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector


def report(result) -> None:
    if "FINISHED" not in result:
        raise SystemExit(f"operator did not finish: {result}")


def enable_addon(args: dict) -> None:
    report(bpy.ops.extensions.package_install_files(filepath=args["zip"], repo="user_default", enable_on_install=True))
    addon = bpy.context.preferences.addons["bl_ext.user_default.drawover"]
    addon.preferences.drawover_path = args["drawover"]


def evaluated_world_yup(ob: bpy.types.Object) -> np.ndarray:
    dg = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(dg)
    m = ev.to_mesh()
    co = np.empty(len(m.vertices) * 3, np.float32)
    m.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    M = np.array(ob.matrix_world)
    w = co.reshape(-1, 3).astype(np.float64) @ M[:3, :3].T + M[:3, 3]
    return np.stack([w[:, 0], w[:, 2], -w[:, 1]], axis=1)


def setup(args: dict) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    enable_addon(args)
    bpy.ops.import_scene.gltf(filepath=args["character"], bone_heuristic=args.get("bone_heuristic", "BLENDER"))
    scene = bpy.context.scene
    if args.get("weld"):  # one Blender vertex per position: the exporter splits them again at UV seams
        import bmesh

        mesh = next(o for o in scene.objects if o.type == "MESH")
        bm = bmesh.new()
        bm.from_mesh(mesh.data)
        bmesh.ops.remove_doubles(bm, verts=bm.verts, dist=1e-6)
        bm.to_mesh(mesh.data)
        bm.free()
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start, scene.frame_end = args["frame_start"], args["frame_end"]
    scene.render.resolution_x, scene.render.resolution_y = args["size"]
    scene.render.resolution_percentage = 100
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = Vector(args["eye_blender"])
    cam.rotation_euler = (Vector(args["target_blender"]) - cam.location).to_track_quat("-Z", "Y").to_euler()
    cam.data.lens = args["lens_mm"]
    scene.camera = cam
    arm = next(o for o in scene.objects if o.type == "ARMATURE")
    if args.get("move_armature"):  # a rig placed in the set: moved, turned and scaled (its mesh follows)
        arm.location += Vector((0.3, -0.2, 0.05))
        arm.rotation_euler.z += 0.4
        arm.scale *= 1.1
    bpy.context.view_layer.objects.active = arm
    arm.select_set(True)
    scene.drawover.folder = args["work"]
    scene.frame_set(args["te"])
    t0 = time.perf_counter()
    report(bpy.ops.drawover.frame_to_draw_over())
    Path(args["blend"]).with_suffix(".json").write_text(json.dumps({"seconds": time.perf_counter() - t0}))
    # Blender's own projection of the posed mesh through the scene camera, for the camera conversion's check
    from bl_ext.user_default.drawover.shot import camera_at
    from bpy_extras.object_utils import world_to_camera_view

    mesh = next(o for o in scene.objects if o.type == "MESH")
    world = evaluated_world_yup(mesh)[::7]
    blender_world = [Vector((p[0], -p[2], p[1])) for p in world]
    checks = []
    for kind, fit, size in args["camera_variants"]:  # the test's camera, then other kinds, fits and shapes
        cam.data.type, cam.data.sensor_fit = kind, fit
        cam.data.ortho_scale = 2.5
        scene.render.resolution_x, scene.render.resolution_y = size
        ndc = np.array([world_to_camera_view(scene, cam, p) for p in blender_world])
        px = np.stack([ndc[:, 0] * size[0], (1 - ndc[:, 1]) * size[1]], axis=1)
        checks.append({"camera": camera_at(scene, args["te"]), "px": px.tolist()})
    cam.data.type, cam.data.sensor_fit = "PERSP", "AUTO"
    scene.render.resolution_x, scene.render.resolution_y = args["size"]
    Path(args["camera_check"]).write_text(json.dumps({"world": world.tolist(), "checks": checks}))
    bpy.ops.wm.save_as_mainfile(filepath=args["blend"])


def draw(args: dict) -> None:
    bpy.ops.wm.open_mainfile(filepath=args["blend"])
    enable_addon(args)  # preferences live in the user config, which each process starts afresh
    scene = bpy.context.scene
    errors = {}  # what a user sees when a step is missing: the operator's one-line error, nothing changed
    scene.frame_set(args["te"])
    ops = (("stylize_before_drawing", bpy.ops.drawover.stylize), ("drawing_without_gp", bpy.ops.drawover.drawing))
    for name, op in ops:
        try:
            errors[name] = str(op())
        except RuntimeError as e:
            errors[name] = str(e)
    addon = bpy.context.preferences.addons["bl_ext.user_default.drawover"]
    addon.preferences.drawover_path = args["work"] + "/no/drawover"
    try:
        errors["wrong_drawover_path"] = str(bpy.ops.drawover.frame_to_draw_over())
    except RuntimeError as e:
        errors["wrong_drawover_path"] = str(e)
    addon.preferences.drawover_path = args["drawover"]
    scene.frame_set(500)
    try:
        errors["frame_outside"] = str(bpy.ops.drawover.frame_to_draw_over())
    except RuntimeError as e:
        errors["frame_outside"] = str(e)
    scene.frame_set(args["te"])
    errors["actions_after_errors"] = len(bpy.data.actions)
    gp = bpy.data.grease_pencils.new("Ink")
    ob = bpy.data.objects.new("Ink", gp)
    scene.collection.objects.link(ob)
    layer = gp.layers.new("drawing")
    s = scene.drawover
    s.grease_pencil, s.layer = ob, "drawing"
    s.before, s.after, s.pose, s.anchors = args["before"], args["after"], args["pose"], args["anchors"]
    for frame in [*args.get("more_drawings", []), args["te"]]:  # a keyframe of strokes per drawing
        drawing = layer.frames.new(frame).drawing
        strokes = np.load(Path(args["strokes"]).with_name(f"strokes_{frame}.npy"))  # (S, P, 4): x, y, z, radius
        drawing.add_strokes([strokes.shape[1]] * len(strokes))
        drawing.attributes["position"].data.foreach_set("vector", strokes[..., :3].astype(np.float32).ravel())
        radius = drawing.attributes.new("radius", "FLOAT", "POINT")
        radius.data.foreach_set("value", strokes[..., 3].astype(np.float32).ravel())
        if frame != args["te"]:
            scene.frame_set(frame)
            report(bpy.ops.drawover.drawing())
    scene.frame_set(args["te"])
    t0 = time.perf_counter()
    report(bpy.ops.drawover.drawing())
    errors["seconds_drawing"] = time.perf_counter() - t0
    arm = next(o for o in scene.objects if o.type == "ARMATURE")
    for o in scene.objects:  # as after drawing: the Grease Pencil object active, the armature found alone
        o.select_set(o == ob)
    bpy.context.view_layer.objects.active = ob
    t0 = time.perf_counter()
    report(bpy.ops.drawover.stylize())
    errors["seconds_stylize"] = time.perf_counter() - t0
    if args.get("twice"):  # a second Stylize replaces the first instead of stacking
        report(bpy.ops.drawover.stylize())
    # A Stylize that fails (a marked frame without its drawing) leaves the result it found, exactly.
    meshes = sorted((o for o in scene.objects if o.type == "MESH"), key=lambda o: o.name)
    scene.frame_set(args["te"])
    kept = {o.name: evaluated_world_yup(o) for o in meshes}
    state = (arm.animation_data.action.name, [[kb.name for kb in o.data.shape_keys.key_blocks] for o in meshes
                                              if o.data.shape_keys])  # fmt: skip
    marker = scene.timeline_markers.new("drawover", frame=args["te"] + 5)
    try:
        errors["failed_stylize"] = str(bpy.ops.drawover.stylize())
    except RuntimeError as e:
        errors["failed_stylize"] = str(e)
    scene.timeline_markers.remove(marker)
    scene.frame_set(args["te"])
    errors["failed_stylize_moved"] = max(float(np.abs(evaluated_world_yup(o) - kept[o.name]).max()) for o in meshes)
    errors["failed_stylize_kept_state"] = state == (
        arm.animation_data.action.name,
        [[kb.name for kb in o.data.shape_keys.key_blocks] for o in meshes if o.data.shape_keys],
    )

    def evaluated() -> dict[str, np.ndarray]:
        return {o.name: evaluated_world_yup(o) for o in meshes}

    frames = list(range(args["frame_start"], args["frame_end"] + 1))
    out = []
    for f in frames:
        scene.frame_set(f)
        out.append(evaluated())
    key_blocks = [kb for o in meshes if o.data.shape_keys for kb in o.data.shape_keys.key_blocks]
    made = [kb for kb in key_blocks if kb.name.startswith("drawover_")]
    scene.frame_set(args["te"])
    weights = {kb.name: kb.value for kb in made}
    for kb in made:
        kb.mute = True
    muted = evaluated()
    for kb in made:
        kb.mute = False
    action = arm.animation_data.action
    source = bpy.data.actions[arm["drawover_source_action"]]
    arm.animation_data.action = source
    arm.animation_data.action_slot = source.slots[0]
    scene.frame_set(args["te"])
    original_action = evaluated()
    arrays = {"frames": np.array(frames)}
    for o in meshes:
        arrays[f"verts/{o.name}"] = np.stack([fr[o.name] for fr in out])
        arrays[f"muted/{o.name}"] = muted[o.name]
        arrays[f"original_action/{o.name}"] = original_action[o.name]
    np.savez(args["result"], **arrays)
    key_curves = {}  # each mesh's shape-key action: its F-curves' paths (the user's kept, the drawings' added)
    for o in meshes:
        ad = o.data.shape_keys.animation_data if o.data.shape_keys else None
        if ad is not None and ad.action is not None:
            bags = [st.channelbag(ad.action_slot) for la in ad.action.layers for st in la.strips]
            key_curves[o.name] = sorted(fc.data_path for bag in bags if bag for fc in bag.fcurves)
    first_keys = next(o.data.shape_keys.key_blocks for o in meshes if o.data.shape_keys)
    Path(args["result"]).with_suffix(".json").write_text(
        json.dumps({"shape_keys": sorted({kb.name for kb in made}), "weights_at_te": weights, "action": action.name,
                    "meshes": [o.name for o in meshes], "n_actions": len(bpy.data.actions),
                    "keys": [k.name for k in first_keys], "errors": errors,
                    "key_curves": key_curves})  # fmt: skip
    )


if __name__ == "__main__":
    {"setup": setup, "draw": draw}[sys.argv[1]](json.loads(sys.argv[2]))
