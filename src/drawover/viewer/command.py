"""``drawover view OUT.glb``: the command's arguments and handler (docs/viewer.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    """Add the ``view`` command to the CLI's subparsers ``sub``."""
    v = sub.add_parser("view", help="look at a stylized.glb in 3D in your browser: orbit, clips, drawings, camera")
    v.add_argument("input", type=Path, help="the .glb to show, e.g. the stylized.glb that stylize wrote")
    v.add_argument("--shot", type=Path, default=None,
                   help="the shot whose camera to show as a frustum (default: the one report.json beside the file "
                        "names)")  # fmt: skip
    v.add_argument("--port", type=int, default=0, help="port on 127.0.0.1 (default 0: a free one)")
    v.add_argument("--no-browser", action="store_true", help="print the address without opening a browser")


def run(args: argparse.Namespace) -> int:
    """Serve the viewer of ``args.input`` until Ctrl+C. Returns the exit status (bad input raises DrawoverError)."""
    from drawover.viewer.scene import open_result
    from drawover.viewer.server import serve

    if not 0 <= args.port <= 65535:
        from drawover.errors import BadShotError

        raise BadShotError(f"--port {args.port}: give a port from 1 to 65535, or 0 for a free one")
    result = open_result(args.input, args.shot)
    serve(result, port=args.port, open_browser=not args.no_browser, announce=lambda line: print(line, flush=True))
    return 0
