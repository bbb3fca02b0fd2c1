"""``drawover stylize``: run a shot file end to end and write its outputs.

Outputs in ``DIR`` (DESIGN §6): ``stylized.glb`` (the character, its skin, the stylized clip and one morph
target per example), ``frames/NNNN.png`` (toon renders of the stylized shot, numbered by clip frame),
``preview.mp4`` (original | stylized side by side), ``report.json`` (per example: residuals, the traced
curves with their pairs and fit to the ink, where each anchor snapped, warnings) and
``correspondence_fNNNN.png`` per example (rendering, drawing, anchors and matched curves over each other).

They are written as a set (:func:`~drawover.io.files.output_set`): into a folder beside ``DIR`` that replaces
``DIR`` at the end, so an interrupted run leaves the previous complete outputs or none, never a mix, and no
frame of an earlier, longer run stays behind. ``DIR`` must therefore be drawover's alone: missing, empty, or
an earlier output (:data:`STYLIZE_OUTPUTS`: a ``report.json`` of ``drawover.report/1`` and only the files
above); any other folder is refused before anything is read or written, so no file of the user's is deleted.
"""

from __future__ import annotations

import dataclasses
import json
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drawover.io.files import OutputKind, atomic_write_text, output_set
from drawover.io.gltf_export import export_stylized
from drawover.io.images import write_png
from drawover.rig.character import Character
from drawover.shot import open_shot, resolve_camera
from drawover.shot.model import Shot
from drawover.stylize.correspond import correspondence_image
from drawover.stylize.pipeline import StylizeOptions, StylizeResult, stylize, stylized_vertices
from drawover.view.camera import Camera
from drawover.view.render import RenderStyle
from drawover.view.sequence import Poser, SequenceResult, clip_poser, render_sequence

STYLIZE_OUTPUTS = OutputKind(
    command="drawover stylize",
    manifest="report.json",
    format="drawover.report/1",
    names=re.compile(r"stylized\.glb|preview\.mp4|correspondence_f\d{4,}(_\d+)?\.png|stylized\.usdc|stylized_\w+\.(png|jpg)"),
)
"""What a folder of :func:`run_shot`'s outputs holds (how an earlier output is told from a user's folder)."""


@dataclass(frozen=True)
class RunOutputs:
    """Paths written by :func:`run_shot`, and the pipeline's result."""

    glb: Path
    frames: tuple[Path, ...]
    preview: Path | None
    report: Path
    result: StylizeResult
    correspondence_images: tuple[Path, ...] = ()
    usd: Path | None = None  # stylized.usdc and its textures, with usd=True


def example_names(result: StylizeResult) -> list[str]:
    """Morph-target names of the examples: ``drawover_f0020`` (``_2``, ... if a frame repeats)."""
    names: list[str] = []
    for rep in result.reports:
        base = f"drawover_f{rep.frame:04d}"
        name, n = base, 1
        while name in names:
            n += 1
            name = f"{base}_{n}"
        names.append(name)
    return names


def stylized_poser(character: Character, result: StylizeResult):
    """A :data:`~drawover.view.sequence.Poser` of the stylized animation (normals from the geometry)."""

    def pose(frames: np.ndarray):
        return stylized_vertices(character, result, frames), None

    return pose


def run_shot(
    shot_path: str | Path,
    out_dir: str | Path,
    *,
    options: StylizeOptions = StylizeOptions(),  # noqa: B008 - frozen
    render: bool = True,
    progress: bool = True,
    whole_folder: bool = True,
    usd: bool = False,
) -> RunOutputs:
    """Stylize ``shot_path`` and write every output into ``out_dir``.

    Parameters
    ----------
    whole_folder : bool
        True (the default): ``out_dir`` is drawover's alone and the outputs replace it as a set (see the
        module notes); a folder holding anything else is refused. False: write the files straight into
        ``out_dir`` beside whatever is there, for a caller that assembles a folder of its own (the demo);
        no set guarantee then.
    usd : bool
        Also write ``stylized.usdc`` (UsdSkel, :func:`drawover.io.usd_export.export_usd`) beside
        ``stylized.glb``, inside the set; needs usd-core.

    Raises
    ------
    DrawoverError
        For an unusable ``out_dir`` (before the shot is read), or a bad shot, character or drawing
        (nothing is written then: ``out_dir`` is as it was).
    """
    if usd:  # say that usd-core is missing before the long run, not after it
        from drawover.io.usd_export import import_pxr

        import_pxr()
    if not whole_folder:
        return _with_usd(_write_outputs(shot_path, Path(out_dir), options, render, progress), usd)
    with output_set(out_dir, STYLIZE_OUTPUTS) as folder:
        written = _with_usd(_write_outputs(shot_path, folder, options, render, progress), usd)
    return _moved(written, folder, Path(out_dir))


def _with_usd(o: RunOutputs, usd: bool) -> RunOutputs:
    if not usd:
        return o
    from drawover.io.usd_export import export_usd

    return dataclasses.replace(o, usd=export_usd(o.glb, o.glb.with_suffix(".usdc")).path)


def _moved(o: RunOutputs, old: Path, new: Path) -> RunOutputs:
    """``o`` with its paths under ``new`` in place of ``old``."""

    def move(p: Path) -> Path:
        return new / p.relative_to(old)

    return RunOutputs(move(o.glb), tuple(map(move, o.frames)), o.preview and move(o.preview), move(o.report),
                      o.result, tuple(map(move, o.correspondence_images)), o.usd and move(o.usd))  # fmt: skip


@dataclass(frozen=True)
class SolvedShot:
    """A shot stylized, nothing written yet: what :func:`write_solved` makes the outputs from.

    Picklable, so that ``drawover batch`` can solve a shot on one worker and render its frames on others.
    """

    shot_path: Path
    shot: Shot
    character: Character
    camera: Camera
    result: StylizeResult
    t_load: float  # seconds to open the shot and its files


Renderer = Callable[[SolvedShot, Path], SequenceResult]
"""Writes a solved shot's frames and preview into a folder (:func:`render_solved`, or a batch's gathered frames)."""


def solve_shot(
    shot_path: str | Path,
    options: StylizeOptions = StylizeOptions(),  # noqa: B008 - frozen
    step: Callable[[str], None] | None = None,
    opened: Callable[[Shot], None] | None = None,
) -> SolvedShot:
    """Open ``shot_path`` and stylize it; ``opened(shot)`` once it is read, ``step(label)`` after each stage."""
    t0 = time.perf_counter()
    shot, character, clip = open_shot(shot_path)
    camera = resolve_camera(shot, character, clip)
    t_load = time.perf_counter() - t0
    if opened is not None:
        opened(shot)
    result = stylize(shot, character, clip, camera, options, progress=step or (lambda label: None))
    return SolvedShot(Path(shot_path), shot, character, camera, result, t_load)


def preview_parts(solved: SolvedShot) -> tuple[RenderStyle, Poser, Poser]:
    """The shot's render style, and the posers of its frames (stylized) and of the preview's left half (original)."""
    character, result = solved.character, solved.result
    style = RenderStyle(lines_only=solved.shot.render.lines_only)
    return style, stylized_poser(character, result), clip_poser(character, result.original)


def render_solved(
    solved: SolvedShot,
    out: Path,
    frames: np.ndarray | None = None,
    *,
    progress: bool = False,
    video_name: str | None = "preview.mp4",
) -> SequenceResult:
    """Render the stylized ``frames`` (default: the shot's) to ``out/frames`` and ``out/preview.mp4``
    (original | stylized side by side)."""
    style, stylized, original = preview_parts(solved)
    result = solved.result
    return render_sequence(solved.character, result.clip, solved.camera, out,
                           result.frames if frames is None else frames, style, video_name=video_name,
                           progress=progress, poser=stylized, compare=original)  # fmt: skip


def _write_outputs(
    shot_path: str | Path, out: Path, options: StylizeOptions, render: bool, progress: bool
) -> RunOutputs:
    """:func:`run_shot`'s work: every output written into ``out`` (the report last)."""
    from tqdm import tqdm

    bar = tqdm(total=None, desc="stylize", unit="step", disable=not progress, leave=False)

    def opened(shot: Shot) -> None:
        bar.total = len(shot.examples) + 3
        bar.refresh()

    def step(label: str) -> None:
        bar.set_postfix_str(label)
        bar.update(1)

    renderer = (lambda solved, folder: render_solved(solved, folder, progress=progress)) if render else None
    try:  # the bar is closed here, not at interpreter exit after a signal (where tqdm would print)
        solved = solve_shot(shot_path, options, step, opened)
        return write_solved(solved, out, renderer, step)
    finally:
        bar.close()


def write_solved(
    solved: SolvedShot,
    out: Path,
    render: Renderer | None,
    step: Callable[[str], None] | None = None,
    report_extra: dict | None = None,
) -> RunOutputs:
    """Write a solved shot's outputs into ``out``: ``stylized.glb``, the correspondence images, what ``render``
    writes (nothing if None) and ``report.json`` last, with ``report_extra``'s keys added to it."""
    step = step or (lambda label: None)
    shot, character, camera, result = solved.shot, solved.character, solved.camera, solved.result
    frames = result.frames
    t1 = time.perf_counter()
    step("export")
    glb = out / "stylized.glb"
    names = export_stylized(  # the names the file gave the drawings (unique in the mesh, so maybe suffixed)
        character,
        glb,
        clip=result.clip.frames(frames),
        offsets=result.offsets,
        alpha=result.alpha[frames],
        example_names=example_names(result),
    )
    pictures = write_correspondence_images(result, out)
    t2 = time.perf_counter()
    written: tuple[Path, ...] = ()
    preview = None
    if render is not None:
        step("render")
        seq = render(solved, out)
        written, preview = seq.frames, seq.video
    t3 = time.perf_counter()
    total = solved.t_load + result.timings.get("total", 0.0) + t3 - t1  # the pipeline's own total
    timings = {"load": solved.t_load, **result.timings, "export": t2 - t1, "render": t3 - t2, "total": total}
    report = {
        "format": "drawover.report/1",
        # absolute: a report read later from elsewhere (drawover view, drawover batch) still finds its inputs
        "shot": str(Path(solved.shot_path).resolve()),
        "character": str(Path(shot.character_path).resolve()),
        "motion": str(Path(shot.motion_path).resolve()) if shot.motion_path is not None else None,
        "frames": [int(frames[0]), int(frames[-1])] if len(frames) else [],
        "fps": shot.fps,
        "layers": shot.layers,
        "camera": {
            "width": camera.width,
            "height": camera.height,
            "fx": camera.fx,
            "orthographic": camera.orthographic,
        },
        "examples": [
            {"name": n, **rep.as_dict(), "before": ex.before, "after": ex.after}
            for n, rep, ex in zip(names, result.reports, shot.examples, strict=True)
        ],
        "timings_s": {k: round(float(v), 4) for k, v in timings.items()},
        "outputs": {
            "glb": glb.name,
            "preview": preview.name if preview else None,
            "frames": len(written),
            "correspondence_images": [p.name for p in pictures],
        },
    }
    report.update(report_extra or {})
    report_path = out / "report.json"
    atomic_write_text(report_path, json.dumps(report, indent=2) + "\n")
    return RunOutputs(glb, written, preview, report_path, result, pictures)


def write_correspondence_images(result: StylizeResult, out_dir: str | Path) -> tuple[Path, ...]:
    """Write ``correspondence_fNNNN.png`` for every example that had a drawing with ink. Returns the paths."""
    out = Path(out_dir)
    paths = []
    for ec in result.correspondences:
        if ec is None or ec.drawing is None:
            continue
        path = out / f"correspondence_f{ec.frame:04d}.png"
        write_png(path, correspondence_image(ec.rendering, ec.drawing, ec.correspondences, f"frame {ec.frame}",
                                             given=(ec.pairs_mesh_xy, ec.pairs_xy)))  # fmt: skip
        paths.append(path)
    return tuple(paths)
