"""``drawover stylize``: a shot to stylized.glb, frames, preview.mp4 and report.json (a folder written as a set)."""

from __future__ import annotations

import argparse
from pathlib import Path

from drawover.cli.args import out_path
from drawover.cli.signals import stop_cleanly

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    st = sub.add_parser("stylize", help="stylize a shot: stylized.glb, frames, preview.mp4, report.json")
    st.add_argument("shot", type=Path, help="shot file (drawover.shot/1 JSON)")
    st.add_argument("--out", type=out_path, required=True,
                    help="output folder: new, empty or an earlier stylize's (replaced as a whole at the end)")
    st.add_argument("--no-render", action="store_true", help="skip frames and preview.mp4")
    st.add_argument("--no-progress", action="store_true", help="no progress bar")
    st.add_argument("--usd", action="store_true", help="also write stylized.usdc (UsdSkel) beside stylized.glb")


def run(args: argparse.Namespace) -> int:
    from drawover.stylize.run import run_shot

    with stop_cleanly():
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
