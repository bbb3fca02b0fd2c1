"""``drawover render``: a clip to PNG frames and an MP4 (a folder written as a set), or one frame of a shot to
draw over."""

from __future__ import annotations

import argparse
from pathlib import Path

from drawover.cli.args import fps, out_path, size
from drawover.cli.signals import stop_cleanly
from drawover.errors import BadShotError

__all__ = ["RENDER_MANIFEST", "add_parser", "run"]


def add_parser(sub) -> None:
    r = sub.add_parser("render", help="render a clip to PNG frames and an MP4, or one frame of a shot to draw over")
    r.add_argument("input", type=Path, help=".glb, .gltf or .bvh file, or a shot .json")
    r.add_argument("--frame", type=int, default=None, help="shot input: the frame to render (with its pose edits)")
    r.add_argument("--clip", default=None, help="clip name or index (default: the first)")
    r.add_argument("--frames", default=None, help="inclusive frame range A:B at --fps (default: all)")
    r.add_argument("--fps", type=fps, default=24.0, help="frames per second to sample the clip at (24)")
    r.add_argument("--camera", default="auto", help="'auto' (three-quarter front view) or a glTF camera name/index")
    r.add_argument("--size", type=size, default=(640, 480), help="image size WxH (640x480)")
    r.add_argument("--lines-only", action="store_true", help="black lines on white, for drawing over")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--out", type=out_path, required=True,
                   help="output folder: frames/, INPUT.mp4, render.json; new, empty or an earlier render's "
                        "(replaced as a whole). Shot input: the PNG file")  # fmt: skip


RENDER_MANIFEST = "render.json"


def _render_outputs():
    """What a folder of ``drawover render`` holds: ``frames/``, ``INPUT.mp4`` and ``render.json`` (written last)."""
    import re

    from drawover.io.files import OutputKind

    return OutputKind("drawover render", RENDER_MANIFEST, "drawover.render/1", re.compile(r"[^/]+\.mp4"))


def run(args: argparse.Namespace) -> int:
    from drawover.io.files import check_output_folder

    shot = args.input.suffix.lower() == ".json"
    if not shot:
        check_output_folder(args.out, _render_outputs())  # before any work
    with stop_cleanly():  # so that not even a PNG's temporary is left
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
