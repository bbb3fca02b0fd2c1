"""A motion file played by a character: open the motion, map its joints, retarget, keep the character's skin.

This is the file-level face of :mod:`drawover.rig.retarget` (which works on skeletons and clips): it opens
BVH (or glTF) motions and ``--map`` JSON files, and returns an ordinary :class:`Character` that the
renderer, the stylizer and the glTF writers take unchanged.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from drawover.errors import BadFileError, BadShotError, file_error
from drawover.io.gltf_export import clip_to_animation
from drawover.io.load import load_character
from drawover.rig.character import Character
from drawover.rig.joint_map import JointMap, apply_overrides, build_joint_map
from drawover.rig.retarget import Retargeted, retarget_full

__all__ = ["MAX_MAP_BYTES", "motion_fps", "read_joint_map", "retarget_motion", "retarget_motion_full"]

MAX_MAP_BYTES = 1 << 20  # a joint map names a few dozen joints


def read_joint_map(path: str | Path) -> dict[str, str | None]:
    """The ``{"source joint": "target joint" or null}`` object of a ``--map`` JSON file.

    Raises
    ------
    BadFileError
        Missing, over 1 MiB, not JSON, or not an object of strings (or nulls).
    """
    path = Path(path)
    try:
        if path.stat().st_size > MAX_MAP_BYTES:
            raise file_error(path, "is over 1 MiB; a joint map is a small JSON object", "give the joint names only")
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise file_error(path, f"cannot read the joint map ({e.strerror or e})", "check the path") from None
    except UnicodeDecodeError:
        raise file_error(path, "is not UTF-8 text", 'write it as JSON: {"source joint": "target joint"}') from None
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        raise file_error(path, f"is not valid JSON ({e})", 'write {"source joint": "target joint", ...}') from None
    if not isinstance(data, dict) or not all(isinstance(v, (str, type(None))) for v in data.values()):
        raise file_error(path, "must be one JSON object of joint names", '{"source joint": "target joint" or null}')
    return data


def motion_fps(motion: Character) -> float:
    """The key rate of a motion's first clip (a BVH file's frame rate), 24 when it cannot tell."""
    if not motion.animations:
        return 24.0
    for ch in motion.animations[0].channels:
        if len(ch.times) > 1:
            dt = float(np.median(np.diff(ch.times)))
            if dt > 0:
                return float(min(1.0 / dt, 1000.0))
    return 24.0


def _open_motion(motion: str | Path | Character) -> Character:
    return motion if isinstance(motion, Character) else load_character(motion)


def retarget_motion_full(
    target: Character,
    motion: str | Path | Character,
    *,
    joint_map: str | Path | dict | None = None,
    clip_name: str | None = None,
    fps: float | None = None,
    plant_feet: bool = True,
) -> tuple[Character, Retargeted]:
    """Retarget a motion onto ``target``: the new character and what the retarget did.

    Parameters
    ----------
    target : Character
        The character that plays the motion (its skeleton and skin are kept).
    motion : str, pathlib.Path or Character
        A ``.bvh`` file (or a glTF whose first clip is the motion), or one already opened.
    joint_map : str, pathlib.Path or dict, optional
        Overrides of the automatic joint map: a JSON file or the dict it holds, ``{source: target or None}``.
    clip_name : str, optional
        Name of the new clip; default the motion's name (its file stem).
    fps : float, optional
        Frame rate the motion is sampled at; default its own key rate.
    plant_feet : bool
        Hold the feet still during the motion's foot contacts.

    Returns
    -------
    character : Character
        ``target`` with one animation, the retargeted clip (LINEAR keys at every frame, from t = 0).
        Its ``source`` stays the character's file, so exporters that patch that file keep its materials.
    result : Retargeted
        The clip, joint map, scale and the contacts found.

    Raises
    ------
    DrawoverError
        A motion or map file that cannot be read, a map naming a joint that does not exist (the message
        names the map file, the joint and close names), a skeleton without legs.
    """
    src = _open_motion(motion)
    label = str(src.source) if src.source is not None else src.name
    jm: JointMap = build_joint_map(src.skeleton, target.skeleton, label=label, target_label=target.source_label)
    if joint_map is not None:
        where = str(joint_map) if not isinstance(joint_map, dict) else "joint map"
        overrides = joint_map if isinstance(joint_map, dict) else read_joint_map(joint_map)
        jm = apply_overrides(jm, src.skeleton, target.skeleton, overrides, where=where)
    if not jm.pairs:
        raise BadFileError(f"{label}: no joint of the motion maps onto {target.source_label}; give --map")
    rate = motion_fps(src) if fps is None else float(fps)
    clip = src.clip(None, rate)
    name = clip_name or src.name
    try:
        result = retarget_full(src, clip, target, jm, plant_feet=plant_feet, name=name)
    except BadShotError as e:  # a map that cannot be played names the map file
        if joint_map is None or isinstance(joint_map, dict):
            raise
        raise BadShotError(f"{joint_map}: {e}") from None
    anim = clip_to_animation(result.clip, target.skeleton, name=name)
    return dataclasses.replace(target, animations=(anim,)), result


def retarget_motion(
    target: Character,
    motion: str | Path | Character,
    *,
    joint_map: str | Path | dict | None = None,
    clip_name: str | None = None,
    fps: float | None = None,
    plant_feet: bool = True,
) -> Character:
    """``target`` playing ``motion``: the same skin with one clip named after the motion.

    See :func:`retarget_motion_full` for the parameters and errors.
    """
    character, _ = retarget_motion_full(
        target, motion, joint_map=joint_map, clip_name=clip_name, fps=fps, plant_feet=plant_feet
    )
    return character
