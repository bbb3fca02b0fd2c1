"""The character: a skeleton, the skinned mesh bound to it, and its animations."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drawover.errors import BadShotError
from drawover.rig.animation import Animation, sample_animation
from drawover.rig.clip import Clip
from drawover.rig.skeleton import Skeleton


@dataclass(frozen=True, eq=False)
class Part:
    """One source primitive inside the concatenated :class:`SkinnedMesh`.

    ``vertex_start:vertex_stop`` and ``face_start:face_stop`` index the concatenated arrays. ``node``
    is the skeleton node that holds the mesh (for a rigid part, the node it moves with). ``skinned`` is
    False for a rigid mesh turned into a part weighted 1 on its node.
    """

    name: str
    mesh_index: int
    primitive_index: int
    node: int
    vertex_start: int
    vertex_stop: int
    face_start: int
    face_stop: int
    material: str
    skinned: bool


@dataclass(frozen=True, eq=False)
class SkinnedMesh:
    """All skinned primitives of a character, concatenated, in bind (mesh attribute) space.

    Skinning is ``v(t) = sum_k w_k * G[bone_node[b_k]](t) @ inverse_bind[b_k] @ (v_hat + morph)``.
    A *bone* is one (joint node, inverse bind matrix) pair; several skins that list the same joint
    with the same inverse bind matrix share one bone.

    Attributes
    ----------
    positions : (V, 3) float64
        Bind-space vertex positions.
    normals : (V, 3) float64 or None
        Bind-space unit normals, where the file has them.
    faces : (F, 3) int64
        Triangles, counter-clockwise when seen from the front.
    uv : (V, 2) float64 or None
        Texture coordinates (glTF convention: origin top-left of the image).
    colors : (V, 4) float64
        Per-vertex base colour RGBA in [0, 1] (sRGB-encoded): material factor times texture sample
        times ``COLOR_0``.
    bone_index : (V, K) int64
        Bone of each influence.
    bone_weight : (V, K) float64
        Weight of each influence; rows sum to 1.
    bone_node : (B,) int64
        Skeleton node of each bone.
    inverse_bind : (B, 4, 4) float64
        Inverse bind matrix of each bone.
    morph_positions : (M, V, 3) float64
        Position deltas of each morph target (zero outside the part that owns it).
    morph_names : tuple of str, length M
    morph_default : (M,) float64
        Default weights.
    morph_node : (M,) int64
        Skeleton node whose ``weights`` drive the target.
    parts : tuple of Part
    """

    positions: np.ndarray
    normals: np.ndarray | None
    faces: np.ndarray
    uv: np.ndarray | None
    colors: np.ndarray
    bone_index: np.ndarray
    bone_weight: np.ndarray
    bone_node: np.ndarray
    inverse_bind: np.ndarray
    morph_positions: np.ndarray
    morph_names: tuple[str, ...]
    morph_default: np.ndarray
    morph_node: np.ndarray
    parts: tuple[Part, ...]

    @property
    def n_vertices(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def n_bones(self) -> int:
        return int(self.bone_node.shape[0])

    @property
    def n_morph(self) -> int:
        return int(self.morph_positions.shape[0])

    def dense_weights(self) -> np.ndarray:
        """Skin weights as a dense ``(V, B)`` float64 matrix."""
        w = np.zeros((self.n_vertices, self.n_bones))
        rows = np.repeat(np.arange(self.n_vertices), self.bone_index.shape[1])
        np.add.at(w, (rows, self.bone_index.ravel()), self.bone_weight.ravel())
        return w


@dataclass(frozen=True, eq=False)
class GltfCamera:
    """A camera defined in a glTF file, attached to skeleton node ``node``."""

    name: str
    node: int
    orthographic: bool
    yfov: float  # radians (perspective)
    aspect_ratio: float | None
    xmag: float  # half width (orthographic)
    ymag: float  # half height (orthographic)
    znear: float
    zfar: float | None


@dataclass(frozen=True, eq=False)
class Character:
    """A rigged character with its clips, as read from a glTF or BVH file.

    Attributes
    ----------
    name : str
    source : pathlib.Path or None
        The file it came from.
    skeleton : Skeleton
    mesh : SkinnedMesh
    animations : tuple of Animation
        Clips as keyframes; sample one with :meth:`clip`.
    cameras : tuple of GltfCamera
    generated_body : bool
        True when the mesh was generated (BVH input has no mesh of its own).
    """

    name: str
    source: Path | None
    skeleton: Skeleton
    mesh: SkinnedMesh
    animations: tuple[Animation, ...]
    cameras: tuple[GltfCamera, ...] = ()
    generated_body: bool = False

    @property
    def clip_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.animations)

    def animation(self, which: str | int | None = None) -> Animation:
        """The animation named ``which`` or at index ``which`` (default the first)."""
        if not self.animations:
            raise BadShotError(
                f"{self.source or self.name}: the file has no animation; "
                "add a clip to it or render its rest pose with --clip rest"
            )
        if which is None:
            return self.animations[0]
        if isinstance(which, str) and which.lstrip("-").isdigit():
            which = int(which)
        if isinstance(which, int):
            if -len(self.animations) <= which < len(self.animations):
                return self.animations[which]
        else:
            for a in self.animations:
                if a.name == which:
                    return a
        raise BadShotError(
            f"{self.source or self.name}: clip {which!r} does not exist; "
            f"choose one of {list(self.clip_names)} or an index 0..{len(self.animations) - 1}"
        )

    def clip(self, which: str | int | None = None, fps: float = 24.0) -> Clip:
        """Sample a clip at ``fps`` frames per second (see :func:`sample_animation`)."""
        return sample_animation(self.animation(which), self.skeleton, fps, self.mesh.morph_default)

    @property
    def source_label(self) -> str:
        return str(self.source) if self.source is not None else self.name


def default_name(path: Path) -> str:
    """A character name from its file name."""
    return Path(path).stem
