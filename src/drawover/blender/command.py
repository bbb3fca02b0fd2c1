"""``drawover blender-addon --out DIR``: write the Blender extension zip."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("blender-addon", help="write the Blender add-on (an extension zip to install in Blender 4.4+)")
    p.add_argument("--out", type=Path, required=True, help="folder to write drawover-VERSION.zip into")


def run(args: argparse.Namespace) -> int:
    from drawover.blender.build import build_zip

    path = build_zip(args.out)
    print(f"wrote {path} (Blender: Edit › Preferences › Get Extensions › Install from Disk)")
    return 0
