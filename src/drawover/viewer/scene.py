"""What ``drawover view OUT.glb`` shows besides the file: the drawing camera, the drawings and the shot's frames.

A ``stylized.glb`` carries the character, its clips and one morph target per drawing, but not the camera the
animator drew through (unless the character file had one): that is the shot's. The viewer finds it as a user
would expect:

1. ``--shot SHOT.json`` when given (a shot that cannot be opened is an error: the user asked for it);
2. else the shot named by the ``report.json`` that ``drawover stylize`` (or the editor's Export) wrote beside
   the file, when that report is about this file (its ``outputs.glb`` names it). The report stores the shot's
   path as it was given; a relative one is tried from the current folder, then from the file's folder and the
   folder above it (where ``drawover stylize shot.json --out OUT`` leaves it). When that shot has moved or no
   longer opens, the viewer still opens, without a frustum, and says why in one line;
3. else no drawing camera (the page then shows the file's own glTF cameras, if any, as frustums).

The report also gives the shot frame of the ``stylized`` clip's first key (``frames[0]``: key ``k`` is shot frame
``frames[0] + k``), the frame rate, and each drawing's morph-target name and frame.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drawover.errors import DrawoverError, file_error
from drawover.view.camera import Camera

__all__ = ["Drawing", "Result", "camera_json", "open_result"]

_REPORT_FORMAT = "drawover.report/1"


@dataclass(frozen=True)
class Drawing:
    """One drawing of the shot.

    Attributes
    ----------
    frame : int
        Its shot frame ``te``.
    name : str or None
        The morph target it became (the report's name; None without a report).
    path : pathlib.Path or None
        The drawing's image, when the shot is known and the file is there.
    """

    frame: int
    name: str | None
    path: Path | None


@dataclass(frozen=True)
class Result:
    """A stylized file and what was found beside it (see the module notes).

    Attributes
    ----------
    glb : pathlib.Path
    camera : Camera or None
        The drawing camera (the shot's), in the file's world space.
    notes : tuple of str
        One line each: where the camera came from, or why there is none.
    first_frame : int
        Shot frame of key 0 of the ``stylized`` clip (0 when unknown).
    fps : float or None
        The shot's frame rate (None: the page takes the clip's key spacing).
    drawings : tuple of Drawing
    """

    glb: Path
    camera: Camera | None
    notes: tuple[str, ...]
    first_frame: int = 0
    fps: float | None = None
    drawings: tuple[Drawing, ...] = ()

    def as_json(self) -> dict[str, Any]:
        """What the page is told (``GET /api/scene``): the drawings by index, not by path."""
        return {
            "name": self.glb.name,
            "camera": camera_json(self.camera) if self.camera is not None else None,
            "notes": list(self.notes),
            "first_frame": self.first_frame,
            "fps": self.fps,
            "drawings": [{"frame": d.frame, "name": d.name, "image": d.path is not None} for d in self.drawings],
        }


def camera_json(camera: Camera) -> dict[str, Any]:
    """A :class:`~drawover.view.camera.Camera` as JSON (``T_world_camera`` as 4 rows of 4; pixels, world units).

    ``static/scene3d.js`` builds the three.js camera from exactly these fields (the editor sends the same)."""
    out = {f.name: getattr(camera, f.name) for f in dataclasses.fields(camera)}
    out["T_world_camera"] = camera.T_world_camera.tolist()
    return out


def open_result(glb: str | Path, shot: str | Path | None = None) -> Result:
    """Check ``glb`` and find its drawing camera and drawings (see the module notes).

    Parameters
    ----------
    glb : path
        A binary glTF, typically the ``stylized.glb`` of ``drawover stylize``.
    shot : path, optional
        The shot whose camera the drawings were made through (default: the one ``report.json`` names).

    Raises
    ------
    BadFileError
        ``glb`` is missing, not a .glb, unreadable or has no mesh.
    BadShotError, BadFileError
        ``shot`` was given and cannot be opened.
    """
    from drawover.io.gltf_data import read_document

    glb = Path(glb)
    if glb.suffix.lower() != ".glb":
        raise file_error(glb, "drawover view shows a binary glTF (.glb)", "give the stylized.glb that stylize wrote")
    if glb.is_dir():
        raise file_error(glb, "is a folder", "give the stylized.glb inside it")
    _, raw, _ = read_document(glb)  # missing, empty, truncated, not glTF: one line naming the file
    if not raw["meshes"]:
        raise file_error(glb, "has no mesh: there is nothing to show", "give the stylized.glb that stylize wrote")
    report = _report_beside(glb)
    notes: list[str] = []
    shot_path = Path(shot) if shot is not None else None
    if shot_path is None and report is not None:
        shot_path = _reported_shot(glb, str(report.get("shot", "")), notes)
    opened = _open_shot(shot_path, explicit=shot is not None, notes=notes) if shot_path is not None else None
    if shot_path is None and not notes:
        notes.append(f"no drawing camera: no report.json of {glb.name} beside it; pass --shot SHOT.json to show it")
    camera, shot_model = opened if opened is not None else (None, None)
    return Result(glb, camera, tuple(notes), *_frames(report, shot_model))


def _report_beside(glb: Path) -> dict[str, Any] | None:
    """The ``report.json`` beside ``glb`` when it is drawover's and about this file, else None."""
    path = glb.with_name("report.json")
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(report, dict) or report.get("format") != _REPORT_FORMAT:
        return None
    outputs = report.get("outputs")
    if not isinstance(outputs, dict) or outputs.get("glb") != glb.name:
        return None
    return report


def _reported_shot(glb: Path, named: str, notes: list[str]) -> Path | None:
    """The shot file a report names, looked for where it is likely to be now (module notes, 2)."""
    if not named:
        return None
    p = Path(named)
    tries = [p] if p.is_absolute() else [Path.cwd() / p, glb.parent / p, glb.parent.parent / p]
    for candidate in tries:
        if candidate.is_file():
            return candidate
    notes.append(f"no drawing camera: report.json names the shot {named}, which is not there now; pass --shot "
                 "SHOT.json to show it")  # fmt: skip
    return None


def _open_shot(path: Path, explicit: bool, notes: list[str]):
    """``(camera, shot)`` of the shot at ``path``; None (and a note) when it cannot be opened and was not asked for."""
    from drawover.shot import open_shot, resolve_camera

    try:
        shot, character, clip = open_shot(path, check_drawings=False)
        camera = resolve_camera(shot, character, clip)
    except DrawoverError as e:
        if explicit:
            raise
        notes.append(f"no drawing camera: the shot {path} does not open ({' '.join(str(e).split())})")
        return None
    notes.append(f"drawing camera: {shot.camera.kind} camera of {path}")
    return camera, shot


def _frames(report: dict[str, Any] | None, shot) -> tuple[int, float | None, tuple[Drawing, ...]]:
    """``(first_frame, fps, drawings)`` from the report, the shot's paths added (either may be missing)."""
    paths: list[Path | None] = []
    frames: list[int] = []
    first, fps = 0, None
    if shot is not None:
        paths = [ex.drawing if ex.drawing.is_file() else None for ex in shot.examples]
        frames = [int(ex.frame) for ex in shot.examples]
        first, fps = int(shot.frames[0]), float(shot.fps)
    names: list[str | None] = [None] * len(frames)
    if report is not None:
        examples = [e for e in report.get("examples") or [] if isinstance(e, dict)]
        try:
            rep_frames = [int(e["frame"]) for e in examples]
            rep_names = [str(e["name"]) for e in examples]
            first = int(report["frames"][0]) if report.get("frames") else first
            fps = float(report["fps"]) if report.get("fps") else fps
        except (KeyError, TypeError, ValueError, IndexError):
            rep_frames, rep_names = frames, names
        if rep_frames != frames:  # the shot was edited since (or is unknown): the report says what the file holds
            paths = [None] * len(rep_frames)
        frames, names = rep_frames, rep_names
    return first, fps, tuple(Drawing(f, n, p) for f, n, p in zip(frames, names, paths, strict=True))
