"""The shot's data model: what a ``drawover.shot/1`` file says, as frozen dataclasses, with no file I/O.

A shot names a character file and one of its clips, a frame rate and frame range, a camera, and the
example drawings with their timing, pose edit and correspondence anchors (docs/shot-format.md). The
stages of the method depend on this model only; :mod:`drawover.shot.reader` and
:mod:`drawover.shot.writer` are its JSON form, :mod:`drawover.shot.validate` checks it against a
character, :mod:`drawover.shot.scene` opens a shot with its character, clip and camera.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

__all__ = ["FORMAT", "Anchor", "CameraSpec", "Example", "JointOffset", "PoseEdit", "RenderOptions", "Shot"]


FORMAT = "drawover.shot/1"
"""The format string this module reads and writes."""

DEFAULT_WIDTH = 640
DEFAULT_HEIGHT = 480
DEFAULT_FPS = 24.0
DEFAULT_YFOV_DEG = 35.0
MAX_IMAGE_SIDE = 8192
RASTER_SUFFIXES = (".png", ".jpg", ".jpeg")
VECTOR_SUFFIXES = (".svg",)

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class JointOffset:
    """The pose change of one joint at an example frame (all offsets at full strength, at ``te``).

    Attributes
    ----------
    rotvec : (3,) tuple of float
        Rotation vector (axis times angle, radians) in the joint's local frame; the edited rotation is
        ``R0(t) @ Exp(h * rotvec)``. Any length is allowed (more than pi turns further).
    translation : (3,) tuple of float
        Offset added to the joint's local translation, in its parent's frame and the file's units:
        for a child joint this lengthens, shortens or moves the segment from its parent.
    scale : (3,) tuple of float
        Offset added to the joint's local scale (``0`` = unchanged; ``0.2`` = 20 % larger).
    """

    rotvec: Vec3 = ZERO3
    translation: Vec3 = ZERO3
    scale: Vec3 = ZERO3


@dataclass(frozen=True)
class PoseEdit:
    """The pose change an example makes at its frame.

    Attributes
    ----------
    joints : mapping of str to JointOffset
        Offsets per skeleton node name. Treat as read-only.
    root_offset : (3,) tuple of float
        World-space offset (file units) added to the character's root position.
    """

    joints: Mapping[str, JointOffset] = field(default_factory=dict)
    root_offset: Vec3 = ZERO3

    @property
    def is_identity(self) -> bool:
        """True when the edit changes nothing."""
        return self.root_offset == ZERO3 and all(j == JointOffset() for j in self.joints.values())


@dataclass(frozen=True)
class Anchor:
    """A mesh point paired with a drawing position.

    Exactly one of ``vertex`` and ``edge`` is set.

    Attributes
    ----------
    vertex : int or None
        Vertex index over the character's skinned primitives concatenated in file order.
    edge : (2,) tuple of int or None
        Two distinct vertex indices joined by a triangle edge; the point is ``(1 - t) * a + t * b``.
    t : float
        Fraction along ``edge`` from its first vertex, in [0, 1]; ``0.0`` for a vertex anchor.
    xy : (2,) tuple of float
        Position in the drawing, pixels (x right, y down, origin at the image's top-left corner).
    """

    vertex: int | None
    edge: tuple[int, int] | None
    t: float
    xy: Vec2


@dataclass(frozen=True)
class Example:
    """One drawing at one frame, with its timing, pose edit and correspondences.

    Attributes
    ----------
    frame : int
        The example frame ``te`` (shot frames at the shot's fps).
    drawing : pathlib.Path
        Absolute path of the drawing (written relative to the shot file).
    before, after : int
        Ease-in and ease-out lengths in frames (``Δb``, ``Δa``). The change grows from nothing at
        ``te - before`` to full strength at ``te`` and fades out to nothing at ``te + after``.
        ``0`` means no easing on that side: the change is at full strength at ``te`` and absent on
        every frame on that side (``before = after = 0`` changes one frame only, like a smear).
    pose : PoseEdit or "auto"
        The pose change at ``te``, or ``"auto"`` to fit it to the drawing (and the anchors, if any).
    anchors : tuple of Anchor or "auto"
        Correspondences placed by the user (snapped to lines and ink by the pipeline), or ``"auto"``.
    pairs : tuple of Anchor
        Dense correspondences made by another program, used exactly as given.
    """

    frame: int
    drawing: Path
    before: int
    after: int
    pose: PoseEdit | Literal["auto"] = field(default_factory=PoseEdit)
    anchors: tuple[Anchor, ...] | Literal["auto"] = ()
    pairs: tuple[Anchor, ...] = ()

    @property
    def span(self) -> tuple[int, int]:
        """Frames ``(te - before, te + after)`` over which the change is on, inclusive, not clamped.

        The ends may lie outside the shot or the clip: the ease keeps its shape and is simply cut
        off there (see docs/shot-format.md).
        """
        return self.frame - self.before, self.frame + self.after


@dataclass(frozen=True)
class CameraSpec:
    """The camera as the shot file gives it; :func:`resolve_camera` turns it into a :class:`Camera`.

    Attributes
    ----------
    kind : {"perspective", "orthographic", "gltf", "auto"}
        ``perspective``: look-at with ``eye``, ``target``, ``up``, ``yfov_deg``; ``orthographic``:
        look-at with ``ymag``; ``gltf``: the file's camera ``gltf_camera``; ``auto``: a three-quarter
        front view framing the shot's frames.
    width, height : int
        Image size in pixels; every raster drawing must have this size.
    eye, target, up : (3,) tuple of float or None
        World-space look-at (gluLookAt), for ``perspective`` and ``orthographic``.
    yfov_deg : float or None
        Vertical field of view in degrees (``perspective``).
    ymag : float or None
        Half the view's height in world units (``orthographic``).
    gltf_camera : str or int or None
        Name or index of a camera in the character file (``gltf``).
    """

    kind: Literal["perspective", "orthographic", "gltf", "auto"] = "auto"
    width: int = DEFAULT_WIDTH
    height: int = DEFAULT_HEIGHT
    eye: Vec3 | None = None
    target: Vec3 | None = None
    up: Vec3 | None = None
    yfov_deg: float | None = None
    ymag: float | None = None
    gltf_camera: str | int | None = None


@dataclass(frozen=True)
class RenderOptions:
    """How previews and frames of the shot are drawn.

    Attributes
    ----------
    lines_only : bool
        Draw only the black lines on white (the "drawing-like" style), not the cel-shaded colours.
    """

    lines_only: bool = False


@dataclass(frozen=True)
class Shot:
    """A parsed shot file (see docs/shot-format.md).

    Attributes
    ----------
    path : pathlib.Path
        Absolute path of the shot file; relative paths inside it are resolved against its folder.
    format : str
        Always ``"drawover.shot/1"``.
    character_path : pathlib.Path
        Absolute path of the character file (``.glb``, ``.gltf`` or ``.bvh``).
    clip : str or int
        Clip name or index in the character file; with ``motion_path``, of the retargeted character (which
        has one clip, the motion's).
    fps : float
        Frames per second at which the clip is sampled; all frame numbers use it.
    frames : (2,) tuple of int
        First and last frame of the shot, inclusive.
    camera : CameraSpec
    examples : tuple of Example
    layers : {"layered", "single"}
        One warp per bone (the method) or one warp for all correspondences (for comparison).
    render : RenderOptions
    motion_path : pathlib.Path or None
        Absolute path of a motion file (``.bvh``, or a glTF's first clip) the character plays, retargeted
        onto its skeleton (:func:`drawover.io.motion.retarget_motion`); None: the character's own clip.
    joint_map_path : pathlib.Path or None
        A JSON ``{"motion joint": "character joint" or null}`` file overriding the automatic joint mapping.
    """

    path: Path
    format: str
    character_path: Path
    clip: str | int
    fps: float
    frames: tuple[int, int]
    camera: CameraSpec
    examples: tuple[Example, ...] = ()
    layers: Literal["layered", "single"] = "layered"
    render: RenderOptions = field(default_factory=RenderOptions)
    motion_path: Path | None = None
    joint_map_path: Path | None = None

    @property
    def frame_indices(self) -> np.ndarray:
        """The shot's frames ``a..b``. ``(T,) int64``."""
        return np.arange(self.frames[0], self.frames[1] + 1, dtype=np.int64)
