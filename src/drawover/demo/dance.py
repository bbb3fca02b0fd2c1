"""A 4-second seamless cartoon dance loop for the demo creature.

The music is 120 bpm: eight beats in the loop. The creature bounces down on every beat and sways its
weight from foot to foot, stepping in place (left foot up on even beats, right foot on odd ones) with
its feet planted on the floor between steps (two-bone IK in the hips' frame); its hips twist, its
spine and chest sway in an S curve, its head nods on the beat, its arms go from swinging low (t = 0)
to waving overhead (t = 2 s) and back, and its antennae whip after the head with increasing lag
(follow-through). Every curve is a sum of harmonics of the 4-second period, so the loop is seamless;
the last key is set equal to the first.
"""

from __future__ import annotations

import numpy as np

from drawover.errors import BadShotError
from drawover.geometry.transforms import (
    matrix_to_quat,
    quat_multiply,
    quat_to_matrix,
    rotvec_to_quat,
    trs_to_matrix,
)
from drawover.rig.animation import Animation, Channel
from drawover.rig.skeleton import Skeleton

DURATION = 4.0
FPS = 24.0
BPM = 120.0


def _rot(x: np.ndarray | float = 0.0, y: np.ndarray | float = 0.0, z: np.ndarray | float = 0.0) -> np.ndarray:
    """Rotation ``R_y(y) R_x(x) R_z(z)`` (yaw, then pitch, then roll) as ``quat_xyzw``. ``(T,)`` -> ``(T, 4)``."""
    x, y, z = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (x, y, z)))
    o = np.zeros_like(x)
    qy = rotvec_to_quat(np.stack([o, y, o], axis=-1))
    qx = rotvec_to_quat(np.stack([x, o, o], axis=-1))
    qz = rotvec_to_quat(np.stack([o, o, z], axis=-1))
    return quat_multiply(qy, quat_multiply(qx, qz))


def _swing(v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Smallest rotation matrices taking directions ``v`` onto ``u``. ``(T, 3), (T, 3) -> (T, 3, 3)``."""
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    axis = np.cross(v, u)
    s = np.linalg.norm(axis, axis=-1, keepdims=True)
    c = np.sum(v * u, axis=-1, keepdims=True)
    rv = axis / np.maximum(s, 1e-12) * np.arctan2(s, c)
    return quat_to_matrix(rotvec_to_quat(rv))


def _leg_ik(
    G_hips: np.ndarray, hip_local: np.ndarray, a0: np.ndarray, b0: np.ndarray, target: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two-bone IK: thigh and shin local rotations putting the ankle on ``target``, knee bending forward.

    Parameters
    ----------
    G_hips : (T, 4, 4) hips world transforms.
    hip_local : (3,) thigh joint in the hips frame.
    a0, b0 : (3,) rest thigh->knee and knee->ankle vectors.
    target : (T, 3) ankle world positions.

    Returns
    -------
    R_thigh, R_shin : (T, 3, 3) local rotations; R_leg_world : (T, 3, 3) world rotation of the shin.
    """
    Ginv_R = np.swapaxes(G_hips[:, :3, :3], 1, 2)
    u = np.einsum("tij,tj->ti", Ginv_R, target - G_hips[:, :3, 3]) - hip_local  # thigh joint -> target
    la, lb = np.linalg.norm(a0), np.linalg.norm(b0)
    d = np.clip(np.linalg.norm(u, axis=1), abs(la - lb) + 1e-4, 0.999 * (la + lb))
    # |a0 + R_x(beta) b0|^2 = d^2  <=>  A cos(beta) + B sin(beta) = C
    A = a0[1] * b0[1] + a0[2] * b0[2]
    B = a0[2] * b0[1] - a0[1] * b0[2]
    C = 0.5 * (d**2 - la**2 - lb**2) - a0[0] * b0[0]
    R = np.hypot(A, B)
    phi = np.arctan2(B, A)
    beta = phi + np.arccos(np.clip(C / R, -1.0, 1.0))  # the branch that bends the knee forward
    beta = np.where(beta > np.pi, beta - 2 * np.pi, beta)
    o = np.zeros_like(beta)
    R_shin = quat_to_matrix(rotvec_to_quat(np.stack([beta, o, o], axis=-1)))
    v = a0 + np.einsum("tij,j->ti", R_shin, b0)
    R_thigh = _swing(v, u)
    return R_thigh, R_shin, G_hips[:, :3, :3] @ R_thigh @ R_shin


def dance_animation(skeleton: Skeleton, duration: float = DURATION, fps: float = FPS) -> Animation:
    """The creature's dance as LINEAR keyframe channels (rotations ``quat_xyzw``, root translation).

    Parameters
    ----------
    skeleton : Skeleton
        The skeleton of :func:`drawover.demo.creature.build_creature` (identity rest rotations, joint
        names ``hips``, ``spine``, ``chest``, ``neck``, ``head``, ``antenna1_L`` ... ``foot_R``).
    duration : float
        Loop length in seconds (the beat pattern scales with it).
    fps : float
        Key rate; keys at ``k / fps`` for ``k = 0 .. duration * fps``.

    Returns
    -------
    Animation
        ``"dance"``; the first and last keys of every channel are equal.
    """
    try:
        ix = {name: skeleton.index(name) for name in _NAMES}
    except KeyError as e:
        raise BadShotError(f"dance_animation: the skeleton has no joint {e.args[0]!r}; use the demo creature") from None
    n_keys = int(round(duration * fps)) + 1
    t = np.arange(n_keys) / fps
    b = t * (8.0 / duration)  # beats: 8 per loop (120 bpm at 4 s)
    pb = np.pi * b  # half a step cycle per beat
    slow = 2 * np.pi * t / duration  # one cycle per loop
    up = 0.5 - 0.5 * np.cos(slow)  # 0 at t = 0 (arms low), 1 at the middle (arms overhead)
    rot: dict[str, np.ndarray] = {}

    # --- root: bounce down on every beat, sway over the standing foot ------------------------------------------
    root_t = np.zeros((n_keys, 3))
    root_t[:, 0] = -0.045 * np.sin(pb)
    root_t[:, 1] = -0.03 - 0.035 * (0.5 + 0.5 * np.cos(2 * pb))
    root_t[:, 2] = 0.015 * np.sin(2 * pb)
    root_t += skeleton.rest_translation[ix["root"]]
    rot["hips"] = _rot(x=0.05 * np.sin(2 * pb), y=0.22 * np.sin(slow) + 0.08 * np.sin(pb), z=0.09 * np.sin(pb))
    rot["spine"] = _rot(x=-0.04 * np.sin(2 * pb - 0.5), z=-0.10 * np.sin(pb - 0.4))
    rot["chest"] = _rot(x=-0.03 * np.sin(2 * pb - 0.8), y=-0.10 * np.sin(pb - 0.3), z=-0.07 * np.sin(pb - 0.8))
    rot["neck"] = _rot(x=0.06 * np.sin(2 * pb - 1.0), z=0.05 * np.sin(pb - 1.1))
    head_roll = 0.12 * np.sin(pb - 1.3)
    head_nod = 0.12 * np.sin(2 * pb - 1.2)
    rot["head"] = _rot(x=head_nod, y=0.12 * np.sin(slow + 0.5), z=head_roll)

    # --- antennae: whip after the head, each segment later and wider ---------------------------------------------
    for s, sx in (("_L", 1.0), ("_R", -1.0)):
        for k in (1, 2, 3):
            lag = 0.7 * k
            amp = 0.16 + 0.1 * k
            rot[f"antenna{k}{s}"] = _rot(
                x=0.12 * k * np.sin(2 * pb - 1.2 - lag) - 0.05,
                z=-amp * np.sin(pb - 1.3 - lag) + sx * 0.06 * np.sin(2 * pb - lag),
            )

    # --- arms: low swing at t = 0 blending into overhead waving at t = 2 s ----------------------------------------
    wave = np.sin(pb - 0.3)
    for s, sx in (("_L", 1.0), ("_R", -1.0)):
        raise_ = 0.15 + 1.75 * up + 0.30 * up * wave * sx + 0.12 * (1 - up) * np.sin(2 * pb)
        swing = (1 - up) * 0.55 * np.sin(pb) * sx  # opposite to the legs
        rot["shoulder" + s] = _rot(z=sx * (0.10 * up + 0.05 * np.sin(2 * pb)))
        rot["upper_arm" + s] = _rot(x=-swing - 0.15 * up, z=sx * raise_)
        bend = 0.35 + 0.45 * (0.5 + 0.5 * np.sin(pb - 1.0 + sx * 0.5)) * (0.4 + 0.6 * up)
        rot["forearm" + s] = _rot(y=-sx * 0.3 * up, z=sx * bend)
        rot["hand" + s] = _rot(x=0.2 * (1 - up) * np.sin(pb - 1.6), z=sx * (0.2 + 0.45 * up * np.sin(2 * pb - 1.8)))

    # --- legs: step in place; feet planted between steps (IK in the hips frame) -------------------------------------
    R_root = np.eye(3)
    G_root = np.broadcast_to(np.eye(4), (n_keys, 4, 4)).copy()
    G_root[:, :3, :3] = R_root
    G_root[:, :3, 3] = root_t
    G_hips = G_root @ trs_to_matrix(skeleton.rest_translation[ix["hips"]], rot["hips"], np.ones(3))
    world_rest = _rest_world(skeleton)
    for s, sx, phase in (("_L", 1.0, 0.0), ("_R", -1.0, np.pi)):
        thigh, shin, foot = ix["thigh" + s], ix["shin" + s], ix["foot" + s]
        step = np.maximum(0.0, np.sin(pb - phase)) ** 2  # 0 on the floor, 1 at the top of the step
        target = np.broadcast_to(world_rest[foot], (n_keys, 3)).copy()
        target[:, 1] += 0.10 * step
        target[:, 2] += 0.03 * step
        a0 = skeleton.rest_translation[shin]
        b0 = skeleton.rest_translation[foot]
        R_thigh, R_shin, R_leg = _leg_ik(G_hips, skeleton.rest_translation[thigh], a0, b0, target)
        yaw = 0.5 * 0.22 * np.sin(slow) + sx * 0.05
        R_foot_world = quat_to_matrix(_rot(x=-0.35 * step, y=yaw))
        rot["thigh" + s] = matrix_to_quat(R_thigh)
        rot["shin" + s] = matrix_to_quat(R_shin)
        rot["foot" + s] = matrix_to_quat(np.swapaxes(R_leg, 1, 2) @ R_foot_world)

    channels = [Channel(ix["root"], "translation", "LINEAR", t.copy(), _loop(root_t))]
    for name in _NAMES:
        if name in rot:
            q = quat_multiply(skeleton.rest_rotation[ix[name]], rot[name])
            q = np.where(np.sum(q * q[:1], axis=-1, keepdims=True) < 0, -q, q)  # one hemisphere
            channels.append(Channel(ix[name], "rotation", "LINEAR", t.copy(), _loop(q)))
    return Animation(name="dance", channels=tuple(channels))


def _loop(values: np.ndarray) -> np.ndarray:
    """Set the last key equal to the first (the curves are periodic; this removes rounding)."""
    out = np.array(values, dtype=np.float64, copy=True)
    out[-1] = out[0]
    return out


def _rest_world(skeleton: Skeleton) -> np.ndarray:
    """World rest positions of all nodes. ``(J, 3)``."""
    from drawover.rig.fk import global_transforms

    L = trs_to_matrix(skeleton.rest_translation, skeleton.rest_rotation, skeleton.rest_scale)[None]
    return global_transforms(skeleton, L)[0, :, :3, 3]


_NAMES = ("root", "hips", "spine", "chest", "neck", "head") + tuple(
    f"{n}{s}"
    for s in ("_L", "_R")
    for n in ("antenna1", "antenna2", "antenna3", "shoulder", "upper_arm", "forearm", "hand", "thigh", "shin", "foot")
)
