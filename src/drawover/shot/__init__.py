"""The shot: what the animator asks for (model), its file (reader, writer), its checks and its scene.

The layers: :mod:`~drawover.shot.model` (frozen dataclasses, no I/O) is what the stages use;
:mod:`~drawover.shot.reader` and :mod:`~drawover.shot.writer` are the ``drawover.shot/1`` JSON file;
:mod:`~drawover.shot.validate` checks a shot against its character; :mod:`~drawover.shot.scene` opens a
shot with its character and clip and resolves its camera.
"""

from drawover.shot.model import FORMAT, Anchor, CameraSpec, Example, JointOffset, PoseEdit, RenderOptions, Shot
from drawover.shot.reader import load_shot, shot_from_dict
from drawover.shot.scene import open_shot, resolve_camera, shot_character, shot_clip
from drawover.shot.validate import validate_shot
from drawover.shot.writer import pose_to_dict, save_shot, shot_to_dict, shot_to_json

__all__ = [
    "FORMAT",
    "Anchor",
    "CameraSpec",
    "Example",
    "JointOffset",
    "PoseEdit",
    "RenderOptions",
    "Shot",
    "load_shot",
    "open_shot",
    "pose_to_dict",
    "resolve_camera",
    "save_shot",
    "shot_character",
    "shot_clip",
    "shot_from_dict",
    "shot_to_dict",
    "shot_to_json",
    "validate_shot",
]
