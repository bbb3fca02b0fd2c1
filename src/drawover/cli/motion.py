"""``drawover retarget`` and ``drawover export-bvh``: motion capture onto a character, and a clip out as BVH."""

from __future__ import annotations

import argparse
from pathlib import Path

from drawover.cli.args import fps
from drawover.errors import BadShotError

__all__ = ["add_parser", "run_export_bvh", "run_retarget"]


def add_parser(sub) -> None:
    rt = sub.add_parser("retarget", help="play a BVH motion on a rigged character: OUT.glb with its skin and the clip")
    rt.add_argument("motion", type=Path, help=".bvh motion capture (or a .glb/.gltf whose first clip is the motion)")
    rt.add_argument("character", type=Path, help=".glb/.gltf humanoid character that plays it")
    rt.add_argument("--out", type=Path, required=True, help="output .glb: the character's skin and the new clip")
    rt.add_argument("--map", type=Path, default=None, help='JSON {"motion joint": "character joint" or null} overrides')
    rt.add_argument("--clip-name", default=None, help="name of the new clip (default: the motion's file name)")
    rt.add_argument("--fps", type=fps, default=None, help="frame rate to sample the motion at (default: its own)")
    rt.add_argument("--no-plant", action="store_true", help="do not hold the feet still during foot contacts")
    eb = sub.add_parser("export-bvh", help="write a character's clip as BVH motion capture")
    eb.add_argument("character", type=Path, help=".glb/.gltf (or .bvh) character file")
    eb.add_argument("--out", type=Path, required=True, help="output .bvh file")
    eb.add_argument("--clip", default=None, help="clip name or index (default: the first)")
    eb.add_argument("--fps", type=fps, default=24.0, help="frames per second to sample the clip at (24)")


def run_retarget(args: argparse.Namespace) -> int:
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


def run_export_bvh(args: argparse.Namespace) -> int:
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
