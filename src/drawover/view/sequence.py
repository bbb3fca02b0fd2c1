"""Render a character's clip to numbered PNG frames and an MP4."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drawover.errors import BadShotError
from drawover.geometry.mesh import weld_by_position
from drawover.io.images import write_png
from drawover.io.video import VideoWriter
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics
from drawover.rig.skinning import pose_clip, skin_normals, skin_vertices
from drawover.view.camera import Camera, auto_camera, from_gltf_camera
from drawover.view.lines import line_topology
from drawover.view.render import RenderStyle, render_frame


@dataclass(frozen=True)
class SequenceResult:
    """What :func:`render_sequence` wrote."""

    frames: tuple[Path, ...]
    video: Path | None
    camera: Camera


def parse_frame_range(text: str | None, n_frames: int, where: str = "--frames") -> np.ndarray:
    """Frame indices of an inclusive range ``"A:B"`` (either end may be empty), or one frame ``"N"``.

    ``(T',) int64``; raises :class:`BadShotError` naming ``where`` if the range is malformed or
    outside ``0..n_frames-1``.
    """
    if text is None or text.strip() in ("", ":"):
        return np.arange(n_frames)
    parts = text.split(":")
    try:
        if len(parts) == 1:
            a = b = int(parts[0])
        elif len(parts) == 2:
            a = int(parts[0]) if parts[0].strip() else 0
            b = int(parts[1]) if parts[1].strip() else n_frames - 1
        else:
            raise ValueError
    except ValueError:
        raise BadShotError(f"{where} {text!r} is not a frame range; write A:B (inclusive) or one frame N") from None
    if not (0 <= a <= b < n_frames):
        raise BadShotError(f"{where} {text!r} is outside the clip's frames 0..{n_frames - 1}; choose frames in range")
    return np.arange(a, b + 1)


def clip_camera(
    character: Character, clip: Clip, spec: str | None, width: int, height: int, frames: np.ndarray | None = None
) -> Camera:
    """The camera named by ``spec``: ``"auto"`` (frame the clip) or a glTF camera's name or index."""
    if spec is None or spec == "auto":
        idx = np.arange(clip.n_frames) if frames is None else np.asarray(frames)
        step = max(1, len(idx) // 48)  # a few dozen poses bound the clip well enough
        V = pose_clip(character, clip, idx[::step])
        stride = max(1, V.shape[1] // 4000)
        return auto_camera(V[:, ::stride].reshape(-1, 3), width, height)
    cams = character.cameras
    chosen = None
    for i, c in enumerate(cams):
        if c.name == spec or str(i) == spec:
            chosen = c
    if chosen is None:
        names = [c.name for c in cams] or ["(the file has none)"]
        raise BadShotError(f"--camera {spec!r} is neither 'auto' nor a camera of the file; cameras: {names}")
    G = forward_kinematics(character.skeleton, clip.frames(0))
    return from_gltf_camera(chosen, G[0, chosen.node], width, height)


Poser = Callable[[np.ndarray], tuple[np.ndarray, "np.ndarray | None"]]
"""Frames ``(T',)`` -> world vertices ``(T', V, 3)`` and optional world normals ``(T', V, 3)``."""


def clip_poser(character: Character, clip: Clip) -> Poser:
    """A :data:`Poser` that skins ``character`` with ``clip``.

    A mesh with bind normals (and no morph targets, whose deltas would bend them) is shaded with those
    normals skinned to each pose; otherwise normals come from the posed geometry.
    """
    mesh = character.mesh
    bind_normals = mesh.normals if mesh.normals is not None and mesh.n_morph == 0 else None

    def pose(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        sub = clip.frames(frames)
        G = forward_kinematics(character.skeleton, sub)
        V = skin_vertices(mesh, G, sub.morph_weights)
        return V, (None if bind_normals is None else skin_normals(mesh, G, bind_normals))

    return pose


def render_sequence(
    character: Character,
    clip: Clip,
    camera: Camera,
    out_dir: str | Path,
    frames: np.ndarray | None = None,
    style: RenderStyle | None = None,
    video_name: str | None = "clip.mp4",
    progress: bool = True,
    *,
    poser: Poser | None = None,
    compare: Poser | None = None,
    frames_dir: str = "frames",
) -> SequenceResult:
    """Render ``frames`` to ``out_dir/<frames_dir>/NNNN.png`` and ``out_dir/<video_name>``.

    Frames are posed in chunks (vectorised skinning) and written one by one, so memory stays flat
    for long clips. ``NNNN`` is the clip frame number.

    Parameters
    ----------
    poser : Poser, optional
        What to show; default :func:`clip_poser` of ``clip``.
    compare : Poser, optional
        Shown on the left of each video frame, ``poser`` on the right (e.g. original | stylized). The
        PNG frames hold ``poser`` alone.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    style = style or RenderStyle()
    idx = np.arange(clip.n_frames) if frames is None else np.asarray(frames, dtype=np.int64)
    mesh = character.mesh
    weld = weld_by_position(mesh.positions)
    topology = line_topology(mesh.positions, mesh.faces, weld)
    poser = poser or clip_poser(character, clip)
    frame_dir = out / frames_dir
    written: list[Path] = []
    video = None
    video_path = out / video_name if video_name else None
    bar = tqdm(total=len(idx), desc="render", unit="frame", disable=not progress, leave=False)

    def draw(V: np.ndarray, N: np.ndarray | None) -> np.ndarray:
        return render_frame(camera, V, mesh.faces, mesh.colors, style, weld=weld, topology=topology, normals_world=N)

    try:
        if video_path is not None:
            video = VideoWriter(video_path, clip.fps).__enter__()
        for start in range(0, len(idx), 16):
            chunk = idx[start : start + 16]
            V, N = poser(chunk)
            V0, N0 = compare(chunk) if compare is not None else (None, None)
            for k, f in enumerate(chunk):
                img = draw(V[k], None if N is None else N[k])
                p = frame_dir / f"{int(f):04d}.png"
                write_png(p, img)
                written.append(p)
                if video is not None:
                    if V0 is not None:
                        img = np.concatenate([draw(V0[k], None if N0 is None else N0[k]), img], axis=1)
                    video.append(img)
                bar.update(1)
    except BaseException as e:
        if video is not None:
            video.__exit__(type(e), e, e.__traceback__)
        raise
    finally:
        bar.close()
    if video is not None:
        video.__exit__(None, None, None)
    return SequenceResult(tuple(written), video_path, camera)
