"""Build the UsdSkel stage of :func:`drawover.io.usd_export.export_usd`: skeleton, meshes, blend shapes, clips.

USD matrices are row-major and act on row vectors (``p' = p M``), so drawover's column-vector matrices
are transposed on the way in. Quaternions go in as ``x, y, z, w`` (``Vt.QuatfArray.FromNumpy`` takes the
imaginary part first, as GfQuatf stores it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drawover.io.usd_export import _SPARSE_FRACTION, JointTable, SampledClip
from drawover.io.usd_materials import MaterialWriter, unique_name
from drawover.rig.character import Character, Part

# a vertex whose offset is below this fraction of the character's size does not move: a drawing's offset field
# decays without reaching zero, and dropping offsets this small moves a vertex by at most this x its weight
ZERO_OFFSET = 1e-6


class StageWriter:
    """One in-memory stage being filled; private to :mod:`drawover.io.usd_export`."""

    def __init__(self, character: Character, joints: JointTable, fps: float, out_path: Path) -> None:
        from pxr import Sdf, Tf, Usd, UsdGeom, UsdSkel

        self.c, self.joints, self.fps = character, joints, fps
        self.stage = Usd.Stage.CreateInMemory()
        UsdGeom.SetStageUpAxis(self.stage, UsdGeom.Tokens.y)  # glTF: +Y up, metres
        UsdGeom.SetStageMetersPerUnit(self.stage, 1.0)
        self.stage.SetTimeCodesPerSecond(fps)
        self.stage.SetFramesPerSecond(fps)
        self.root = Sdf.Path("/" + Tf.MakeValidIdentifier(character.name or "character"))
        root = UsdSkel.Root.Define(self.stage, self.root)
        self.stage.SetDefaultPrim(root.GetPrim())
        UsdGeom.Scope.Define(self.stage, self.root.AppendChild("Meshes"))
        UsdGeom.Scope.Define(self.stage, self.root.AppendChild("Animations"))
        self.skel_path = self.root.AppendChild("Skeleton")
        self.skel = UsdSkel.Skeleton.Define(self.stage, self.skel_path)
        self.materials = MaterialWriter(self.stage, self.root.AppendChild("Materials"), character, out_path)
        self.channels = _channel_names(character)
        self.n_meshes = self.n_blend_shapes = 0
        self.zero_offset = ZERO_OFFSET * float(np.ptp(character.mesh.positions, axis=0).max())
        self.ranges: dict[str, tuple[float, float]] = {}  # first and last time code of each animation

    @property
    def textures(self) -> list[Path]:
        return self.materials.textures

    # -- meshes

    def write_meshes(self) -> None:
        from pxr import Tf

        taken: set[str] = set()
        for part in self.c.mesh.parts:
            name = unique_name(Tf.MakeValidIdentifier(part.name or "mesh"), taken)
            self._write_mesh(part, self.root.AppendChild("Meshes").AppendChild(name))
            self.n_meshes += 1

    def _write_mesh(self, part: Part, path) -> None:  # noqa: ANN001 - Sdf.Path
        from pxr import Gf, Sdf, UsdGeom, UsdShade, UsdSkel, Vt

        m, v0, v1 = self.c.mesh, part.vertex_start, part.vertex_stop
        geo = UsdGeom.Mesh.Define(self.stage, path)
        points = m.positions[v0:v1]
        geo.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
        faces = m.faces[part.face_start : part.face_stop] - v0
        geo.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, dtype=np.int32)))
        geo.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.astype(np.int32).ravel()))
        geo.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # a glTF mesh is polygons, not a subdivision cage
        geo.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)  # glTF faces are counter-clockwise
        geo.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([points.min(0), points.max(0)]).astype(np.float32)))
        if m.normals is not None:
            geo.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(m.normals[v0:v1].astype(np.float32)))
            geo.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        if m.uv is not None:
            st = m.uv[v0:v1] * [1.0, -1.0] + [0.0, 1.0]  # glTF's V runs down the image, USD's up
            pv = UsdGeom.PrimvarsAPI(geo).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex)
            pv.Set(Vt.Vec2fArray.FromNumpy(st.astype(np.float32)))
        binding = UsdSkel.BindingAPI.Apply(geo.GetPrim())
        binding.CreateSkeletonRel().SetTargets([self.skel_path])
        bones = m.bone_index[v0:v1]
        weights = m.bone_weight[v0:v1]
        joint = self.joints.of_bone[bones]
        used = np.unique(joint[weights > 0]) if np.any(weights > 0) else np.unique(joint)
        local = np.searchsorted(used, joint)
        local[weights <= 0] = 0  # an unused influence slot: weight 0 on the mesh's first joint
        k = bones.shape[1]
        binding.CreateJointsAttr([self.joints.paths[j] for j in used])
        binding.CreateJointIndicesPrimvar(False, k).Set(Vt.IntArray.FromNumpy(local.astype(np.int32).ravel()))
        binding.CreateJointWeightsPrimvar(False, k).Set(Vt.FloatArray.FromNumpy(weights.astype(np.float32).ravel()))
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))  # points are already in bind space
        self._write_blend_shapes(binding, path, v0, v1)
        material = self.materials.material(part)
        if self.materials.double_sided(part):
            geo.CreateDoubleSidedAttr(True)
        if material is not None:
            UsdShade.MaterialBindingAPI.Apply(geo.GetPrim()).Bind(material)

    def _write_blend_shapes(self, binding, path, v0: int, v1: int) -> None:  # noqa: ANN001 - pxr objects
        from pxr import Tf, UsdSkel, Vt

        d = self.c.mesh.morph_positions[:, v0:v1]
        moving = np.abs(d).max(axis=2, initial=0.0) > self.zero_offset  # (M, n)
        tokens, targets, taken = [], [], set()
        for mi in np.flatnonzero(moving.any(axis=1)):  # a loop over morph targets
            name = unique_name(Tf.MakeValidIdentifier(self.c.mesh.morph_names[mi] or f"target{mi}"), taken)
            shape = UsdSkel.BlendShape.Define(self.stage, path.AppendChild(name))
            idx = np.flatnonzero(moving[mi])
            if len(idx) <= _SPARSE_FRACTION * (v1 - v0):
                shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(d[mi, idx].astype(np.float32)))
                shape.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(idx.astype(np.int32)))
            else:
                shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(d[mi].astype(np.float32)))
            tokens.append(self.channels[mi])
            targets.append(shape.GetPath())
        if tokens:
            binding.CreateBlendShapesAttr(tokens)
            binding.CreateBlendShapeTargetsRel().SetTargets(targets)
            self.n_blend_shapes += len(tokens)

    # -- skeleton and clips

    def write_animation(self, clip: SampledClip, name: str):  # noqa: ANN201 - Sdf.Path
        from pxr import Tf, UsdSkel, Vt

        parent = self.root.AppendChild("Animations")
        taken = {p.GetName() for p in self.stage.GetPrimAtPath(parent).GetChildren()}
        path = parent.AppendChild(unique_name(Tf.MakeValidIdentifier(name or "clip"), taken))
        anim = UsdSkel.Animation.Define(self.stage, path)
        anim.CreateJointsAttr([self.joints.paths[j] for j in self.joints.animated[clip.joints]])
        scales = np.where(self.joints.split[clip.joints][None, :, None], 1.0, clip.scale)  # see JointTable.split
        tr, ro, sc = anim.CreateTranslationsAttr(), anim.CreateRotationsAttr(), anim.CreateScalesAttr()
        anim.CreateBlendShapesAttr(list(self.channels))
        bw = anim.CreateBlendShapeWeightsAttr()
        for t, code in enumerate(clip.codes):  # a loop over frames: USD writes one sample per call
            tr.Set(Vt.Vec3fArray.FromNumpy(clip.translation[t].astype(np.float32)), code)
            ro.Set(Vt.QuatfArray.FromNumpy(clip.rotation[t].astype(np.float32)), code)
            sc.Set(Vt.Vec3hArray.FromNumpy(scales[t].astype(np.float16)), code)
            bw.Set(Vt.FloatArray.FromNumpy(clip.morph_weights[t].astype(np.float32)), code)
        self.ranges[str(path)] = (float(clip.codes[0]), float(clip.codes[-1])) if len(clip.codes) else (0.0, 0.0)
        return path

    def finish(self, bound) -> None:  # noqa: ANN001 - Sdf.Path or None
        from pxr import UsdSkel, Vt

        self.skel.CreateJointsAttr(list(self.joints.paths))
        self.skel.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(self.joints.rest.transpose(0, 2, 1).copy()))
        self.skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(self.joints.bind.transpose(0, 2, 1).copy()))
        if bound is not None:
            UsdSkel.BindingAPI.Apply(self.skel.GetPrim()).CreateAnimationSourceRel().SetTargets([bound])
            start, end = self.ranges[str(bound)]
            self.stage.SetStartTimeCode(start)
            self.stage.SetEndTimeCode(end)

    def save(self, path: Path) -> None:
        """Write the stage as crate (binary) or text by ``path``'s target suffix, whatever ``path`` is named."""
        from pxr import Sdf

        fmt = "usda" if self.materials.out_path.suffix.lower() == ".usda" else "usdc"
        layer = Sdf.Layer.New(Sdf.FileFormat.FindById(fmt), str(path))
        if layer is None:
            raise OSError(f"USD could not create {path}")
        layer.TransferContent(self.stage.GetRootLayer())
        if not layer.Save():
            raise OSError(f"USD could not write {path}")


def _channel_names(character: Character) -> tuple[str, ...]:
    """A unique blend-shape channel name per morph target: its name, or name_<mesh node> where names repeat."""
    from pxr import Tf

    m, sk = character.mesh, character.skeleton
    names = [Tf.MakeValidIdentifier(n or f"target{i}") for i, n in enumerate(m.morph_names)]
    counts = {n: names.count(n) for n in set(names)}
    taken: set[str] = set()
    out = []
    for i, n in enumerate(names):
        base = n if counts[n] == 1 else f"{n}_{Tf.MakeValidIdentifier(sk.names[m.morph_node[i]])}"
        out.append(unique_name(base, taken))
    return tuple(out)
