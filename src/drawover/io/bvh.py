"""Biovision BVH motion capture: skeleton, clip and a generated body.

A BVH file has a ``HIERARCHY`` (``ROOT``/``JOINT``/``End Site`` blocks with ``OFFSET`` and
``CHANNELS``) and a ``MOTION`` block (``Frames:``, ``Frame Time:``, then one line of channel values per
frame). :func:`read_bvh` turns it into drawover's frame (right-handed, +Y up, metres, radians,
seconds, ``quat_xyzw``); :func:`load_bvh` adds a generated body so the result is a :class:`Character`.

Decisions, written once
-----------------------
Rotations
    A joint's rotation channels are intrinsic Euler angles in degrees, applied in the order they are
    listed: ``Zrotation Xrotation Yrotation`` is ``R = R_Z @ R_X @ R_Y``. Orders may differ between
    joints; each order is converted for all its joints and frames at once.
Positions
    The root's position channels *replace* its OFFSET (they hold where the root is, as in Blender's and
    three.js's readers); the OFFSET skeleton with identity rotations is the rest pose. Position channels
    on a non-root joint are used as its local translation only when they stay close to its OFFSET
    (every frame within ``0.5 * |OFFSET| + 0.05 * rest height``); otherwise they are ignored and the
    OFFSET is used (``frontkick001.bvh`` stores *world* positions on ``thorax``/``head``). Ignored
    joints are listed in :attr:`BvhInfo.ignored_position_channels`.
Rest pose (``rest="auto"``)
    The BVH rest pose is the OFFSET skeleton with identity rotations, and that is what the skeleton
    holds, except when that pose is not a standing figure: some exporters (Rokoko's Mixamo preset,
    ``jesse_dance.bvh``) write bone-aligned offsets that only make a body together with the
    rotations, so the identity pose is a zig-zag along X. When the OFFSET pose's extent along Y and Z
    is under 0.6 times that of the clip's mean pose (per joint the chordal mean of its rotations,
    root identity), the mean pose becomes the rest (``BvhInfo.rest_pose == "mean"``). Only the rest
    rotations change; the animated rotations are the file's, so the motion is identical.
End Sites
    Kept as leaf nodes with ``is_joint=False`` named ``<parent>_end`` (so a body can reach the tips of
    hands, feet and head); they have no channels and ``source_index = -1``.
Units (``units="auto"``)
    The rest height H is the vertical extent (along the file's up axis) of the rest pose,
    End Sites included. The known units metres (1), centimetres (0.01), CMU ASF units (0.056444, the
    cgspeed releases), inches (0.0254) and millimetres (0.001) are tried; the one that makes the
    figure 1.3 to 2.1 m tall is used (those windows never overlap, so at most one fits). If none
    fits, the file's unit is unknown and the figure is scaled to a nominal 1.7 m tall
    (``units="normalised"``). The rule assumes a human-sized figure; for anything else pass ``units``.
Up axis (``up="auto"``)
    Only +Y and +Z are recognised. Bones of the spine and legs run along the up axis in any rest
    pose, arms (T-pose) along X and feet along the forward axis, so the axis (Y or Z) with the larger
    sum of ``|component|`` over the rest pose's bone vectors is taken as up. A Z-up file is converted by the
    change of axes ``C`` = rotation of -90 degrees about X (``(x, y, z) -> (x, z, -y)``), applied by
    conjugating the whole skeleton: offsets and positions ``p' = C p`` and every local rotation
    ``R' = C R C^T``, so world transforms become ``C G C^T`` and the motion is the same up to axes.
Frame time
    Files write the frame time rounded (``.0083333``). When the written value equals ``1/n`` for a
    whole frame rate ``n`` to the digits written, ``1/n`` is used (so the clip samples to exactly
    ``Frames`` frames at ``n`` fps); otherwise the value as written. Keys lie at ``k * frame_time``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drawover.errors import file_error
from drawover.geometry.transforms import quat_multiply, quat_normalize, trs_to_matrix
from drawover.io.bvh_parse import Node, parse_bvh
from drawover.rig.animation import Animation, Channel
from drawover.rig.character import Character, default_name
from drawover.rig.fk import global_transforms
from drawover.rig.skeleton import Skeleton

__all__ = ["BvhInfo", "UNIT_SCALES", "euler_to_quat", "load_bvh", "read_bvh", "rest_world_transforms"]

#: Metres per file unit of the units ``read_bvh`` knows by name.
UNIT_SCALES: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "cmu": 0.056444,
    "inch": 0.0254,
    "mm": 0.001,
}
_AUTO_UNITS = ("m", "cm", "cmu", "inch", "mm")
_HEIGHT_WINDOW = (1.3, 2.1)  # metres: plausible standing height of an adult human
_NOMINAL_HEIGHT = 1.7  # metres, for files of unknown units

_POSITION_AXES = {"xposition": 0, "yposition": 1, "zposition": 2}
_ROTATION_AXES = {"xrotation": "X", "yrotation": "Y", "zrotation": "Z"}

#: Change of axes from a Z-up file to drawover's Y-up frame: -90 degrees about X.
C_YUP_FROM_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class BvhInfo:
    """What :func:`read_bvh` found in a file and what it decided.

    Attributes
    ----------
    path : pathlib.Path
    n_frames : int
        Number of frames T (as ``Frames:`` says and the motion block holds).
    frame_time : float
        Seconds between frames used for the keys (``1/fps`` when the written value is a rounded
        ``1/n``, see the module notes).
    frame_time_written : float
        ``Frame Time:`` as written in the file.
    unit_scale : float
        Metres per file unit that was applied.
    units : str
        ``"m"``, ``"cm"``, ``"cmu"``, ``"inch"``, ``"mm"``, ``"normalised"`` (unknown unit, scaled to a
        1.7 m figure) or ``"custom"`` (a number given by the caller).
    units_auto : bool
        True when the unit was chosen by the auto rule.
    up_axis : str
        The file's up axis, ``"y"`` or ``"z"`` (the result is always Y-up).
    up_auto : bool
        True when the up axis was detected.
    rest_pose : str
        ``"offsets"`` or ``"mean"``: which pose the skeleton's rest rotations hold.
    file_rest_height : float
        Vertical extent of the rest pose in file units.
    rest_height : float
        The same in metres after conversion.
    channels : tuple of (str, str)
        For every column of the motion block, the joint name and channel name (``"Zrotation"``).
    rotation_orders : tuple of (str, str)
        Joint name and its Euler order (e.g. ``"ZXY"``) for every joint with rotation channels.
    ignored_position_channels : tuple of str
        Non-root joints whose position channels were ignored (far from their OFFSET).
    notes : tuple of str
        Human-readable account of the unit, axis and channel decisions.
    """

    path: Path
    n_frames: int
    frame_time: float
    frame_time_written: float
    unit_scale: float
    units: str
    units_auto: bool
    up_axis: str
    up_auto: bool
    rest_pose: str
    file_rest_height: float
    rest_height: float
    channels: tuple[tuple[str, str], ...]
    rotation_orders: tuple[tuple[str, str], ...]
    ignored_position_channels: tuple[str, ...] = ()
    notes: tuple[str, ...] = field(default=())

    @property
    def fps(self) -> float:
        """Frames per second, ``1 / frame_time``."""
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.n_frames - 1) * self.frame_time


# ----------------------------------------------------------------------------------------------------------------------
# conversion


def _axis_quats(axis: str, angle: np.ndarray) -> np.ndarray:
    """Quaternions of rotations by ``angle (...)`` radians about ``axis``. ``-> (..., 4)``."""
    q = np.zeros(angle.shape + (4,))
    q[..., "XYZ".index(axis)] = np.sin(0.5 * angle)
    q[..., 3] = np.cos(0.5 * angle)
    return q


def euler_to_quat(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """Quaternions of intrinsic Euler angles as BVH channels define them.

    Parameters
    ----------
    angles_deg : (..., k) float
        Angles in degrees, in the order of ``order`` (``k = len(order)``, 0 to 3).
    order : str
        Axis letters such as ``"ZXY"``: ``R = R_Z(a0) @ R_X(a1) @ R_Y(a2)``.

    Returns
    -------
    (..., 4) float64
        ``quat_xyzw``.
    """
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    q = np.zeros(a.shape[:-1] + (4,))
    q[..., 3] = 1.0
    for i, axis in enumerate(order):  # at most three axes
        q = quat_multiply(q, _axis_quats(axis, a[..., i]))
    return q


def _sign_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternions ``(T, ..., 4)`` so consecutive frames lie in the same hemisphere."""
    if len(q) < 2:
        return q
    d = np.sum(q[1:] * q[:-1], axis=-1)
    s = np.cumprod(np.where(d < 0, -1.0, 1.0), axis=0)
    out = q.copy()
    out[1:] *= s[..., None]
    return out


def _rest_positions(nodes: list[Node]) -> np.ndarray:
    pos = np.zeros((len(nodes), 3))
    for i, n in enumerate(nodes):  # hierarchy loop over nodes
        pos[i] = n.offset + (pos[n.parent] if n.parent >= 0 else 0.0)
    return pos


def _detect_up(positions: np.ndarray, parents: np.ndarray) -> str:
    """``"z"`` when the bones of a pose ``(J, 3)`` run more along Z than along Y, else ``"y"``."""
    kids = np.flatnonzero(parents >= 0)
    s = np.abs(positions[kids] - positions[parents[kids]]).sum(axis=0)
    return "z" if s[2] > s[1] else "y"


def _mean_pose(rotations: dict[int, np.ndarray], n_nodes: int) -> np.ndarray:
    """Per-node chordal mean of ``(T, 4)`` rotations (identity for undriven nodes and the roots). ``(J, 4)``."""
    out = np.tile([0.0, 0.0, 0.0, 1.0], (n_nodes, 1))
    for i, q in rotations.items():  # hierarchy loop; each is vectorised over frames
        s = np.where(np.sum(q * q[:1], axis=-1) < 0, -1.0, 1.0)
        out[i] = quat_normalize(np.sum(q * s[:, None], axis=0))
    return out


def _choose_units(height: float, units: str | float) -> tuple[float, str, bool, str]:
    """Scale (metres per unit), unit name, auto flag and a note."""
    if not isinstance(units, str):
        scale = float(units)
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"units must be a positive scale, got {units!r}")
        return scale, "custom", False, f"units forced: x{scale:g}"
    key = units.lower()
    if key in ("in", "inches"):
        key = "inch"
    if key in UNIT_SCALES:
        return UNIT_SCALES[key], key, False, f"units forced: {key} (x{UNIT_SCALES[key]:g})"
    if key != "auto":
        raise ValueError(f"units must be 'auto', one of {sorted(UNIT_SCALES)} or a number, got {units!r}")
    lo, hi = _HEIGHT_WINDOW
    for name in _AUTO_UNITS:
        h = height * UNIT_SCALES[name]
        if lo <= h <= hi:
            return (
                UNIT_SCALES[name],
                name,
                True,
                f"units auto: rest height {height:.4g} file units is {h:.3f} m in {name} (x{UNIT_SCALES[name]:g})",
            )
    if height <= 1e-6:  # no height to scale by (1.7 m / 1e-300 would overflow): the numbers as metres
        return 1.0, "m", True, "units auto: the rest pose has no height; kept the file's numbers as metres"
    scale = _NOMINAL_HEIGHT / height
    return (
        scale,
        "normalised",
        True,
        f"units auto: rest height {height:.4g} file units fits no known unit; scaled x{scale:.5g} to a "
        f"{_NOMINAL_HEIGHT} m figure (pass units= to override)",
    )


def _local_motion(
    nodes: list[Node], names: tuple[str, ...], values: np.ndarray, size: float
) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray], list[tuple[str, str]], list[str]]:
    """Per node, its ``(T, 4)`` rotations and used ``(T, 3)`` translations in the file's frame and units.

    Also the Euler order of each rotated joint and the joints whose position channels were ignored (far from
    their OFFSET, see the module notes; ``size`` is the rest pose's extent in file units).
    """
    rotation_orders: list[tuple[str, str]] = []
    groups: dict[str, list[int]] = {}
    translations: dict[int, np.ndarray] = {}
    ignored: list[str] = []
    for i, node in enumerate(nodes):  # hierarchy loop over nodes: collect columns, no per-frame work
        order = "".join(_ROTATION_AXES[c.lower()] for c in node.channels if c.lower() in _ROTATION_AXES)
        if order:
            groups.setdefault(order, []).append(i)
            rotation_orders.append((names[i], order))
        pos_cols = [
            (node.column + k, _POSITION_AXES[c.lower()])
            for k, c in enumerate(node.channels)
            if c.lower() in _POSITION_AXES
        ]
        if not pos_cols:
            continue
        p = np.broadcast_to(node.offset, (len(values), 3)).copy()
        cols, axes = zip(*pos_cols, strict=True)
        p[:, list(axes)] = values[:, list(cols)]
        if node.parent >= 0:
            dev = float(np.max(np.linalg.norm(p - node.offset, axis=1)))
            if dev > 0.5 * float(np.linalg.norm(node.offset)) + 0.05 * size:
                ignored.append(names[i])
                continue
        translations[i] = p
    rotations: dict[int, np.ndarray] = {}
    for order, idx in groups.items():  # one vectorised conversion per Euler order
        cols = np.array(
            [[nodes[i].column + k for k, c in enumerate(nodes[i].channels) if c.lower() in _ROTATION_AXES] for i in idx]
        )  # (n, len(order))
        q = _sign_continuous(euler_to_quat(values[:, cols], order))  # (T, n, 4)
        for k, i in enumerate(idx):
            rotations[i] = q[:, k]

    return rotations, translations, rotation_orders, ignored


def read_bvh(
    path: str | Path, *, units: str | float = "auto", up: str = "auto", rest: str = "auto"
) -> tuple[Skeleton, Animation, BvhInfo]:
    """Read a BVH file into a skeleton and its animation, in metres and Y-up.

    Parameters
    ----------
    path : str or pathlib.Path
    units : str or float, default "auto"
        File unit: ``"auto"`` (see the module notes), ``"m"``, ``"cm"``, ``"inch"``, ``"cmu"`` (CMU
        ASF units, 0.056444 m), ``"mm"``, or a number of metres per file unit.
    up : str, default "auto"
        The file's up axis: ``"auto"``, ``"y"`` or ``"z"``.
    rest : str, default "auto"
        Rest pose: ``"offsets"`` (OFFSETs with identity rotations, the BVH rest pose), ``"mean"`` (the
        clip's mean local rotations, root identity) or ``"auto"`` (``"offsets"`` unless that pose is
        not a standing figure, see the module notes). The animation is the same either way.

    Returns
    -------
    skeleton : Skeleton
        One node per ROOT/JOINT (``is_joint=True``, ``source_index`` = order in the file) and per End
        Site (``is_joint=False``, named ``<parent>_end``), in file order (so ``parents[i] < i``);
        ``rest_translation`` ``(J, 3)`` = OFFSETs in metres, Y-up; ``rest_rotation`` ``(J, 4)`` identity
        (or the mean pose, see ``rest``); unit ``rest_scale``.
    animation : Animation
        Named after the file stem. Per joint with rotation channels one LINEAR ``rotation`` channel
        (``(T, 4)`` ``quat_xyzw``), per joint with used position channels one LINEAR ``translation``
        channel (``(T, 3)`` metres); ``times`` ``(T,)`` float64 seconds ``k * frame_time``.
    info : BvhInfo
        Frame time, units, up axis and every decision taken.

    Raises
    ------
    BadFileError
        Missing or malformed file; the message names the file, the line or frame and a fix.
    ValueError
        ``units``, ``up`` or ``rest`` is not one of the accepted values.
    """
    path = Path(path)
    up_key = up.lower().lstrip("+")
    if up_key not in ("auto", "y", "z"):
        raise ValueError(f"up must be 'auto', 'y' or 'z', got {up!r}")
    parsed = parse_bvh(path)
    nodes, names, columns, n_frames = parsed.nodes, parsed.names, parsed.columns, parsed.n_frames
    frame_time, frame_time_written, values = parsed.frame_time, parsed.frame_time_written, parsed.values
    n_t, n_j = n_frames, len(nodes)
    times = np.arange(n_t, dtype=np.float64) * frame_time
    offsets = np.array([n.offset for n in nodes])  # (J, 3) file units
    parents = np.array([n.parent for n in nodes], dtype=np.int64)
    is_joint = np.array([n.is_joint for n in nodes], dtype=bool)
    file_skeleton = Skeleton(
        names=names,
        parents=parents,
        rest_translation=offsets,
        rest_rotation=np.tile([0.0, 0.0, 0.0, 1.0], (n_j, 1)),
        rest_scale=np.ones((n_j, 3)),
        is_joint=is_joint,
        source_index=np.where(is_joint, np.cumsum(is_joint) - 1, -1),
    )
    size = float(np.linalg.norm(np.ptp(_rest_positions(nodes), axis=0)))  # file units, any pose-free scale

    rotations, translations, rotation_orders, ignored = _local_motion(nodes, names, values, size)

    # rest pose, up axis and units (never from frame 0, which may be far from the rest, as in zombie.bvh)
    offset_pos = _rest_positions(nodes)
    mean_rot = _mean_pose({i: q for i, q in rotations.items() if parents[i] >= 0}, n_j)
    mean_pos = rest_world_transforms(file_skeleton, mean_rot)[:, :3, 3]
    rest_key = rest.lower()
    if rest_key not in ("auto", "offsets", "mean"):
        raise ValueError(f"rest must be 'auto', 'offsets' or 'mean', got {rest!r}")
    if rest_key == "auto":
        tall_offset = float(np.max(np.ptp(offset_pos[:, 1:], axis=0)))
        tall_mean = float(np.max(np.ptp(mean_pos[:, 1:], axis=0)))
        rest_key = "mean" if tall_offset < 0.6 * tall_mean else "offsets"
    rest_rot = mean_rot if rest_key == "mean" else np.tile([0.0, 0.0, 0.0, 1.0], (n_j, 1))
    rest_pos = mean_pos if rest_key == "mean" else offset_pos
    up_axis = _detect_up(rest_pos, parents) if up_key == "auto" else up_key
    file_height = float(np.ptp(rest_pos[:, 2 if up_axis == "z" else 1]))
    scale, unit_name, units_auto, unit_note = _choose_units(file_height, units)
    C = C_YUP_FROM_ZUP if up_axis == "z" else np.eye(3)
    notes = [unit_note, f"up axis {'detected' if up_key == 'auto' else 'given'}: +{up_axis.upper()}"]
    if rest_key == "mean":
        notes.append(
            "rest pose: the OFFSET pose (identity rotations) is "
            + ("not a standing figure" if rest.lower() == "auto" else "not used")
            + "; rest rotations are the clip's mean pose (root: identity)"
        )
    if up_axis == "z":
        notes.append("converted Z-up to Y-up: offsets, positions and local rotations conjugated by Rx(-90 deg)")
    if ignored:
        notes.append(f"ignored position channels far from their OFFSET (not local offsets) on {ignored}")

    def to_yup_quat(q: np.ndarray) -> np.ndarray:  # R' = C R C^T  <=>  rotate the vector part by C
        out = np.array(q, dtype=np.float64, copy=True)
        out[..., :3] = out[..., :3] @ C.T
        return out

    skeleton = Skeleton(
        names=names,
        parents=parents,
        rest_translation=offsets @ C.T * scale,
        rest_rotation=to_yup_quat(rest_rot),
        rest_scale=np.ones((n_j, 3)),
        is_joint=is_joint,
        source_index=file_skeleton.source_index,
    )
    channels = []
    for i in range(n_j):  # hierarchy loop: one channel object per joint
        if i in translations:
            channels.append(Channel(i, "translation", "LINEAR", times, translations[i] @ C.T * scale))
        if i in rotations:
            channels.append(Channel(i, "rotation", "LINEAR", times, to_yup_quat(rotations[i])))
    animation = Animation(name=default_name(path), channels=tuple(channels))
    info = BvhInfo(
        path=path,
        n_frames=n_frames,
        frame_time=frame_time,
        frame_time_written=frame_time_written,
        unit_scale=scale,
        units=unit_name,
        units_auto=units_auto,
        up_axis=up_axis,
        up_auto=up_key == "auto",
        rest_pose=rest_key,
        file_rest_height=file_height,
        rest_height=file_height * scale,
        channels=tuple(columns),
        rotation_orders=tuple(rotation_orders),
        ignored_position_channels=tuple(ignored),
        notes=tuple(notes),
    )
    return skeleton, animation, info


def rest_world_transforms(skeleton: Skeleton, rotation: np.ndarray | None = None) -> np.ndarray:
    """FK of the rest pose, ``T_world_node_rest``.

    Parameters
    ----------
    skeleton : Skeleton
    rotation : (J, 4) float, optional
        Local rotations ``quat_xyzw`` to use instead of ``skeleton.rest_rotation``.

    Returns
    -------
    (J, 4, 4) float64
    """
    rot = skeleton.rest_rotation if rotation is None else rotation
    local = trs_to_matrix(skeleton.rest_translation, rot, skeleton.rest_scale)
    return global_transforms(skeleton, local[None])[0]


def load_bvh(path: str | Path, *, units: str | float = "auto", up: str = "auto", rest: str = "auto") -> Character:
    """Read a BVH file as a :class:`Character` with a generated body.

    Parameters
    ----------
    path : str or pathlib.Path
    units, up, rest
        As for :func:`read_bvh`.

    Returns
    -------
    Character
        Named after the file stem, one animation, the skinned body from
        :func:`drawover.rig.body.build_body` (built around the rest pose) and ``generated_body=True``.

    Raises
    ------
    BadFileError
        As :func:`read_bvh`; also for a skeleton a body cannot be generated for (more than
        :data:`drawover.rig.body.MAX_BODY_NODES` nodes, or no bone of non-zero length).
    """
    from drawover.rig.body import MAX_BODY_NODES, build_body  # generated body lives with the rig

    skeleton, animation, _info = read_bvh(path, units=units, up=up, rest=rest)
    if skeleton.n_nodes > MAX_BODY_NODES:
        raise file_error(
            path,
            f"the skeleton has {skeleton.n_nodes} joints and End Sites; a body is generated for at most "
            f"{MAX_BODY_NODES}",
            "re-export a simpler skeleton, or give the motion a glTF character",
        )
    rest_world = rest_world_transforms(skeleton)
    P = rest_world[:, :3, 3]
    extent = max(float(np.max(np.ptp(P, axis=0))), 1e-3)  # as build_body measures the figure
    child = np.flatnonzero((skeleton.parents >= 0) & skeleton.is_joint[np.maximum(skeleton.parents, 0)])
    if not np.any(np.linalg.norm(P[child] - P[skeleton.parents[child]], axis=1) > 1e-4 * extent):
        raise file_error(
            path,
            "the skeleton has no bone of non-zero length (its OFFSETs are all zero)",
            "re-export the file with its skeleton",
        )
    mesh = build_body(skeleton, rest_world, None)
    return Character(
        name=default_name(Path(path)),
        source=Path(path),
        skeleton=skeleton,
        mesh=mesh,
        animations=(animation,),
        generated_body=True,
    )
