"""The pose fit's solver: a plain Levenberg–Marquardt, and a coarse-to-fine driver that takes it as a callable.

**Levenberg–Marquardt** on the normal equations ``(JᵀWJ + Λ + μ diag) δ = −(JᵀWr + Λx)`` of an objective
(:class:`~.pose_objective.PoseObjective`: ``evaluate`` gives the robust cost and what ``normal`` needs), a step
accepted only where the cost falls (``μ`` shrinks on success, grows on failure). An accepted step's evaluation
gives the next normal equations (no second evaluation at the same point). Parameters outside ``free`` stay where
they are (their rows and columns are taken out of the system).

**Coarse to fine.** Visibility changes with the pose, so at each level the driver re-extracts the visible lines
(the line points are then held fixed through a few LM steps), for a number of outer iterations or until the cost
stops falling; then the next, finer level. A pose far from the drawing is pulled by broad, smooth distances first
and refined on sharp ones last.

**Schedules** (:func:`schedules`). Which coarse level leads to the right basin depends on the pose (a limb swung
far out needs a very coarse view; a body whose parts overlap is better served by a finer one), so the default
gives three coarse starts — 1/8 then 1/4, 1/4 alone, 1/2 alone, for a 320×240 image — and a shared tail of finer
levels to full size. The scales are of a 320×240 picture: at 640×480 each is doubled and the tail runs 1/4, 1/2, 1
(the basin is a share of the picture, not a number of pixels; measured, absolute scales lost the Fox's head and
the Knight's arm at 640×480 that they found at 320×240).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from drawover.stylize.pose_objective import FIT_SPACING_PX, MIN_LINE_POINTS

__all__ = ["PoseFitStopped", "coarse_to_fine", "levenberg_marquardt", "schedules"]

REFERENCE_DIAG_PX = 400.0  # the default schedules are in scales of a 320x240 image


class PoseFitStopped(Exception):
    """The fit's ``should_stop`` said stop (the editor's user cancelled it): no result, nothing written."""


def levenberg_marquardt(objective, ev, ln, lv, mu: float, steps: int, clamp: Callable, free: np.ndarray | None):
    """Up to ``steps`` accepted LM steps from the evaluation ``ev`` with the line points ``ln`` at level ``lv``.

    Parameters
    ----------
    objective : PoseObjective
    ev : _Eval
        ``objective.evaluate`` at the start.
    ln, lv
        The held line points and the level.
    mu : float
        Damping to start with.
    steps : int
    clamp : callable ``x -> x``
        Projection of a trial point onto the allowed parameters.
    free : (n,) bool, optional
        Which parameters may move (default all).

    Returns
    -------
    ev : _Eval
        The evaluation at the last accepted point.
    n_steps : int
        Trial steps evaluated.
    mu : float
        The damping reached.
    """
    n_steps = 0
    for _ in range(int(steps)):
        Hm, gv = objective.normal(ev, lv)
        if free is not None:
            fixed = ~free
            Hm[fixed, :] = 0.0
            Hm[:, fixed] = 0.0
            Hm[fixed, fixed] = 1.0
            gv[fixed] = 0.0
        D = np.maximum(np.diag(Hm).copy(), 1e-9)
        accepted = False
        for _ in range(6):
            try:
                delta = np.linalg.solve(Hm + mu * np.diag(D), -gv)
            except np.linalg.LinAlgError:
                mu *= 10.0
                continue
            ev_new = objective.evaluate(clamp(ev.x + delta), ln, lv)
            n_steps += 1
            if ev_new is not None and ev_new.cost < ev.cost:
                ev, mu, accepted = ev_new, max(mu / 3.0, 1e-7), True
                break
            mu *= 4.0
        if not accepted:
            break
    return ev, n_steps, mu


def coarse_to_fine(objective, x: np.ndarray, schedule: Sequence[tuple[int, int]], mu: float = 1e-2, *,
                   steps: int = 4, clamp: Callable = lambda x: x, free: np.ndarray | None = None,
                   solver: Callable = levenberg_marquardt,
                   should_stop: Callable[[], bool] | None = None) -> tuple[np.ndarray, int, list, float]:  # fmt: skip
    """Run ``solver`` over the levels of ``schedule`` (``(scale, outer iterations)`` pairs), coarse to fine.

    ``should_stop`` (optional) is asked before each outer iteration; when it answers True the driver raises
    :class:`PoseFitStopped` (a cancelled fit stops within one iteration, tens of milliseconds).

    Returns
    -------
    x : (n,) float
        The parameters reached.
    n_steps : int
        Trial steps evaluated.
    history : list of (scale, cost at the start of an outer iteration, cost at its end)
    mu : float
        The damping reached (a later refinement continues from it).
    """
    n_steps, hist = 0, []
    x = np.asarray(x, np.float64)
    for s, n_outer in schedule:
        lv = objective.level(int(s))
        for _ in range(int(n_outer)):
            if should_stop is not None and should_stop():
                raise PoseFitStopped("the pose fit was stopped")
            ln = objective.lines(x, int(s), max(1.0, FIT_SPACING_PX / s))
            if len(ln.vertex) < MIN_LINE_POINTS:
                break
            ev = objective.evaluate(x, ln, lv)
            if ev is None:
                break
            start_cost = ev.cost
            ev, k, mu = solver(objective, ev, ln, lv, mu, steps, clamp, free)
            n_steps += k
            x = ev.x
            hist.append((int(s), start_cost, ev.cost))
            if start_cost - ev.cost < 1e-4 * max(start_cost, 1e-9):
                break
    return x, n_steps, hist, mu


def schedules(levels, outer, W: int, H: int) -> tuple[list[list[tuple[int, int]]], list[tuple[int, int]]]:
    """Coarse-to-fine plans as ``(starts, tail)``: alternative coarse prefixes and the shared finer levels.

    Each is a list of ``(scale, outer iterations)``. ``levels`` (with ``outer``, default 4 at the coarsest and 3 at
    the others) gives one plan; None the default of the module notes.
    """
    if levels is not None:
        lv = [int(s) for s in levels]
        out = list(outer) if outer is not None else [4] + [3] * (len(lv) - 1)
        plan = list(zip(lv, out, strict=False))
        return [plan[:-1]], plan[-1:]
    f = int(2 ** max(0, round(np.log2(np.hypot(W, H) / REFERENCE_DIAG_PX))))
    tail = [(2**k, 3) for k in range(int(np.log2(2 * f)), -1, -1)]
    return [[(8 * f, 2), (4 * f, 4)], [(4 * f, 4)], [(2 * f, 4)]], tail
