"""``drawover export-usd``: a character and its clips as USD (UsdSkel), the drawings as blend shapes."""

from __future__ import annotations

import argparse
from pathlib import Path

from drawover.cli.args import fps
from drawover.errors import BadShotError

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    u = sub.add_parser("export-usd", help="write a .glb/.gltf character and its clips as USD (UsdSkel)")
    u.add_argument("input", type=Path, help=".glb/.gltf character, e.g. the stylized.glb that stylize wrote")
    u.add_argument("--out", type=Path, required=True, help="output .usdc (or .usda / .usd)")
    u.add_argument("--clip", default=None, help="clip bound to the skeleton (default: 'stylized', else the last)")
    u.add_argument("--fps", type=fps, default=None, help="frames per second to sample the clips at "
                   "(default: the bound clip's key rate)")  # fmt: skip


def run(args: argparse.Namespace) -> int:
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
