"""``drawover edit``: the draw-over editor, a local web app, on a shot or a new shot of a character."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    e = sub.add_parser("edit", help="open the draw-over editor in your browser (a local web app)")
    e.add_argument("input", type=Path, help="shot .json to edit, or a character .glb/.gltf/.bvh to start a new shot")
    e.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this computer only)")
    e.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 picks a free one)")


def run(args: argparse.Namespace) -> int:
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
