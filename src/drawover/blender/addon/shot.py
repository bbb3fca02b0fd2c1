"""The shot file for the scene: the exported character, the scene camera, the frame range and the marked drawings."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from .camera import CameraError, shot_camera
from .character import ExportedCharacter
from .user_edits import keep_user_edits, previous_examples

#: Timeline markers whose name starts with this mark the frames that have a drawing.
MARKER = "drawover"


class ShotError(Exception):
    """The scene cannot be written as a shot; the message names the frame or setting to fix."""


@dataclass(frozen=True)
class Layout:
    """Where the add-on keeps a scene's files, inside its work folder."""

    folder: Path

    @property
    def character(self) -> Path:
        return self.folder / "character.glb"

    @property
    def shot(self) -> Path:
        return self.folder / "shot.json"

    @property
    def result(self) -> Path:
        return self.folder / "result"

    def drawing(self, frame: int) -> Path:
        """The drawing of scene frame ``frame``."""
        return self.folder / "drawings" / f"f{frame:04d}.png"

    def draw_over(self, frame: int) -> Path:
        """The lines to draw over at scene frame ``frame``."""
        return self.folder / "draw_over" / f"f{frame:04d}.png"

    @property
    def draw_over_shot(self) -> Path:
        """The example-less shot the lines are rendered from (``shot.json``, the user's to edit, is left alone)."""
        return self.folder / "draw_over" / "shot.json"


def scene_fps(scene: bpy.types.Scene) -> float:
    return scene.render.fps / scene.render.fps_base


def render_size(scene: bpy.types.Scene) -> tuple[int, int]:
    r = scene.render
    return max(1, round(r.resolution_x * r.resolution_percentage / 100)), max(
        1, round(r.resolution_y * r.resolution_percentage / 100)
    )


def camera_at(scene: bpy.types.Scene, frame: int) -> dict:
    """The scene camera at scene frame ``frame`` as a shot camera (``ShotError`` without a usable camera)."""
    cam = scene.camera
    if cam is None or cam.type != "CAMERA":
        raise ShotError("the scene has no camera; add one and make it the scene camera (Scene Properties › Camera)")
    if scene.frame_current != frame:
        scene.frame_set(frame)
    w, h = render_size(scene)
    d = cam.data
    try:
        return shot_camera(
            np.array(cam.matrix_world),
            kind=d.type,
            lens_mm=d.lens,
            sensor_width_mm=d.sensor_width,
            sensor_height_mm=d.sensor_height,
            sensor_fit=d.sensor_fit,
            ortho_scale=d.ortho_scale,
            shift=(d.shift_x, d.shift_y),
            width=w,
            height=h,
            pixel_aspect=scene.render.pixel_aspect_x / scene.render.pixel_aspect_y,
        )
    except CameraError as e:
        raise ShotError(f"camera {cam.name!r}: {e}") from None


def _same_camera(a: dict, b: dict) -> bool:
    keys = ("eye", "target", "up")
    if a.keys() != b.keys() or (a["width"], a["height"]) != (b["width"], b["height"]):
        return False
    lens = "yfov_deg" if "yfov_deg" in a else "ymag"
    return bool(np.allclose(np.r_[tuple(a[k] for k in keys)], np.r_[tuple(b[k] for k in keys)], atol=1e-6)) and bool(
        np.isclose(a[lens], b[lens], rtol=1e-6)
    )


def marked_frames(scene: bpy.types.Scene) -> list[int]:
    """Scene frames with a ``drawover`` timeline marker, sorted, each once."""
    return sorted({m.frame for m in scene.timeline_markers if m.name.startswith(MARKER)})


def shot_frames(scene: bpy.types.Scene, character: ExportedCharacter) -> tuple[int, int]:
    """The shot's ``[first, last]`` in drawover's frames: the scene's frame range within the clip."""
    first = max(scene.frame_start - character.frame_offset, 0)
    last = min(scene.frame_end - character.frame_offset, character.n_frames - 1)
    if first > last:
        raise ShotError(
            f"the scene's frames {scene.frame_start}..{scene.frame_end} miss the action's frames "
            f"{character.frame_offset}..{character.frame_offset + character.n_frames - 1}; set the frame range"
        )
    return first, last


def write_shot(
    scene: bpy.types.Scene,
    layout: Layout,
    character: ExportedCharacter,
    *,
    examples: bool,
    before: int,
    after: int,
    pose_auto: bool,
    anchors_auto: bool,
) -> dict:
    """Write the shot (atomically): ``shot.json``, or with ``examples=False`` the shot that only renders frames
    to draw over (:attr:`Layout.draw_over_shot`). Returns it.

    With ``examples``, every marked frame becomes an example with its drawing; the camera must not move
    between them (a shot has one camera).
    """
    first, last = shot_frames(scene, character)
    here = scene.frame_current
    camera = camera_at(scene, here)
    path = layout.shot if examples else layout.draw_over_shot
    shot = {
        "format": "drawover.shot/1",
        "character": {"path": Path(os.path.relpath(character.path, path.parent)).as_posix(), "clip": character.clip},
        "fps": scene_fps(scene),
        "frames": [first, last],
        "camera": camera,
        "examples": [],
    }
    if examples:
        frames = marked_frames(scene)
        if not frames:
            raise ShotError("no frame has a drawing yet: draw at a frame and run 'The Drawing' there")
        for f in frames:
            k = f - character.frame_offset
            if not first <= k <= last:
                raise ShotError(f"the drawing at frame {f} lies outside the scene's frame range; widen it")
            if not layout.drawing(f).is_file():
                raise ShotError(f"frame {f} is marked but has no drawing; run 'The Drawing' there or delete the marker")
            if not _same_camera(camera_at(scene, f), camera):
                raise ShotError(
                    f"the camera moves or zooms between frame {here} and frame {f}; a shot has one camera: "
                    "keep it still over the drawings"
                )
            ex = {"frame": k, "drawing": layout.drawing(f).relative_to(layout.folder).as_posix(), "before": before,
                  "after": after}  # fmt: skip
            if pose_auto:
                ex["pose"] = "auto"
            if anchors_auto:
                ex["anchors"] = "auto"
            shot["examples"].append(ex)
        if scene.frame_current != here:
            scene.frame_set(here)
        keep_user_edits(shot["examples"], previous_examples(path))  # anchors placed in drawover edit stay
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(shot, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)
    return shot
