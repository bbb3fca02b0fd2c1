"""Drop accessors and buffer views that nothing references any more from a glTF document being patched.

:mod:`drawover.io.gltf_export` replaces some accessors of the source file (the padded ``weights`` outputs
of the other clips); the replaced ones would stay in the file, unused (the Khronos validator reports each
as ``UNUSED_OBJECT``), and their bytes would stay in the binary chunk. This module removes them and
renumbers every reference, then lays out the binary chunk again without the bytes no view uses.

A document is only tidied when every index into ``accessors`` / ``bufferViews`` it holds is one this module
knows where to find (the core spec's and those of the extensions in :data:`_SAFE_EXTENSIONS`); an
extension it does not know could hold such an index, and renumbering would break it silently.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator

__all__ = ["compact_blob", "drop_unused", "tidy_safe"]

# extensions whose objects hold no accessor or buffer-view index (or only ones handled below)
_SAFE_EXTENSIONS = frozenset(
    {
        "EXT_mesh_gpu_instancing",  # node.extensions: attributes -> accessors (renumbered below)
        "EXT_texture_webp",
        "EXT_texture_avif",
        "KHR_animation_pointer",
        "KHR_lights_punctual",
        "KHR_mesh_quantization",
        "KHR_texture_basisu",
        "KHR_texture_transform",
        "KHR_xmp_json_ld",
    }
)


def tidy_safe(gl: dict) -> bool:
    """Whether every accessor / buffer-view index of ``gl`` sits where this module looks for it."""
    used = set(gl.get("extensionsUsed", [])) | set(gl.get("extensionsRequired", []))
    return all(e in _SAFE_EXTENSIONS or e.startswith("KHR_materials_") for e in used)


def _accessor_sites(gl: dict) -> Iterator[tuple[dict, str]]:
    """Every ``(object, key)`` whose value is an index into ``gl["accessors"]``."""
    for mesh in gl.get("meshes", []):
        for prim in mesh.get("primitives", []):
            attrs = prim.get("attributes", {})
            yield from ((attrs, k) for k in attrs)
            if "indices" in prim:
                yield prim, "indices"
            for t in prim.get("targets") or []:
                yield from ((t, k) for k in t)
    for skin in gl.get("skins", []):
        if "inverseBindMatrices" in skin:
            yield skin, "inverseBindMatrices"
    for anim in gl.get("animations", []):
        for smp in anim.get("samplers", []):
            yield smp, "input"
            yield smp, "output"
    for node in gl.get("nodes", []):
        inst = (node.get("extensions") or {}).get("EXT_mesh_gpu_instancing") or {}
        attrs = inst.get("attributes") or {}
        yield from ((attrs, k) for k in attrs)


def _view_sites(gl: dict) -> Iterator[tuple[dict, str]]:
    """Every ``(object, key)`` whose value is an index into ``gl["bufferViews"]``."""
    for acc in gl.get("accessors", []):
        if "bufferView" in acc:
            yield acc, "bufferView"
        sparse = acc.get("sparse") or {}
        for part in ("indices", "values"):
            if part in sparse:
                yield sparse[part], "bufferView"
    for img in gl.get("images", []):
        if "bufferView" in img:
            yield img, "bufferView"


def _drop(gl: dict, key: str, sites: list[tuple[dict, str]], drop: set[int]) -> None:
    keep = [i for i in range(len(gl.get(key, []))) if i not in drop]
    new = {old: new for new, old in enumerate(keep)}
    for obj, k in sites:
        obj[k] = new[obj[k]]
    gl[key] = [gl[key][i] for i in keep]


def drop_unused(gl: dict, accessors: Collection[int]) -> tuple[int, int]:
    """Remove those of ``accessors`` nothing references, and the buffer views only they used.

    Parameters
    ----------
    gl : dict
        The document (edited in place); the caller checks :func:`tidy_safe` first.
    accessors : collection of int
        Candidates: accessors the caller stopped referencing. Nothing else is removed, so whatever the
        source itself left unused stays as it was.

    Returns
    -------
    (int, int)
        How many accessors and buffer views were removed.
    """
    sites = list(_accessor_sites(gl))
    used = {int(obj[k]) for obj, k in sites}
    drop = {int(a) for a in accessors if int(a) not in used and 0 <= int(a) < len(gl.get("accessors", []))}
    if not drop:
        return 0, 0
    views: set[int] = set()
    for a in drop:
        acc = gl["accessors"][a]
        views.update(int(p["bufferView"]) for p in (acc, *(acc.get("sparse") or {}).values()) if "bufferView" in p)
    _drop(gl, "accessors", sites, drop)
    view_sites = list(_view_sites(gl))
    views -= {int(obj[k]) for obj, k in view_sites}
    if views:
        _drop(gl, "bufferViews", view_sites, views)
    return len(drop), len(views)


def compact_blob(gl: dict, blob: bytes) -> bytes:
    """The binary chunk holding only the bytes some buffer view uses (all views on buffer 0).

    Views keep their order and their byte offset modulo 4 (so every accessor stays aligned); views
    that overlap (a layout some exporters use) leave the blob as it is.
    """
    views = gl.get("bufferViews", [])
    spans = sorted((int(v.get("byteOffset", 0)), int(v["byteLength"]), i) for i, v in enumerate(views))
    if any(a[0] + a[1] > b[0] for a, b in zip(spans, spans[1:], strict=False)):
        return blob
    out: list[bytes] = []
    offset = 0
    for start, length, i in spans:  # a loop over buffer views
        pad = (start - offset) % 4
        out.append(b"\0" * pad + blob[start : start + length])
        views[i]["byteOffset"] = offset + pad
        offset += pad + length
    out.append(b"\0" * (-offset % 4))
    return b"".join(out)
