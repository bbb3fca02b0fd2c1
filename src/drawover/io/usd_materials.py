"""glTF materials as UsdPreviewSurface for :func:`drawover.io.usd_export.export_usd`.

What carries over: ``baseColorFactor`` (linear, as both formats store it) as ``diffuseColor`` and, where
the material is not opaque, ``opacity`` (``MASK``: with ``opacityThreshold`` = ``alphaCutoff``);
``metallicFactor`` and ``roughnessFactor``; the base colour texture (PNG or JPEG) through a ``UsdUVTexture``
reading ``primvars:st``, scaled by the factor, with the sampler's wrap modes. A ``.usdc`` cannot hold
images, so each texture is written once beside it as ``<stem>_<image>.png`` (or ``.jpg``) and referenced by
a relative path. Normal, occlusion, emissive and metallic-roughness maps, texture transforms and ``TEXCOORD_1`` are
not exported.
"""

from __future__ import annotations

import base64
from pathlib import Path
from urllib.parse import unquote

from drawover.io.files import atomic_write_bytes
from drawover.io.gltf_data import GltfData, read_document
from drawover.rig.character import Character, Part

_WRAP = {33071: "clamp", 33648: "mirror", 10497: "repeat"}
_IMAGE_KINDS = ((b"\x89PNG", "png"), (b"\xff\xd8", "jpg"))


class MaterialWriter:
    """Materials of one character, defined on first use; private to the USD export."""

    def __init__(self, stage, scope, character: Character, out_path: Path) -> None:  # noqa: ANN001 - pxr objects
        self.stage, self.scope, self.c, self.out_path = stage, scope, character, out_path
        self.textures: list[Path] = []
        self._materials: dict[int, object] = {}
        self._images: dict[int, str | None] = {}
        self._names: set[str] = set()
        self._image_names: set[str] = set()
        self.doc = self.reader = None
        if character.source is not None and Path(character.source).suffix.lower() in (".glb", ".gltf"):
            doc, raw, blob = read_document(Path(character.source))
            self.doc, self.reader = doc, GltfData(Path(character.source), doc, raw, blob)

    def _gltf_material(self, part: Part) -> int | None:
        if self.doc is None or not (0 <= part.mesh_index < len(self.doc.meshes)):
            return None
        prims = self.doc.meshes[part.mesh_index].primitives
        index = prims[part.primitive_index].material if part.primitive_index < len(prims) else None
        return index if index is not None and 0 <= index < len(self.doc.materials) else None

    def double_sided(self, part: Part) -> bool:
        """Whether the part's glTF material is double-sided."""
        index = self._gltf_material(part)
        return bool(index is not None and self.doc.materials[index].doubleSided)

    def material(self, part: Part):  # noqa: ANN201 - UsdShade.Material or None
        """The UsdShade material of ``part`` (None when its primitive has none)."""
        index = self._gltf_material(part)
        if index is None:
            return None
        if index not in self._materials:
            self._materials[index] = self._define(index)
        return self._materials[index]

    def _define(self, index: int):  # noqa: ANN202 - UsdShade.Material
        from pxr import Gf, Sdf, Tf, UsdShade

        gm = self.doc.materials[index]
        name = unique_name(Tf.MakeValidIdentifier(gm.name or f"material{index}"), self._names)
        path = self.scope.AppendChild(name)
        material = UsdShade.Material.Define(self.stage, path)
        shader = UsdShade.Shader.Define(self.stage, path.AppendChild("PreviewSurface"))
        shader.CreateIdAttr("UsdPreviewSurface")
        pbr = gm.pbrMetallicRoughness
        factor = list(pbr.baseColorFactor) if pbr is not None and pbr.baseColorFactor is not None else [1.0] * 4
        metallic = pbr.metallicFactor if pbr is not None and pbr.metallicFactor is not None else 1.0
        roughness = pbr.roughnessFactor if pbr is not None and pbr.roughnessFactor is not None else 1.0
        mode = (gm.alphaMode or "OPAQUE").upper()
        shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*factor[:3]))
        shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(float(metallic))
        shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(roughness))
        if mode != "OPAQUE":
            shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(float(factor[3]))
        if mode == "MASK":
            cutoff = gm.alphaCutoff if gm.alphaCutoff is not None else 0.5
            shader.CreateInput("opacityThreshold", Sdf.ValueTypeNames.Float).Set(float(cutoff))
        info = pbr.baseColorTexture if pbr is not None else None
        if info is not None and (info.texCoord or 0) == 0 and info.index is not None:
            self._texture(path, shader, info.index, factor, mode != "OPAQUE")
        material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        return material

    def _texture(self, path, shader, tex_index: int, factor: list, alpha: bool) -> None:  # noqa: ANN001
        from pxr import Gf, Sdf, UsdShade

        if not (0 <= tex_index < len(self.doc.textures)):
            return
        tex = self.doc.textures[tex_index]
        asset = self._image_file(tex.source) if tex.source is not None else None
        if asset is None:
            return
        reader = UsdShade.Shader.Define(self.stage, path.AppendChild("stReader"))
        reader.CreateIdAttr("UsdPrimvarReader_float2")
        reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
        image = UsdShade.Shader.Define(self.stage, path.AppendChild("BaseColorTexture"))
        image.CreateIdAttr("UsdUVTexture")
        image.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(asset))
        image.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
        image.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*factor))
        wrap = (10497, 10497)
        if tex.sampler is not None and 0 <= tex.sampler < len(self.doc.samplers):
            smp = self.doc.samplers[tex.sampler]
            wrap = (smp.wrapS or 10497, smp.wrapT or 10497)
        image.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set(_WRAP.get(wrap[0], "repeat"))
        image.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set(_WRAP.get(wrap[1], "repeat"))
        st = reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
        image.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(st)
        rgb = image.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
        shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(rgb)
        if alpha:
            a = image.CreateOutput("a", Sdf.ValueTypeNames.Float)
            shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).ConnectToSource(a)

    def _image_file(self, index: int) -> str | None:
        """Write glTF image ``index`` beside the output once; its relative asset path (None if not PNG/JPEG)."""
        if index in self._images:
            return self._images[index]
        self._images[index] = None
        if not (0 <= index < len(self.doc.images)):
            return None
        img = self.doc.images[index]
        if img.bufferView is not None:
            data, start, length, _ = self.reader.buffer_view(img.bufferView)
            raw = bytes(data[start : start + length])
        elif img.uri and img.uri.startswith("data:"):
            raw = base64.b64decode(img.uri.split(",", 1)[1])
        elif img.uri:
            file = Path(self.c.source).parent / unquote(img.uri)
            raw = file.read_bytes() if file.is_file() else b""
        else:
            return None
        ext = next((e for magic, e in _IMAGE_KINDS if raw.startswith(magic)), None)
        if ext is None:
            return None
        from pxr import Tf

        uri_stem = Path(unquote(img.uri)).stem if img.uri and not img.uri.startswith("data:") else ""
        stem = Tf.MakeValidIdentifier(img.name or uri_stem or f"image{index}")
        name = f"{self.out_path.stem}_{unique_name(stem, self._image_names)}.{ext}"
        atomic_write_bytes(self.out_path.parent / name, raw)
        self.textures.append(self.out_path.parent / name)
        self._images[index] = f"./{name}"
        return self._images[index]


def unique_name(name: str, taken: set[str]) -> str:
    """``name``, or ``name_2``, ``name_3`` ... the first not in ``taken`` (which it joins): USD prim names."""
    out, k = name, 2
    while out in taken:
        out, k = f"{name}_{k}", k + 1
    taken.add(out)
    return out
