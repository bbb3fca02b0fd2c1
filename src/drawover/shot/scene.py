"""A shot opened for work: its character and clip loaded, checked together, and its camera resolved."""

from __future__ import annotations

from pathlib import Path

from drawover.errors import BadFileError, BadShotError
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.shot.messages import relative_path, shot_error, suggest
from drawover.shot.model import Shot
from drawover.shot.reader import load_shot
from drawover.shot.validate import find_gltf_camera, validate_shot
from drawover.view.camera import Camera, look_at_camera, orthographic

MAX_NODE_POSES = 2**23
"""The most node poses (frames x skeleton nodes) a shot's clip is sampled into: 8.4M, about 700 MiB."""

__all__ = ["MAX_NODE_POSES", "open_shot", "resolve_camera", "shot_character", "shot_clip"]


def shot_clip(shot: Shot, character: Character) -> Clip:
    """The shot's clip of ``character``, sampled at the shot's fps.

    Raises
    ------
    BadShotError
        Naming ``character.clip`` if the clip does not exist.
    """
    names = list(character.clip_names)
    if not names:
        raise shot_error(
            shot.path,
            "character.clip",
            f"{character.source_label} has no animation",
            "give a character file that has a clip",
            shot.clip,
        )
    if isinstance(shot.clip, int):
        if shot.clip >= len(names):
            raise shot_error(
                shot.path,
                "character.clip",
                f"is past the last clip of {character.source_label}",
                f"give an index 0..{len(names) - 1} or a name from {names}",
                shot.clip,
            )
        index = shot.clip
    else:
        if shot.clip not in names:
            hint = suggest(shot.clip, names)
            raise shot_error(
                shot.path,
                "character.clip",
                f"is not a clip of {character.source_label}" + (f" ({hint})" if hint else ""),
                f"choose one of {names}",
                shot.clip,
            )
        index = names.index(shot.clip)
    seconds, n_nodes = character.animations[index].duration, character.skeleton.n_nodes
    n_frames = int(seconds * shot.fps) + 1
    if n_frames * n_nodes > MAX_NODE_POSES:  # the clip is sampled whole, every node each frame
        raise shot_error(shot.path, "fps", f"samples clip {names[index]!r} ({seconds:.1f} s, {n_nodes} nodes) into "
                         f"{n_frames:,} frames, more than drawover holds",
                         "use the shot's own frame rate (e.g. 24 or 30) or a shorter clip", shot.fps)  # fmt: skip
    return character.clip(index, shot.fps)


def _must_exist(shot: Shot, where: str, p: Path) -> None:
    if not p.exists():
        raise shot_error(shot.path, where, f"file not found (looked for {p})",
                         "check the path; it is relative to the shot file's folder",
                         relative_path(p, shot.path.parent))  # fmt: skip


def shot_character(shot: Shot) -> Character:
    """The shot's character: its file loaded, and playing the shot's motion when it names one.

    With ``character.motion`` the motion is retargeted onto the character's skeleton at the shot's fps
    (:func:`drawover.io.motion.retarget_motion`, joints mapped by name and by the tree, ``character.map``
    overriding): the character keeps its skin and gets one clip, the motion's.

    Raises
    ------
    BadShotError
        For a missing file, or a motion that cannot drive the character (naming ``character.motion``).
    BadFileError
        For a character file that exists but cannot be read.
    """
    from drawover.io.load import load_character

    _must_exist(shot, "character.path", shot.character_path)
    character = load_character(shot.character_path)
    if shot.motion_path is None:
        return character
    from drawover.io.motion import retarget_motion

    _must_exist(shot, "character.motion", shot.motion_path)
    if shot.joint_map_path is not None:
        _must_exist(shot, "character.map", shot.joint_map_path)
    try:
        return retarget_motion(character, shot.motion_path, joint_map=shot.joint_map_path, fps=shot.fps)
    except (BadShotError, BadFileError) as e:
        raise BadShotError(f"{shot.path}: character.motion: {e}") from None


def open_shot(path: str | Path, check_drawings: bool = True) -> tuple[Shot, Character, Clip]:
    """Load a shot, its character and clip, and validate them together.

    Returns
    -------
    shot : Shot
    character : Character
    clip : Clip
        Sampled at the shot's fps.

    Raises
    ------
    BadShotError
        For any problem with the shot, including a missing character file.
    BadFileError
        For a character file that exists but cannot be read.
    """
    shot = load_shot(path)
    character = shot_character(shot)
    clip = shot_clip(shot, character)
    validate_shot(shot, character, clip, check_drawings=check_drawings)
    return shot, character, clip


def resolve_camera(shot: Shot, character: Character, clip: Clip) -> Camera:
    """The :class:`~drawover.view.camera.Camera` the shot describes.

    ``auto`` frames the shot's frames (``shot.frames``) of the clip, not the whole clip, so a short
    shot cut from a long take is framed tightly. A glTF camera is placed at clip frame 0.
    """
    spec = shot.camera
    if spec.kind == "perspective":
        return look_at_camera(spec.eye, spec.target, spec.up, spec.yfov_deg, spec.width, spec.height)
    if spec.kind == "orthographic":
        from drawover.geometry.transforms import look_at

        return orthographic(look_at(spec.eye, spec.target, spec.up), spec.width, spec.height, spec.ymag)
    from drawover.view.sequence import clip_camera

    if spec.kind == "gltf":
        index = find_gltf_camera(shot, character)
        name = character.cameras[index].name
        # clip_camera matches names and indices; pass the name unless another camera has it too
        ref = name if [c.name for c in character.cameras].count(name) == 1 else str(index)
        return clip_camera(character, clip, ref, spec.width, spec.height)
    a, b = shot.frames
    if not 0 <= a <= b < clip.n_frames:
        raise shot_error(
            shot.path,
            "frames",
            f"is outside the clip's frames 0..{clip.n_frames - 1}",
            "use a range inside the clip",
            list(shot.frames),
        )
    return clip_camera(character, clip, "auto", spec.width, spec.height, frames=shot.frame_indices)
