"""Export a stylized character (``stylized.glb``) as USD with UsdSkel: ``drawover export-usd``.

The stage (``.usdc``, Y up, one unit a metre, ``timeCodesPerSecond`` = the clip's fps) holds, under one
``SkelRoot`` (the default prim, named after the character):

* ``Skeleton``: one joint per node of the character's skeleton (skin joints, their non-joint ancestors
  and the nodes of rigid meshes, so that a ``Z_UP`` root or an ``Armature`` node keeps its transform),
  joint paths following the node tree. ``restTransforms`` are the nodes' local rest transforms;
  ``bindTransforms`` the inverses of the glTF inverse bind matrices (world-space bind transforms), or the
  rest world transform for a node no skin binds. A node that two skins bind with different inverse bind
  matrices gets an extra child joint (``<name>_bind``) that never moves, carrying the second one.
* ``Animations/<clip>``: one ``SkelAnimation`` per clip of the file, sampled at every frame (time code
  = seconds x fps). Each lists only the joints that clip moves away from rest; the others hold their
  ``restTransforms``. UsdSkel binds **one** animation per skeleton: ``skel:animationSource`` points at
  the ``stylized`` clip (or ``bind_clip``); rebind it to play another clip.
* ``Meshes/<part>``: one ``Mesh`` per glTF primitive instance, in bind space (``geomBindTransform`` is
  the identity), with ``primvars:skel:jointIndices`` / ``jointWeights`` (vertex interpolation, as many
  influences per vertex as the file has), ``skel:joints`` listing the joints that mesh uses, normals,
  ``primvars:st`` (V flipped: USD's origin is bottom-left) and its material.
* Every morph target, the drawings of the stylized clip included, as a ``BlendShape`` under the mesh
  it deforms (``pointIndices`` when at most half of its vertices move by more than 1e-6 of the character's
  size); each clip's
  ``blendShapeWeights`` animate them.
* ``Materials/<name>``: ``UsdPreviewSurface`` with the glTF base colour factor as ``diffuseColor`` (and the
  base colour texture, written beside the ``.usdc`` as ``<stem>_<image>.png``), metallic, roughness and
  opacity (see :mod:`drawover.io.usd_materials`).

usd-core (``pip install 'drawover[usd]'``) is imported only when exporting.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drawover.errors import DrawoverError
from drawover.geometry.transforms import trs_to_matrix
from drawover.io.files import atomic_path
from drawover.io.gltf_read import load_gltf
from drawover.rig.animation import sample_animation
from drawover.rig.character import Character
from drawover.rig.fk import global_transforms

__all__ = ["UsdExport", "UsdUnavailableError", "export_usd", "import_pxr", "write_usd"]

INSTALL_HINT = "pip install 'drawover[usd]'"
_SPARSE_FRACTION = 0.5  # a blend shape moving at most this fraction of its mesh's vertices is stored sparse


class UsdUnavailableError(DrawoverError):
    """usd-core, which USD export needs, is not installed."""


@dataclass(frozen=True)
class UsdExport:
    """What :func:`export_usd` wrote."""

    path: Path
    bound_clip: str
    clips: tuple[str, ...]
    fps: float
    n_meshes: int
    n_blend_shapes: int
    textures: tuple[Path, ...]


def import_pxr():  # noqa: ANN201 - the pxr package
    """The ``pxr`` package, or :class:`UsdUnavailableError` with the install command."""
    try:
        import pxr
        from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdShade, UsdSkel, Vt  # noqa: F401 - checks they load
    except ImportError:
        raise UsdUnavailableError(f"USD export needs usd-core, which is not installed: {INSTALL_HINT}") from None
    return pxr


def export_usd(
    source: str | os.PathLike, out_path: str | os.PathLike, *, bind_clip: str | None = None, fps: float | None = None
) -> UsdExport:
    """Write a glTF character and all its clips as a UsdSkel ``.usdc`` (atomically).

    Parameters
    ----------
    source : str or path-like
        ``.glb`` / ``.gltf``, typically the ``stylized.glb`` that ``drawover stylize`` wrote.
    out_path : str or path-like
        The ``.usdc`` (or ``.usd`` / ``.usda``) to write.
    bind_clip : str, optional
        Clip bound as the skeleton's animation source; default the last clip named ``stylized`` (or
        ``stylized_2`` ..., as re-stylizing names them), else the file's last clip.
    fps : float, optional
        Frames per second to sample every clip at; default the key rate of the bound clip (24 if its keys
        are not evenly spaced).

    Raises
    ------
    UsdUnavailableError
        Without usd-core.
    BadFileError
        When the source cannot be read (see :func:`~drawover.io.gltf_read.load_gltf`).
    ValueError
        For an output that is not a USD file, or a ``bind_clip`` the file does not have.
    """
    import_pxr()
    _check_suffix(Path(out_path))
    return write_usd(load_gltf(source), out_path, bind_clip=bind_clip, fps=fps)


def write_usd(
    character: Character, out_path: str | os.PathLike, *, bind_clip: str | None = None, fps: float | None = None
) -> UsdExport:
    """Write a character (as read, or built in memory) and all its clips as UsdSkel; see :func:`export_usd`.

    Materials and textures come from ``character.source`` when it is a glTF file, and are left out otherwise.
    """
    import_pxr()
    out_path = Path(out_path)
    _check_suffix(out_path)
    names = [a.name for a in character.animations]
    if bind_clip is None:  # the newest stylized clip: re-stylizing a file adds stylized_2, stylized_3 ...
        stylized = [i for i, n in enumerate(names) if re.fullmatch(r"stylized(_\d+)?", n)]
        bound = stylized[-1] if stylized else len(names) - 1
    elif bind_clip in names:
        bound = names.index(bind_clip)
    else:
        raise ValueError(f"{character.source_label}: clip {bind_clip!r} does not exist; choose one of {names}")
    if fps is None:
        fps = _key_rate(character, bound) if names else 24.0
    from drawover.io.usd_stage import StageWriter

    clips = [_sampled(character, i, fps) for i in range(len(names))]
    writer = StageWriter(character, _joint_table(character, clips), fps, out_path)
    writer.write_meshes()
    anim_paths = [writer.write_animation(clip, name) for clip, name in zip(clips, names, strict=True)]
    writer.finish(anim_paths[bound] if anim_paths else None)
    with atomic_path(out_path) as tmp:
        writer.save(tmp)
    return UsdExport(
        path=out_path,
        bound_clip=names[bound] if names else "",
        clips=tuple(names),
        fps=float(fps),
        n_meshes=writer.n_meshes,
        n_blend_shapes=writer.n_blend_shapes,
        textures=tuple(writer.textures),
    )


def _check_suffix(out_path: Path) -> None:
    if out_path.suffix.lower() not in (".usdc", ".usd", ".usda"):
        raise ValueError(f"export_usd writes .usdc, .usd or .usda, not {out_path.name}")


# ----------------------------------------------------------------------------- joints


@dataclass(frozen=True)
class JointTable:
    """The UsdSkel joints of a character, parents before children.

    ``paths`` (N,) joint paths; ``rest`` (N, 4, 4) local and ``bind`` (N, 4, 4) world bind transforms
    (column-vector convention). ``of_bone`` (B,) is the joint that carries each bone's bind transform,
    ``animated`` (J,) the joint a clip drives for each skeleton node, and ``split`` (J,) marks the nodes
    whose constant scale SkelAnimation's 16-bit ``scales`` cannot hold: their joint is animated with unit
    scale and a motionless child joint ``<name>_scale`` carries the scale at full precision.
    """

    paths: tuple[str, ...]
    rest: np.ndarray
    bind: np.ndarray
    of_bone: np.ndarray
    animated: np.ndarray
    split: np.ndarray


def _joint_table(character: Character, clips: list[SampledClip]) -> JointTable:
    from pxr import Tf

    sk, mesh = character.skeleton, character.mesh
    J = sk.n_nodes
    moved = np.zeros(J, dtype=bool)
    scaled = np.zeros(J, dtype=bool)
    for c in clips:
        moved[c.joints] = True
        scaled[c.joints[c.scale_moved]] = True
    half_exact = np.all(sk.rest_scale.astype(np.float16).astype(np.float64) == sk.rest_scale, axis=1)
    split = moved & ~scaled & ~half_exact & np.all(sk.rest_scale != 0, axis=1)  # (a zero scale is half-exact)
    rest_world = global_transforms(sk, trs_to_matrix(sk.rest_translation, sk.rest_rotation, sk.rest_scale)[None])[0]
    unscaled = trs_to_matrix(sk.rest_translation, sk.rest_rotation, np.ones((J, 3)))
    paths: list[str] = []
    rest: list[np.ndarray] = []
    bind: list[np.ndarray] = []
    animated = np.zeros(J, dtype=np.int64)
    whole = np.zeros(J, dtype=np.int64)  # the joint holding each node's whole transform
    taken: set[str] = set()

    def add(parent: int, name: str, local: np.ndarray, world: np.ndarray) -> int:
        paths.append(_unique_child(paths[parent] if parent >= 0 else "", name, taken))
        rest.append(local)
        bind.append(world)
        return len(paths) - 1

    for j in range(J):  # a loop over nodes; a split node's scale joint follows it, before its children
        name = Tf.MakeValidIdentifier(sk.names[j])
        parent = whole[sk.parents[j]] if sk.parents[j] >= 0 else -1
        if split[j]:
            outer_world = rest_world[j] @ np.diag([*(1.0 / sk.rest_scale[j]), 1.0])
            animated[j] = add(parent, name, unscaled[j], outer_world)
            whole[j] = add(animated[j], f"{name}_scale", np.diag([*sk.rest_scale[j], 1.0]), rest_world[j])
        else:
            animated[j] = whole[j] = add(parent, name, trs_to_matrix(sk.rest_translation[j], sk.rest_rotation[j],
                                                                     sk.rest_scale[j]), rest_world[j])  # fmt: skip
    # bind transforms: a node's first bone binds its joint; a second bone of the node gets a motionless child
    of_bone = np.zeros(mesh.n_bones, dtype=np.int64)
    claimed = np.zeros(J, dtype=bool)
    for b in range(mesh.n_bones):  # a loop over bones (tens to hundreds), not vertices
        j = int(mesh.bone_node[b])
        if not claimed[j]:
            claimed[j] = True
            of_bone[b] = whole[j]
            bind[whole[j]] = np.linalg.inv(mesh.inverse_bind[b])
        else:
            name = f"{Tf.MakeValidIdentifier(sk.names[j])}_bind"
            of_bone[b] = add(whole[j], name, np.eye(4), np.linalg.inv(mesh.inverse_bind[b]))
    return JointTable(tuple(paths), np.asarray(rest), np.asarray(bind), of_bone, animated, split)


def _unique_child(parent: str, name: str, taken: set[str]) -> str:
    base = f"{parent}/{name}" if parent else name
    path, k = base, 2
    while path in taken:
        path, k = f"{base}_{k}", k + 1
    taken.add(path)
    return path


# ----------------------------------------------------------------------------- clips


@dataclass(frozen=True)
class SampledClip:
    """A clip sampled for USD: time codes, the joints it moves and their local TRS, morph weights."""

    codes: np.ndarray  # (T,) time codes
    joints: np.ndarray  # (A,) skeleton nodes moved away from rest
    translation: np.ndarray  # (T, A, 3)
    rotation: np.ndarray  # (T, A, 4) xyzw, sign-continuous
    scale: np.ndarray  # (T, A, 3)
    scale_moved: np.ndarray  # (A,) bool: the scale changes (else it stays at rest)
    morph_weights: np.ndarray  # (T, M)


def _sampled(character: Character, index: int, fps: float) -> SampledClip:
    sk = character.skeleton
    clip = sample_animation(character.animations[index], sk, fps, character.mesh.morph_default)
    q = clip.rotation / np.linalg.norm(clip.rotation, axis=-1, keepdims=True)
    if clip.n_frames > 1:  # consecutive keys in one hemisphere, so USD's slerp between frames takes the short way
        flip = np.sum(q[1:] * q[:-1], axis=-1) < 0
        q = q * np.concatenate([np.ones((1, sk.n_nodes)), np.cumprod(np.where(flip, -1.0, 1.0), axis=0)])[..., None]
    rest_q = sk.rest_rotation / np.linalg.norm(sk.rest_rotation, axis=-1, keepdims=True)
    d_rot = np.minimum(np.abs(q - rest_q).max(axis=(0, 2)), np.abs(q + rest_q).max(axis=(0, 2)))
    scale_moved = np.abs(clip.scale - sk.rest_scale).max(axis=(0, 2)) > 1e-9
    moved = (d_rot > 1e-9) | (np.abs(clip.translation - sk.rest_translation).max(axis=(0, 2)) > 1e-9) | scale_moved
    a = np.flatnonzero(moved)
    return SampledClip(
        codes=np.round(clip.times * fps, 3),  # float32 key times: 0.9999989 is frame 1
        joints=a,
        translation=clip.translation[:, a],
        rotation=q[:, a],
        scale=clip.scale[:, a],
        scale_moved=scale_moved[a],
        morph_weights=clip.morph_weights,
    )


def _key_rate(character: Character, index: int) -> float:
    """Frames per second of evenly spaced keys (as ``export_stylized`` writes them), else 24."""
    times = [c.times for c in character.animations[index].channels if len(c.times) > 1]
    if not times:
        return 24.0
    t = max(times, key=len)
    step = np.diff(t)
    if step.min() <= 0 or (step.max() - step.min()) > 1e-4 * step.mean():
        return 24.0
    fps = (len(t) - 1) / (t[-1] - t[0])
    return float(round(fps)) if abs(fps - round(fps)) < 1e-3 else round(fps, 3)
