"""Foot contacts of a motion (when a foot is down and still) and where a retargeted foot is planted.

Decisions, written once
-----------------------
Contact
    A foot joint (the ankle) is in contact at a frame when it is within ``height_tol`` of its own
    ground level (the 5th percentile of its heights over the clip: captures are rarely at exactly
    y = 0, and a heel joint sits above the floor) and its horizontal speed is under ``speed_tol``;
    both tolerances are fractions of the leg length (per second for the speed), so a child and a
    giant are judged alike. Runs shorter than ``min_frames`` are dropped and gaps as short are filled,
    so one noisy frame neither plants nor lifts a foot.
Plant
    During a contact run the retargeted foot is held at one point: the mean of where the retarget put
    it over the run (the point the motion was near, so the leg can reach it). Around each run the goal
    blends back to the free foot over ``blend`` seconds, so the foot eases in and out instead of popping.
Skate
    The skate of a foot is its mean horizontal speed over the contact frames (world units per second),
    measured between consecutive frames that are both in contact.
"""

from __future__ import annotations

import numpy as np

__all__ = ["contact_runs", "detect_contacts", "plant_goals", "skate"]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` of every run of True in a 1-D mask."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def contact_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` frame ranges of the contact runs of one foot."""
    return _runs(mask)


def detect_contacts(
    positions: np.ndarray,
    fps: float,
    leg_length: float,
    *,
    height_tol: float = 0.08,
    speed_tol: float = 0.5,
    min_frames: int | None = None,
) -> np.ndarray:
    """Contact frames of each foot from its world positions.

    Parameters
    ----------
    positions : (T, F, 3) float
        World positions of F foot joints over T frames (+Y up).
    fps : float
        Frames per second.
    leg_length : float
        Hip-to-ankle length in the positions' units (sets the tolerances' scale).
    height_tol : float
        Height above the foot's ground level, as a fraction of ``leg_length``.
    speed_tol : float
        Horizontal speed, as a fraction of ``leg_length`` per second.
    min_frames : int, optional
        Shortest run kept and longest gap filled; default 0.05 s worth of frames (at least 2).

    Returns
    -------
    (T, F) bool
    """
    p = np.asarray(positions, dtype=np.float64)
    T = p.shape[0]
    if T == 0:
        return np.zeros(p.shape[:2], dtype=bool)
    ground = np.percentile(p[..., 1], 5, axis=0)  # (F,)
    low = p[..., 1] - ground < height_tol * leg_length
    if T > 1:
        v = np.linalg.norm(np.diff(p[..., [0, 2]], axis=0), axis=-1) * fps  # (T-1, F)
        speed = np.concatenate([v[:1], 0.5 * (v[1:] + v[:-1]), v[-1:]], axis=0)  # centred
    else:
        speed = np.zeros(p.shape[:2])
    mask = low & (speed < speed_tol * leg_length)
    k = max(2, round(0.05 * fps)) if min_frames is None else int(min_frames)
    for f in range(mask.shape[1]):  # a loop over feet; the runs of each are few
        col = mask[:, f]
        for s, e in _runs(~col):  # fill short gaps between contacts
            if 0 < s and e < T and e - s < k:
                col[s:e] = True
        for s, e in _runs(col):  # drop short contacts
            if e - s < k:
                col[s:e] = False
    return mask


def plant_goals(
    free: np.ndarray, contacts: np.ndarray, fps: float, blend: float = 0.1
) -> tuple[np.ndarray, np.ndarray]:
    """Where each foot is held, and how strongly, frame by frame.

    Parameters
    ----------
    free : (T, F, 3) float
        Foot positions before planting.
    contacts : (T, F) bool
    fps : float
    blend : float
        Seconds over which the hold fades in before and out after a contact run.

    Returns
    -------
    goal : (T, F, 3) float
        The run's plant point inside and near a run, the free position elsewhere.
    weight : (T, F) float
        1 inside a run, easing to 0 over ``blend`` seconds around it.
    """
    free = np.asarray(free, dtype=np.float64)
    T, F = contacts.shape
    goal = free.copy()
    weight = np.zeros((T, F))
    nb = max(1, round(blend * fps))
    t = np.arange(T)
    for f in range(F):  # a loop over feet and their runs (a few per second)
        best = np.full(T, np.inf)
        for s, e in _runs(contacts[:, f]):
            point = free[s:e, f].mean(axis=0)
            dist = np.maximum(np.maximum(s - t, t - (e - 1)), 0)  # frames from the run
            w = np.clip(1.0 - dist / (nb + 1), 0.0, 1.0)
            w = w * w * (3 - 2 * w)  # smoothstep: no kink where the hold starts
            take = (dist < best) & (w > 0)
            goal[take, f] = point
            weight[take, f] = w[take]
            best = np.where(take, dist, best)
    return goal, weight


def skate(positions: np.ndarray, contacts: np.ndarray, fps: float) -> float:
    """Mean horizontal speed of the feet over consecutive contact frames (units per second); 0 without any.

    Parameters
    ----------
    positions : (T, F, 3) float
    contacts : (T, F) bool
    fps : float
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.shape[0] < 2:
        return 0.0
    both = contacts[1:] & contacts[:-1]
    if not both.any():
        return 0.0
    v = np.linalg.norm(np.diff(p[..., [0, 2]], axis=0), axis=-1) * fps
    return float(v[both].mean())
