"""A made-up :class:`~drawover.stylize.pose_fit.PoseFit` for the CLI and editor tests: a fit with flags and depth
alternatives, answered at once and the same every time, where running the real fit would be slow or would not
give a partial fit on demand."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from drawover.stylize.pose_fit import PoseAlternative, PoseFit
from drawover.stylize.pose_parts import PartFlag


def alternative(flipped: str, joints: Mapping[str, Sequence[float]], root_offset=(0.0, 0.0, 0.0),
                residual_px: float = 1.3, prior_cost: float = 0.8) -> PoseAlternative:  # fmt: skip
    """A depth alternative with these rotation vectors."""
    return PoseAlternative({n: np.asarray(v, float) for n, v in joints.items()}, np.asarray(root_offset, float),
                           residual_px, prior_cost, flipped)  # fmt: skip


def fake_pose_fit(joints: Mapping[str, Sequence[float]], flags: Sequence[PartFlag] = (),
                  alternatives: Sequence[PoseAlternative] = (), root_offset=(0.0, 0.0, 0.0)) -> PoseFit:  # fmt: skip
    """A converged fit to ``joints`` (rotation vectors) whose message reads as the real fit's does."""
    blocking = "; ".join(f.describe() for f in flags if f.kind == "unexplained")  # as PoseFit.partial counts
    msg = f"fitted {len(joints)} joint(s): residual 4.00 px -> 1.20 px"
    msg = f"partly {msg}; not explained: {blocking}" if blocking else msg
    return PoseFit(None, {n: np.asarray(v, float) for n, v in joints.items()}, np.asarray(root_offset, float), 4.0,
                   1.2, True, msg, 10, 0.01, flags=tuple(flags), alternatives=tuple(alternatives),
                   prior_cost=0.5)  # fmt: skip


def patch_fit_pose(monkeypatch, fit: PoseFit) -> list[dict]:
    """Make :func:`drawover.stylize.pose_fit.fit_pose` answer ``fit``; returns the list its calls' keywords go to."""
    calls: list[dict] = []

    def fake(character, clip, frame, camera, drawing, **kw):
        calls.append({"frame": frame, **kw})
        return fit

    monkeypatch.setattr("drawover.stylize.pose_fit.fit_pose", fake)
    return calls
