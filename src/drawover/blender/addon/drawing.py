"""A Grease Pencil layer's strokes at one frame, projected through the shot camera and rasterised as the drawing."""

from __future__ import annotations

import bpy
import numpy as np

from .camera import GLTF_FROM_BLENDER, project
from .raster import ink_rgba, stroke_coverage

#: Grease Pencil's default point radius when a drawing has no ``radius`` attribute (world units).
DEFAULT_RADIUS = 0.01
#: Thinnest stroke drawn, pixels of radius (a hairline still reads as ink).
MIN_RADIUS_PX = 0.75


class DrawingError(Exception):
    """No strokes to rasterise; the message names the object, layer and frame."""


def _point_array(drawing, name: str, width: int, default: float) -> np.ndarray:
    n = len(drawing.attributes["position"].data) if "position" in drawing.attributes else 0
    att = drawing.attributes.get(name)
    if att is None:
        return np.full((n, width) if width > 1 else n, default, np.float64)
    out = np.empty(n * width, np.float32)
    att.data.foreach_get("vector" if width > 1 else "value", out)
    return out.reshape(n, width).astype(np.float64) if width > 1 else out.astype(np.float64)


def layer_strokes(ob: bpy.types.Object, layer_name: str, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World points (Blender space), radii (world units) and stroke ids of ``layer_name`` as shown at ``frame``."""
    if ob is None or ob.type != "GREASEPENCIL":
        raise DrawingError("choose the Grease Pencil object you draw on (drawover panel › Drawing)")
    layer = ob.data.layers.get(layer_name) if layer_name else ob.data.layers.active
    if layer is None:
        names = [la.name for la in ob.data.layers]
        raise DrawingError(f"{ob.name!r} has no layer {layer_name!r}; choose one of {names}")
    fr = layer.get_frame_at(frame)
    if fr is None or fr.drawing is None:
        raise DrawingError(f"layer {layer.name!r} of {ob.name!r} has no drawing at frame {frame}")
    dr = fr.drawing
    pos = _point_array(dr, "position", 3, 0.0)
    if len(pos) == 0:
        raise DrawingError(f"layer {layer.name!r} of {ob.name!r} has no strokes at frame {frame}")
    radius = _point_array(dr, "radius", 1, DEFAULT_RADIUS)
    offsets = np.empty(len(dr.curve_offsets), np.int32)  # strokes + 1 entries: where each stroke's points start
    dr.curve_offsets.foreach_get("value", offsets)
    stroke_id = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    M = np.array(ob.matrix_world) @ np.array(layer.matrix_local)
    world = pos @ M[:3, :3].T + M[:3, 3]
    scale = np.cbrt(abs(np.linalg.det(M[:3, :3])))  # the object's scale thickens strokes too
    return world, radius * scale, stroke_id


def rasterise_layer(ob: bpy.types.Object, layer_name: str, frame: int, camera: dict) -> np.ndarray:
    """The layer's strokes at ``frame`` seen by ``camera`` (a shot camera): ``(H, W, 4) uint8`` ink on transparent."""
    world, radius, stroke_id = layer_strokes(ob, layer_name, frame)
    gltf = world @ GLTF_FROM_BLENDER[:3, :3].T
    xy, depth, px_per_unit = project(camera, gltf)
    r_px = np.maximum(radius * px_per_unit, MIN_RADIUS_PX)
    r_px[~(depth > 0)] = np.nan  # behind the camera: not drawn
    cov = stroke_coverage(xy, r_px, stroke_id, camera["width"], camera["height"])
    return ink_rgba(cov)
