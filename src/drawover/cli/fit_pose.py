"""``drawover fit-pose``: fit an example's pose to its drawing; print the offsets, its flags and depth alternatives,
or write them into the shot."""

from __future__ import annotations

import argparse
from pathlib import Path

from drawover.errors import BadShotError

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    f = sub.add_parser("fit-pose", help="fit an example's pose to its drawing; print (or --write) the offsets")
    f.add_argument("shot", type=Path, help="shot file (drawover.shot/1 JSON)")
    f.add_argument("--example", type=int, required=True, help="index K of the example (0 = the first)")
    f.add_argument("--joints", default=None, help="comma-separated joint names to fit (default: every skin joint)")
    f.add_argument("--write", action="store_true",
                   help="write the fitted offsets into the example's pose (not for a partly fitted pose)")  # fmt: skip
    f.add_argument("--alternative", type=int, default=None, metavar="N",
                   help="print (with --write: write) the fit's depth alternative N instead of the fit")  # fmt: skip


def run(args: argparse.Namespace) -> int:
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
