"""The ``drawover`` command line. Thin: it parses options and calls library functions.

One module per command (or pair of commands), each with ``add_parser(sub)`` and a handler ``run(args) -> int``
that imports what it needs when it runs, so starting the command stays quick; this module puts them together.
Every :class:`~drawover.errors.DrawoverError` is printed as one line on stderr, exit status 2. ``stylize`` and
``render`` write their folder as a set (:func:`drawover.io.files.output_set`); Ctrl-C or SIGTERM while they run
deletes the half-written folder and exits 130 or 143 with one line (:mod:`~drawover.cli.signals`).
"""

from __future__ import annotations

import argparse
import sys

from drawover.batch import command as batch_command  # its parser; it imports dask only when run
from drawover.cli import demo, edit, export_usd, fit_pose, info, motion, render, stylize
from drawover.cli.args import Parser
from drawover.cli.signals import stop_cleanly
from drawover.errors import BadShotError, DrawoverError
from drawover.viewer import command as view_command  # argparse only: the server is imported when run

_stop_cleanly = stop_cleanly  # the name the signal tests use


def _blender_command():
    from drawover.blender import command

    return command


def _version() -> str:
    from drawover import __version__

    return f"drawover {__version__}"


def build_parser() -> argparse.ArgumentParser:
    """The ``drawover`` parser with every command."""
    p = Parser(prog="drawover", description="Turn 2D draw-overs into 3D animation.")
    p.add_argument("--version", action="version", version=_version())
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for module in (info, render, stylize, demo, edit, view_command, fit_pose, motion, export_usd, batch_command):
        module.add_parser(sub)
    _blender_command().add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``drawover`` console script. Returns the exit status."""
    args = build_parser().parse_args(argv)
    handler = {
        "info": info.run,
        "render": render.run,
        "stylize": stylize.run,
        "demo": demo.run,
        "edit": edit.run,
        "view": view_command.run,
        "fit-pose": fit_pose.run,
        "retarget": motion.run_retarget,
        "export-bvh": motion.run_export_bvh,
        "export-usd": export_usd.run,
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
