"""``drawover demo``: the demo creature, its dance, the animator's drawings, stylized end to end."""

from __future__ import annotations

import argparse

from drawover.cli.args import out_path, size

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    d = sub.add_parser("demo", help="build the demo creature, its dance, and render it (no input needed)")
    d.add_argument("--out", type=out_path, required=True, help="output folder")
    d.add_argument("--size", type=size, default=(640, 480), help="image size WxH (640x480)")
    d.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from drawover.demo.run import run_demo

    res = run_demo(args.out, size=args.size, progress=not args.no_progress)
    for line in res:
        print(line)
    return 0
