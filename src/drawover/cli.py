"""The ``drawover`` command line. Thin: it parses options and calls library functions.

Every :class:`~drawover.errors.DrawoverError` is printed as one line on stderr, exit status 2. ``stylize`` and
``render`` write their folder as a set (:func:`drawover.io.files.output_set`); Ctrl-C or SIGTERM while they run
deletes the half-written folder and exits 130 or 143 with one line.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

from drawover.batch import command as batch_command  # its parser; it imports dask only when run
from drawover.errors import BadShotError, DrawoverError
from drawover.shot.fields import MAX_FPS
from drawover.viewer import command as view_command  # argparse only: the server is imported when run


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size {text!r} must look like 640x480") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"--size {text!r} must be between 16x16 and 8192x8192")
    return w, h


def _fps(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0 < v <= MAX_FPS:  # the clip is sampled at this rate over its whole length
        raise argparse.ArgumentTypeError(f"{text!r} must be a frame rate above 0 and at most {MAX_FPS:g}")
    return v


def _out_path(text: str) -> Path:
    if not text.strip():  # Path("") is the current folder
        raise argparse.ArgumentTypeError("is empty; name the output folder, e.g. --out out")
    return Path(text)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, like every other bad input
        self.exit(2, f"drawover: error: {message} (see drawover {self.prog.split()[-1]} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="drawover", description="Turn 2D draw-overs into 3D animation.")
    p.add_argument("--version", action="version", version=_version())
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    info = sub.add_parser("info", help="print joints, clips and vertex counts of a character file")
    info.add_argument("input", type=Path, help=".glb, .gltf or .bvh file")

    r = sub.add_parser("render", help="render a clip to PNG frames and an MP4, or one frame of a shot to draw over")
    r.add_argument("input", type=Path, help=".glb, .gltf or .bvh file, or a shot .json")
    r.add_argument("--frame", type=int, default=None, help="shot input: the frame to render (with its pose edits)")
    r.add_argument("--clip", default=None, help="clip name or index (default: the first)")
    r.add_argument("--frames", default=None, help="inclusive frame range A:B at --fps (default: all)")
    r.add_argument("--fps", type=_fps, default=24.0, help="frames per second to sample the clip at (24)")
    r.add_argument("--camera", default="auto", help="'auto' (three-quarter front view) or a glTF camera name/index")
    r.add_argument("--size", type=_size, default=(640, 480), help="image size WxH (640x480)")
    r.add_argument("--lines-only", action="store_true", help="black lines on white, for drawing over")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--out", type=_out_path, required=True,
                   help="output folder: frames/, INPUT.mp4, render.json; new, empty or an earlier render's "
                        "(replaced as a whole). Shot input: the PNG file")  # fmt: skip

    st = sub.add_parser("stylize", help="stylize a shot: stylized.glb, frames, preview.mp4, report.json")
    st.add_argument("shot", type=Path, help="shot file (drawover.shot/1 JSON)")
    st.add_argument("--out", type=_out_path, required=True,
                    help="output folder: new, empty or an earlier stylize's (replaced as a whole at the end)")
    st.add_argument("--no-render", action="store_true", help="skip frames and preview.mp4")
    st.add_argument("--no-progress", action="store_true", help="no progress bar")
    st.add_argument("--usd", action="store_true", help="also write stylized.usdc (UsdSkel) beside stylized.glb")

    d = sub.add_parser("demo", help="build the demo creature, its dance, and render it (no input needed)")
    d.add_argument("--out", type=_out_path, required=True, help="output folder")
    d.add_argument("--size", type=_size, default=(640, 480), help="image size WxH (640x480)")
    d.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_edit_parser(sub)
    view_command.add_parser(sub)
    _add_fit_pose_parser(sub)
    _add_retarget_parsers(sub)
    _add_export_usd_parser(sub)
    batch_command.add_parser(sub)
    _blender_command().add_parser(sub)
    return p


def _add_export_usd_parser(sub) -> None:
    u = sub.add_parser("export-usd", help="write a .glb/.gltf character and its clips as USD (UsdSkel)")
    u.add_argument("input", type=Path, help=".glb/.gltf character, e.g. the stylized.glb that stylize wrote")
    u.add_argument("--out", type=Path, required=True, help="output .usdc (or .usda / .usd)")
    u.add_argument("--clip", default=None, help="clip bound to the skeleton (default: 'stylized', else the last)")
    u.add_argument("--fps", type=_fps, default=None, help="frames per second to sample the clips at "
                   "(default: the bound clip's key rate)")  # fmt: skip


def _add_retarget_parsers(sub) -> None:
    rt = sub.add_parser("retarget", help="play a BVH motion on a rigged character: OUT.glb with its skin and the clip")
    rt.add_argument("motion", type=Path, help=".bvh motion capture (or a .glb/.gltf whose first clip is the motion)")
    rt.add_argument("character", type=Path, help=".glb/.gltf humanoid character that plays it")
    rt.add_argument("--out", type=Path, required=True, help="output .glb: the character's skin and the new clip")
    rt.add_argument("--map", type=Path, default=None, help='JSON {"motion joint": "character joint" or null} overrides')
    rt.add_argument("--clip-name", default=None, help="name of the new clip (default: the motion's file name)")
    rt.add_argument("--fps", type=_fps, default=None, help="frame rate to sample the motion at (default: its own)")
    rt.add_argument("--no-plant", action="store_true", help="do not hold the feet still during foot contacts")
    eb = sub.add_parser("export-bvh", help="write a character's clip as BVH motion capture")
    eb.add_argument("character", type=Path, help=".glb/.gltf (or .bvh) character file")
    eb.add_argument("--out", type=Path, required=True, help="output .bvh file")
    eb.add_argument("--clip", default=None, help="clip name or index (default: the first)")
    eb.add_argument("--fps", type=_fps, default=24.0, help="frames per second to sample the clip at (24)")


def _add_fit_pose_parser(sub) -> None:
    f = sub.add_parser("fit-pose", help="fit an example's pose to its drawing; print (or --write) the offsets")
    f.add_argument("shot", type=Path, help="shot file (drawover.shot/1 JSON)")
    f.add_argument("--example", type=int, required=True, help="index K of the example (0 = the first)")
    f.add_argument("--joints", default=None, help="comma-separated joint names to fit (default: every skin joint)")
    f.add_argument("--write", action="store_true",
                   help="write the fitted offsets into the example's pose (not for a partly fitted pose)")  # fmt: skip
    f.add_argument("--alternative", type=int, default=None, metavar="N",
                   help="print (with --write: write) the fit's depth alternative N instead of the fit")  # fmt: skip


def _add_edit_parser(sub) -> None:
    e = sub.add_parser("edit", help="open the draw-over editor in your browser (a local web app)")
    e.add_argument("input", type=Path, help="shot .json to edit, or a character .glb/.gltf/.bvh to start a new shot")
    e.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this computer only)")
    e.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 picks a free one)")


def _blender_command():
    from drawover.blender import command

    return command


def _version() -> str:
    from drawover import __version__

    return f"drawover {__version__}"


def cmd_info(args: argparse.Namespace) -> int:
    from drawover.io.load import load_character

    c = load_character(args.input)
    m, s = c.mesh, c.skeleton
    print(f"{c.source_label}")
    kind = "generated body" if c.generated_body else f"{len(m.parts)} part(s)"
    print(f"  mesh: {m.n_vertices} vertices, {m.n_faces} triangles, {kind}, {m.n_morph} morph target(s)")
    joints = s.joint_indices
    print(f"  skeleton: {len(joints)} joints ({s.n_nodes} nodes)")
    for j in joints:
        depth = 0
        p = s.parents[j]
        while p >= 0:
            depth += 1
            p = s.parents[p]
        print(f"    {'  ' * min(depth, 12)}{s.names[j]}")
    print(f"  clips: {len(c.animations)}")
    for i, a in enumerate(c.animations):
        print(f"    [{i}] {a.name}: {a.duration:.3f} s ({a.start:.3f} .. {a.end:.3f}), {len(a.channels)} channels")
    if c.cameras:
        print(f"  cameras: {', '.join(cam.name for cam in c.cameras)}")
    return 0


@contextlib.contextmanager
def _stop_cleanly() -> Iterator[None]:
    """Turn SIGTERM and SIGINT into exceptions for the block, so a half-written output folder is deleted on the way out.

    Raised inside compiled code the exception may come out as another one (numba's ``SystemError``), so any
    exception after such a signal counts as the signal: one line, exit status 143 (SIGTERM) or 130 (Ctrl-C).
    """
    got: list[int] = []

    def stop(signum, frame):
        got.append(signum)
        raise KeyboardInterrupt if signum == signal.SIGINT else _Terminated

    def swallowed(u) -> None:
        # the signal landed inside a finalizer (tqdm's __del__), which ignores exceptions: send it again, so it
        # is raised in the running code a moment later, instead of printing "Exception ignored" and going on
        if got and isinstance(u.exc_value, KeyboardInterrupt | _Terminated):
            resend.append(threading.Timer(0.01, os.kill, (os.getpid(), got[-1])))
            resend[-1].start()
            return
        hook(u)

    resend: list[threading.Timer] = []
    hook = sys.unraisablehook
    sys.unraisablehook = swallowed
    before = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    except BaseException:
        if not got:
            raise
        what = "interrupted" if got[0] == signal.SIGINT else "terminated"
        print(f"drawover: {what}; no partial output left", file=sys.stderr)
        raise SystemExit(128 + got[0]) from None
    finally:
        for t in resend:  # the work ended first: a signal sent again now would find the default handler
            t.cancel()
        sys.unraisablehook = hook
        for s, handler in before.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)


class _Terminated(BaseException):
    """SIGTERM arrived (a BaseException, like KeyboardInterrupt, so that no ``except Exception`` swallows it)."""


RENDER_MANIFEST = "render.json"


def _render_outputs():
    """What a folder of ``drawover render`` holds: ``frames/``, ``INPUT.mp4`` and ``render.json`` (written last)."""
    import re

    from drawover.io.files import OutputKind

    return OutputKind("drawover render", RENDER_MANIFEST, "drawover.render/1", re.compile(r"[^/]+\.mp4"))


def cmd_render(args: argparse.Namespace) -> int:
    from drawover.io.files import check_output_folder

    shot = args.input.suffix.lower() == ".json"
    if not shot:
        check_output_folder(args.out, _render_outputs())  # before any work
    with _stop_cleanly():  # so that not even a PNG's temporary is left
        return _render_shot_frame(args) if shot else _render_clip(args)


def _render_clip(args: argparse.Namespace) -> int:
    import json

    from drawover.io.files import atomic_write_text, output_set
    from drawover.io.load import load_character
    from drawover.rig.clip import rest_clip
    from drawover.view.render import RenderStyle
    from drawover.view.sequence import clip_camera, parse_frame_range, render_sequence

    c = load_character(args.input)
    if args.clip == "rest" or (args.clip is None and not c.animations):
        clip = rest_clip(c.skeleton, c.mesh.n_morph, args.fps)
    else:
        clip = c.clip(args.clip, args.fps)
    frames = parse_frame_range(args.frames, clip.n_frames)
    w, h = args.size
    cam = clip_camera(c, clip, args.camera, w, h, frames)
    style = RenderStyle(lines_only=args.lines_only)
    video = f"{args.input.stem}.mp4"
    with output_set(args.out, _render_outputs()) as folder:
        res = render_sequence(c, clip, cam, folder, frames, style, video_name=video, progress=not args.no_progress)
        manifest = {"format": "drawover.render/1", "input": str(args.input), "clip": clip.name, "fps": clip.fps,
                    "frames": [int(frames[0]), int(frames[-1])], "size": [w, h],
                    "outputs": {"frames": len(res.frames), "video": video}}  # fmt: skip
        atomic_write_text(folder / RENDER_MANIFEST, json.dumps(manifest, indent=2) + "\n")
    print(f"wrote {len(res.frames)} frame(s) to {args.out / 'frames'} and {args.out / video}")
    return 0


def _render_shot_frame(args: argparse.Namespace) -> int:
    """R(t): one frame of a shot with its pose edits, for an animator to draw over."""
    from drawover.io.images import write_png
    from drawover.rig.skinning import pose_clip
    from drawover.shot import open_shot, resolve_camera
    from drawover.stylize.example_pose import edited_clip
    from drawover.view.render import RenderStyle, render_frame

    if args.frame is None:
        raise BadShotError(f"{args.input}: a shot renders one frame; give --frame N")
    shot, character, clip = open_shot(args.input, check_drawings=False)
    if not 0 <= args.frame < clip.n_frames:
        raise BadShotError(f"--frame {args.frame} is outside the clip's frames 0..{clip.n_frames - 1}")
    camera = resolve_camera(shot, character, clip)
    V = pose_clip(character, edited_clip(shot, character, clip), [args.frame])[0]
    m = character.mesh
    img = render_frame(camera, V, m.faces, m.colors, RenderStyle(lines_only=args.lines_only))
    out = args.out if args.out.suffix.lower() == ".png" else args.out / f"frame_{args.frame:04d}.png"
    write_png(out, img)
    print(f"wrote {out} ({camera.width}x{camera.height}, frame {args.frame})")
    return 0


def cmd_stylize(args: argparse.Namespace) -> int:
    from drawover.stylize.run import run_shot

    with _stop_cleanly():
        res = run_shot(args.shot, args.out, render=not args.no_render, progress=not args.no_progress, usd=args.usd)
    print(f"wrote {res.glb}")
    if res.usd is not None:
        print(f"wrote {res.usd} (UsdSkel: the stylized clip bound, the drawings as blend shapes)")
    if res.preview is not None:
        print(f"wrote {len(res.frames)} frames to {args.out / 'frames'} and {res.preview}")
    for rep in res.result.reports:
        if rep.auto_anchors:
            unsure = sum(1 for w in rep.warnings if w.get("kind") == "unsure")
            found = f"automatic correspondence ({rep.traced_pairs} pairs, {unsure} unsure region(s))"
        else:
            found = f"{rep.anchors} anchors, {rep.pairs} pairs"
        print(
            f"  example at frame {rep.frame}: {found}, residual "
            f"{rep.residual_px_mean:.2f} px mean / {rep.residual_px_max:.2f} px max, {rep.foldovers} fold-overs"
        )
        if rep.pose_fit is not None:
            print(f"    pose fitted to the drawing: {rep.pose_fit['message']} (the pose is in report.json)")
    print(f"wrote {res.report}")
    return 0


def cmd_edit(args: argparse.Namespace) -> int:
    from drawover.editor.server import serve
    from drawover.editor.session import Session

    path = args.input
    if path.suffix.lower() == ".json":
        session = Session(path)
    else:
        shot_path = path.with_name(f"{path.stem}_shot.json")
        if shot_path.exists():
            print(f"opening the existing shot {shot_path}")
        session = Session(shot_path, character_path=path)
        if session.is_new:
            print(f"new shot {shot_path} (written when you save)")
    serve(session, host=args.host, port=args.port)
    return 0


def cmd_fit_pose(args: argparse.Namespace) -> int:
    import dataclasses

    from drawover.errors import SolverError
    from drawover.shot import save_shot

    shot, k, start, fit = _fit_example(args)
    ex = shot.examples[k]
    print(f"examples[{k}] (frame {ex.frame}): {fit.message} [{fit.seconds:.2f} s]")
    if not fit.converged:
        raise SolverError(f"{args.shot}: examples[{k}]: {fit.message}")
    _print_fit_choices(fit)
    n = len(fit.alternatives)
    if args.alternative is not None and not 0 <= args.alternative < n:
        which = f"give one of 0..{n - 1}" if n else "leave --alternative out"
        raise BadShotError(f"--alternative {args.alternative}: the fit found {n} depth alternative(s); {which}")
    chosen = fit if args.alternative is None else fit.alternatives[args.alternative]
    if args.alternative is not None:
        print(f"alternative {args.alternative} ({_flip_label(chosen)}):")
    _print_pose(chosen.joints, chosen.root_offset)
    if fit.partial:
        missing = "; ".join(f.describe() for f in fit.flags if f.kind != "stray")
        raise SolverError(f"{args.shot}: examples[{k}]: partly fitted, not explained: {missing}; place an anchor "
                          "there or pose those joints by hand (drawover edit)"
                          + ("; nothing written" if args.write else ""))  # fmt: skip
    if args.write:
        examples = list(shot.examples)
        examples[k] = dataclasses.replace(ex, pose=start.pose(chosen.joints, chosen.root_offset))
        save_shot(dataclasses.replace(shot, examples=tuple(examples)), args.shot)
        what = "the pose" if args.alternative is None else f"alternative {args.alternative}'s pose"
        print(f"wrote {what} of examples[{k}] into {args.shot}")
    return 0


def _fit_example(args: argparse.Namespace):
    """Open the shot and fit example ``args.example``'s pose to its drawing. Returns ``(shot, k, FitStart, PoseFit)``.

    The fit starts where the pipeline's does (:func:`~drawover.stylize.example_pose.pose_fit_start`):
    the other examples' pose edits (earlier ``"auto"`` ones fitted first) and this example's present pose.
    """
    from drawover.io.drawing import load_drawing
    from drawover.shot import open_shot, resolve_camera
    from drawover.stylize.example_pose import fit_auto_poses, fit_example_pose, pose_fit_start

    shot, character, clip = open_shot(args.shot)
    k = args.example
    if not 0 <= k < len(shot.examples):
        n_ex = len(shot.examples)
        raise BadShotError(f"{args.shot}: --example {k}: the shot has {n_ex} example(s); give one of 0..{n_ex - 1}")
    camera = resolve_camera(shot, character, clip)
    joints = [n.strip() for n in args.joints.split(",") if n.strip()] if args.joints else None
    for n in joints or ():
        if n not in character.skeleton.names:
            raise BadShotError(f"--joints: {n!r} is not a joint of {character.source_label}; see drawover info")
    ex = shot.examples[k]
    drawing = load_drawing(ex.drawing, (camera.width, camera.height), allow_empty=True)
    start = pose_fit_start(shot, k, character, clip, fit_auto_poses(shot, character, clip, upto=k), joints)
    return shot, k, start, fit_example_pose(shot, k, character, camera, start, drawing)


def _print_fit_choices(fit) -> None:
    """One line per flag (the part and its image region) and per depth alternative of a ``PoseFit``."""
    for f in fit.flags:
        print(f"  {f.kind}: {f.describe()}")  # names the part and its image region
    for i, a in enumerate(fit.alternatives):
        print(f"  alternative {i}: {_flip_label(a)}, residual {a.residual_px:.2f} px, prior cost "
              f"{a.prior_cost:.4f} (the fit's {fit.prior_cost:.4f})"
              + ("" if fit.partial else f"; --alternative {i} --write writes it"))  # fmt: skip


def _flip_label(alt) -> str:
    """How a ``PoseAlternative`` differs from the fit: the joint flipped in depth, or the pose before the flip."""
    return "the unflipped pose" if alt.flipped.startswith("(") else f"{alt.flipped} flipped in depth"


def _print_pose(joints, root_offset) -> None:
    import numpy as np

    for name, rv in joints.items():
        print(f"  {name}: rotvec [{rv[0]:.4f}, {rv[1]:.4f}, {rv[2]:.4f}] ({np.degrees(np.linalg.norm(rv)):.1f} deg)")
    r = root_offset
    print(f"  root_offset [{r[0]:.5f}, {r[1]:.5f}, {r[2]:.5f}]")


def cmd_retarget(args: argparse.Namespace) -> int:
    from drawover.io.gltf_write import write_glb
    from drawover.io.load import load_character
    from drawover.io.motion import retarget_motion_full

    if args.out.suffix.lower() != ".glb":
        raise BadShotError(f"--out {args.out}: the retargeted character is written as a binary glTF; end it in .glb")
    character = load_character(args.character)
    new, res = retarget_motion_full(character, args.motion, joint_map=args.map, clip_name=args.clip_name,
                                    fps=args.fps, plant_feet=not args.no_plant)  # fmt: skip
    print(f"joint map {args.motion.name} -> {args.character.name} (legs scaled x{res.scale:.3f}):")
    for line in res.joint_map.describe():
        print(line)
    clip = res.clip
    planted = int(res.contacts.any(axis=1).sum())
    write_glb(new, args.out, animations=new.animations)
    print(f"wrote {args.out}: clip {clip.name!r}, {clip.n_frames} frames at {clip.fps:g} fps, "
          f"a foot planted in {planted} of them")  # fmt: skip
    return 0


def cmd_export_bvh(args: argparse.Namespace) -> int:
    from drawover.io.bvh_write import write_bvh
    from drawover.io.load import load_character

    if args.out.suffix.lower() != ".bvh":
        raise BadShotError(f"--out {args.out}: export-bvh writes a .bvh file; end it in .bvh")
    c = load_character(args.character)
    clip = c.clip(args.clip, args.fps)
    write_bvh(c, clip, args.out)
    print(f"wrote {args.out}: clip {clip.name!r}, {clip.n_frames} frames at {clip.fps:g} fps, "
          f"{len(c.skeleton.joint_indices)} joints")  # fmt: skip
    return 0


def cmd_export_usd(args: argparse.Namespace) -> int:
    if args.out.suffix.lower() not in (".usdc", ".usda", ".usd"):
        raise BadShotError(f"--out {args.out}: export-usd writes a USD file; end it in .usdc, .usda or .usd")
    return _export_usd(args.input, args.out, args.clip, args.fps)


def _export_usd(source: Path, out: Path, clip: str | None, fps: float | None) -> int:
    from drawover.io.usd_export import export_usd

    try:
        res = export_usd(source, out, bind_clip=clip, fps=fps)
    except ValueError as e:  # a --clip the file does not have
        raise BadShotError(str(e)) from None
    print(f"wrote {res.path}: {res.n_meshes} mesh(es), {res.n_blend_shapes} blend shape(s), {len(res.clips)} "
          f"clip(s) at {res.fps:g} fps, {res.bound_clip!r} bound")  # fmt: skip
    if res.textures:
        print(f"wrote {len(res.textures)} texture(s) to {res.textures[0].parent}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from drawover.demo.run import run_demo

    res = run_demo(args.out, size=args.size, progress=not args.no_progress)
    for line in res:
        print(line)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``drawover`` console script. Returns the exit status."""
    args = build_parser().parse_args(argv)
    handler = {
        "info": cmd_info,
        "render": cmd_render,
        "stylize": cmd_stylize,
        "demo": cmd_demo,
        "edit": cmd_edit,
        "view": view_command.run,
        "fit-pose": cmd_fit_pose,
        "retarget": cmd_retarget,
        "export-bvh": cmd_export_bvh,
        "export-usd": cmd_export_usd,
        "batch": batch_command.run,
        "blender-addon": lambda a: _blender_command().run(a),
    }[args.command]
    try:
        return handler(args)
    except DrawoverError as e:
        print(f"drawover: error: {_one_line(str(e))}", file=sys.stderr)
        return 2
    except OSError as e:  # e.g. an output folder that cannot be written
        where = e.filename or "output"
        print(f"drawover: error: {where}: {e.strerror or e}; check the path and its permissions", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("drawover: interrupted", file=sys.stderr)
        return 130


def _one_line(text: str) -> str:
    return " ".join(text.split())


__all__ = ["main", "build_parser", "BadShotError"]

if __name__ == "__main__":
    sys.exit(main())
