"""The Blender add-on, headless with ``bpy`` (5.0.1 from the package index): install the zip, draw, stylize, check.

Blender runs in child processes (``blender_session.py``); this process builds the drawing with drawover's own
line renderer and judges the results with drawover's own reader and skinning:

- *Frame to draw over* writes the lines of the scene camera's view;
- *The Drawing* of Grease Pencil strokes placed (by script) along drawover's lines of another frame lands
  on the same pixels as drawover's rasteriser draws those lines (an independent check of the camera
  conversion, the projection and the rasteriser);
- after *Stylize* (two drawings, run twice, then once more failing), the user's own mesh evaluated by
  Blender (new action + shape keys) equals the ``stylized`` clip of drawover's ``stylized.glb`` played by
  drawover, at every frame of the shot, to 1e-5 of the character's height; with the shape keys muted, or
  with the user's action back, it does not. RobotExpressive does the same with rigid bone-parented parts.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("bpy") is None, reason="bpy is not installed (pip install '.[blender]', Python 3.11)"
)

SESSION = Path(__file__).with_name("blender_session.py")
DRAWOVER = Path(sys.executable).with_name("drawover")
TE, FIRST, LAST = 20, 4, 40  # scene frames: the drawing's, and the scene's range
SIZE = (480, 360)
RADIUS_PX = 1.3


def blender(step: str, args: dict, home: Path) -> None:
    env = dict(os.environ)
    user = home / "blender_user"  # a fresh Blender user folder: the extension installs there, not in the user's
    env.update(
        BLENDER_USER_RESOURCES=str(user),
        BLENDER_USER_CONFIG=str(user / "config"),
        BLENDER_USER_SCRIPTS=str(user / "scripts"),
        BLENDER_USER_EXTENSIONS=str(user / "extensions"),
    )
    done = subprocess.run([sys.executable, str(SESSION), step, json.dumps(args)], env=env, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, f"blender {step} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"


def gltf_to_blender(p: np.ndarray) -> np.ndarray:
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def unproject(camera: dict, xy: np.ndarray, depth: float) -> np.ndarray:
    """glTF world points at ``depth`` along the view through pixels ``xy`` (a plain pinhole, written here)."""
    eye, target, up = (np.array(camera[k], dtype=np.float64) for k in ("eye", "target", "up"))
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, fwd)
    f = camera["height"] / 2 / np.tan(np.radians(camera["yfov_deg"]) / 2)
    dx = (xy[..., 0] - camera["width"] / 2) / f
    dy = -(xy[..., 1] - camera["height"] / 2) / f
    return eye + depth * (fwd + dx[..., None] * right + dy[..., None] * true_up)


@pytest.fixture(scope="module")
def session(tmp_path_factory, assets):
    return run_session(tmp_path_factory.mktemp("blender"), assets / "CesiumMan" / "CesiumMan.glb")


@pytest.fixture(scope="module")
def robot(tmp_path_factory, assets):
    """RobotExpressive as Blender imports it: 15 mesh objects, 13 of them rigid parts parented to bones (some
    named like their bone, one with its own shape keys), bones that deform nothing, several primitives."""
    view = {"eye_blender": [5.0, 14.9, 8.0], "target_blender": [0.0, 0.0, 2.3], "size": [320, 240]}
    return run_session(tmp_path_factory.mktemp("robot"), assets / "RobotExpressive" / "RobotExpressive.glb",
                       frame_start=10, frame_end=30, camera_variants=[], pose="NONE", twice=False, weld=False,
                       move_armature=False, more_drawings=[],
                       bone_heuristic="TEMPERANCE",  # Blender's default misplaces the rigid parts
                       **view)  # fmt: skip


def run_session(home: Path, character_path: Path, **overrides) -> dict:
    """Both Blender steps around the drawing made here; ``overrides`` change the session's arguments."""
    from drawover.blender.build import build_zip
    from drawover.demo.drawing import wobble
    from drawover.rig.skinning import pose_clip
    from drawover.shot import open_shot, resolve_camera
    from drawover.view.render import RenderStyle, render_buffers

    work = home / "work"
    args = {
        "zip": str(build_zip(home / "dist")),
        "drawover": str(DRAWOVER),
        "character": str(character_path),
        "frame_start": FIRST,
        "frame_end": LAST,
        "size": list(SIZE),
        "eye_blender": [0.9, 2.9, 1.3],
        "target_blender": [0.0, 0.0, 0.75],
        "lens_mm": 45.0,
        "work": str(work),
        "te": TE,
        "blend": str(home / "scene.blend"),
        "strokes": str(home / "strokes.npy"),
        "result": str(home / "result.npz"),
        "camera_check": str(home / "camera_check.json"),
        "camera_variants": [["PERSP", "AUTO", list(SIZE)], ["PERSP", "VERTICAL", [300, 400]],
                            ["PERSP", "HORIZONTAL", [300, 400]], ["ORTHO", "AUTO", [300, 400]],
                            ["ORTHO", "HORIZONTAL", list(SIZE)], ["ORTHO", "VERTICAL", list(SIZE)]],
        "before": 6,
        "after": 6,
        "pose": "AUTO",
        "anchors": "AUTO",
        "twice": True,
        "weld": True,  # a Blender-made mesh: one vertex per position, split by the exporter at UV seams
        "move_armature": True,  # and the rig not at the origin: moved, turned about Z, scaled
        "more_drawings": [32],  # a second drawing: a second shape key, its own weight curve
    } | overrides
    blender("setup", args, home)
    shot_json = json.loads((work / "draw_over" / "shot.json").read_text())
    shot, character, clip = open_shot(work / "draw_over" / "shot.json", check_drawings=False)
    camera = resolve_camera(shot, character, clip)
    offset = args["frame_start"] - shot_json["frames"][0]
    # Each drawing: drawover's lines of the pose 3 frames later, wobbled like a hand's, drawn at its frame.
    for frame in [args["te"], *args["more_drawings"]]:
        V = pose_clip(character, clip, [frame + 3 - offset])[0]
        lines = render_buffers(camera, V, character.mesh.faces, character.mesh.colors, RenderStyle(lines_only=True))
        seg = wobble(lines.lines.segments.reshape(-1, 2), 1.0, 60.0, seed=frame).reshape(-1, 2, 2)
        depth = float(np.linalg.norm(V.mean(0) - np.array(shot_json["camera"]["eye"])))
        f_px = args["size"][1] / 2 / np.tan(np.radians(shot_json["camera"]["yfov_deg"]) / 2)
        world = gltf_to_blender(unproject(shot_json["camera"], seg, depth))
        strokes = np.concatenate([world, np.full(world.shape[:2] + (1,), RADIUS_PX * depth / f_px)], axis=2)
        np.save(home / f"strokes_{frame}.npy", strokes)
        if frame == args["te"]:
            seg_te = seg
    blender("draw", args, home)
    return {"home": home, "work": work, "args": args, "shot": shot_json, "segments": seg_te, "offset": offset,
            "result": np.load(home / "result.npz"), "info": json.loads((home / "result.json").read_text())}  # fmt: skip


def test_frame_to_draw_over_is_drawovers_lines(session):
    from PIL import Image

    from drawover.rig.skinning import pose_clip
    from drawover.shot import open_shot, resolve_camera
    from drawover.view.render import RenderStyle, render_frame

    png = np.asarray(Image.open(session["work"] / "draw_over" / f"f{TE:04d}.png").convert("L"))
    assert png.shape == (SIZE[1], SIZE[0])
    shot, character, clip = open_shot(session["work"] / "draw_over" / "shot.json", check_drawings=False)
    V = pose_clip(character, clip, [TE - session["offset"]])[0]
    img = render_frame(resolve_camera(shot, character, clip), V, character.mesh.faces, character.mesh.colors,
                       RenderStyle(lines_only=True))  # fmt: skip
    ref = np.asarray(Image.fromarray(img).convert("L"))
    assert np.abs(png.astype(int) - ref.astype(int)).max() <= 1
    assert (png < 128).sum() > 500  # the character is in the picture, not off screen


def test_scene_camera_projects_as_blender_projects(session):
    from drawover.shot import open_shot, resolve_camera, shot_from_dict

    shot, character, clip = open_shot(session["work"] / "draw_over" / "shot.json", check_drawings=False)
    check = json.loads((session["home"] / "camera_check.json").read_text())
    world = np.array(check["world"])
    assert check["checks"][0]["camera"] == session["shot"]["camera"]  # the shot's camera is the first variant
    for c in check["checks"]:  # read through drawover's own shot reader, projected by drawover's camera
        d = json.loads((session["work"] / "draw_over" / "shot.json").read_text()) | {"camera": c["camera"]}
        camera = resolve_camera(shot_from_dict(d, session["work"] / "draw_over" / "shot.json"), character, clip)
        xy, _ = camera.project(world)
        err = np.abs(xy - np.array(c["px"])).max()
        assert err < 1e-3, (c["camera"], err)  # pixels: drawover sees what Blender's camera sees
        assert np.ptp(xy[:, 1]) > 50  # the character fills part of the frame
    wrong = np.array(check["checks"][1]["px"])  # control: another fit of the same camera lands elsewhere
    assert np.abs(wrong - np.array(check["checks"][2]["px"])).max() > 5


def test_drawing_lands_on_drawovers_raster_of_the_strokes(session):
    from PIL import Image

    from drawover.view.lines import draw_lines

    rgba = np.asarray(Image.open(session["work"] / "drawings" / f"f{TE:04d}.png"))
    assert rgba.shape == (SIZE[1], SIZE[0], 4)
    assert rgba[..., :3].max() == 0  # ink is black, the paper transparent
    ours = rgba[..., 3] > 127
    ref = draw_lines(session["segments"], (SIZE[1], SIZE[0]), 2 * RADIUS_PX) > 0.5
    iou = (ours & ref).sum() / (ours | ref).sum()
    assert iou > 0.8, iou
    shifted = np.roll(ref, 3, axis=1)  # control: three pixels off is visibly worse
    assert (ours & shifted).sum() / (ours | shifted).sum() < 0.5


def drawover_truth(session: dict) -> tuple[np.ndarray, list[tuple[str, np.ndarray]], float]:
    """drawover's playback of ``stylized``, and which Blender object and vertex each of its vertices is.

    Returns ``(T, V, 3)`` positions, ``[(object name, (n,) Blender vertex index)]`` in drawover's vertex order
    (glTF mesh, then node, then primitive), and the character's height at key 0.
    """
    import pygltflib

    from drawover.io.load import load_character
    from drawover.rig.skinning import pose_clip

    path = session["work"] / "result" / "stylized.glb"
    ch = load_character(path)
    P = pose_clip(ch, ch.clip("stylized", fps=24.0))
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()
    parts = []
    for m_i, mesh in enumerate(g.meshes):
        for node in (n for n in g.nodes if n.mesh == m_i):
            for prim in mesh.primitives:
                acc = g.accessors[prim.attributes._DRAWOVER_VERTEX]
                off = (g.bufferViews[acc.bufferView].byteOffset or 0) + (acc.byteOffset or 0)
                parts.append((node.name, np.round(np.frombuffer(blob, np.float32, acc.count, off)).astype(int)))
    assert sum(len(v) for _, v in parts) == P.shape[1]
    return P, parts, float(np.ptp(P[0][:, 1]))


def blender_positions(result, kind: str, parts: list[tuple[str, np.ndarray]]) -> np.ndarray:
    """Blender's evaluated positions (``kind``: verts, muted, original_action) in drawover's vertex order."""
    return np.concatenate([result[f"{kind}/{name}"][..., vid, :] for name, vid in parts], axis=-2)


def test_stylize_puts_drawovers_result_on_the_users_mesh(session):
    check_result(session, split=True)


def test_stylize_puts_the_result_on_rigid_parts_and_meshes_with_shape_keys(robot):
    check_result(robot, split=False)
    assert len({name for name, _ in drawover_truth(robot)[1]}) == 14  # every part but the loose Icosphere
    curves = robot["info"]["key_curves"]["Head"]  # the face's own animation plays on beside the drawing's
    assert 'key_blocks["drawover_f0020"].value' in curves and len(curves) > 1, curves


def check_result(session: dict, split: bool) -> None:
    P, parts, height = drawover_truth(session)
    res, first, args = session["result"], session["shot"]["frames"][0], session["args"]
    frames = list(range(args["frame_start"], args["frame_end"] + 1))
    assert len(P) == len(frames) and list(res["frames"]) == frames
    B = blender_positions(res, "verts", parts)
    n_blender = sum(res[f"verts/{name}"].shape[1] for name in {n for n, _ in parts})
    if split:
        assert P.shape[1] > n_blender  # the exporter did split vertices: the mapping merges copies
    err = np.abs(B - P).max(axis=(1, 2)) / height
    k_te = args["te"] - session["offset"] - first
    print(f"max error over the shot {err.max():.2e} of height; at te {err[k_te]:.2e}")
    assert err.max() < 1e-5, err.max()
    moved = np.abs(blender_positions(res, "muted", parts) - P[k_te]).max() / height
    assert moved > 1e-3, moved  # control: without its shape key the drawing's change is missing
    if args["pose"] == "AUTO":  # and the pose edit is the new action's
        other = np.abs(blender_positions(res, "original_action", parts) - P[k_te]).max() / height
        assert other > 1e-3, other


def test_stylize_twice_replaces_its_own_result(session):
    info, k = session["info"], TE - session["offset"]
    assert info["shape_keys"] == [f"drawover_f{k:04d}", f"drawover_f{k + 12:04d}"]  # one per drawing, not stacked
    assert info["weights_at_te"][f"drawover_f{k:04d}"] == pytest.approx(1.0, abs=1e-6)
    assert info["weights_at_te"][f"drawover_f{k + 12:04d}"] == pytest.approx(0.0, abs=1e-6)  # not yet easing in
    assert info["action"].endswith("_drawover")
    assert info["keys"][0] == "Basis"


def test_a_missing_step_is_one_line_and_changes_nothing(session):
    errors = session["info"]["errors"]
    assert "no frame has a drawing yet" in errors["stylize_before_drawing"]
    assert "choose the Grease Pencil object" in errors["drawing_without_gp"]
    assert "/no/drawover' does not exist; set its path in the add-on's preferences" in errors["wrong_drawover_path"]
    assert "frame 500 is outside the action's frames 0..48; go to one" in errors["frame_outside"]  # scene frames
    assert errors["actions_after_errors"] == 1  # only the imported action: nothing half-made was left
    assert f"frame {TE + 5} is marked but has no drawing" in errors["failed_stylize"]
    assert errors["failed_stylize_kept_state"] and errors["failed_stylize_moved"] == 0.0  # the result stays on
    # (and test_stylize_puts_drawovers_result_on_the_users_mesh checks that kept result against drawover's)


def test_the_shot_is_the_scenes(session):
    from drawover.shot import open_shot

    shot, character, clip = open_shot(session["work"] / "shot.json")  # drawover's own checks, drawings read
    args, offset = session["args"], session["offset"]
    assert shot.frames == (args["frame_start"] - offset, args["frame_end"] - offset)
    assert shot.fps == 24
    assert [ex.frame for ex in shot.examples] == [TE - offset, TE + 12 - offset]  # every marked frame
    assert all((ex.before, ex.after) == (6, 6) for ex in shot.examples)
    raw = json.loads((session["work"] / "shot.json").read_text())
    assert raw["examples"][0]["pose"] == "auto" and raw["examples"][0]["anchors"] == "auto"
    assert raw["camera"] == session["shot"]["camera"]  # the camera Frame to Draw Over used
    assert (session["work"] / "draw_over" / "shot.json").is_file()  # its own shot: shot.json is the user's
