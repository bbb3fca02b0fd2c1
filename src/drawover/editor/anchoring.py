"""Anchors in the editor: a click snapped to the character's lines and to the ink, and each anchor's edits.

A click on the rendering snaps to the nearest visible line point of the posed mesh (the chains the
correspondence stage traces along, :func:`~drawover.editor.snap.snap_to_chains`) and is checked against the
mesh's triangle edges; a click on the drawing snaps to the nearest ink (or stays where it is with none near).
An anchor is the pair, added, dragged (one end at a time, re-snapped) or deleted as one edit
(:mod:`drawover.editor.edits`). :meth:`Anchoring.anchors_view` gives both ends in the image and the curves traced
between consecutive anchors.

:class:`Anchoring` is a part of :class:`~drawover.editor.session.Session` (a mixin): it uses the session's lock,
state and edits.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from drawover.errors import DrawoverError
from drawover.geometry.mesh import edge_keys
from drawover.stylize.example_warp import mesh_points

from . import edits
from .errors import EditorError
from .pose_ops import rounded
from .snap import snap_to_chains
from .values import brief, numbers

__all__ = ["INK_SNAP_PX", "MESH_SNAP_PX", "Anchoring"]

MESH_SNAP_PX = 30.0
INK_SNAP_PX = 40.0


class Anchoring:
    """The session's anchors (see the module notes)."""

    def _check_xy(self, xy: Any, what: str) -> np.ndarray:
        W, H = self.camera.width, self.camera.height
        p = numbers(xy, 2, 1e9)
        if p is None:
            raise EditorError(422, f"{what} must be [x, y] in pixels (two numbers), not {brief(xy)}")
        if not (0 <= p[0] <= W and 0 <= p[1] <= H):
            raise EditorError(
                422, f"{what} ({p[0]:g}, {p[1]:g}) is outside the {W}x{H} image; click inside the picture"
            )
        return p

    def snap_mesh(self, frame: int, xy: Any) -> dict[str, Any]:
        """Snap a click to the nearest visible line point of the rendering at ``frame``."""
        with self.lock:
            self.example_index(frame)
            p = self._check_xy(xy, "the click")
            s = snap_to_chains(self._example_frame(frame).chains, p, MESH_SNAP_PX)
            if s is None:
                raise EditorError(422, "no visible line of the character near that click; click on one of its lines")
            self._check_mesh_point(s.anchor)
            return {"mesh": s.anchor, "at": [round(s.at[0], 2), round(s.at[1], 2)], "distance": round(s.distance, 2)}

    def _check_mesh_point(self, m: dict[str, Any]) -> None:
        """What :func:`~drawover.shot.validate_shot` checks of a mesh point, with the edges indexed once."""
        n = self.character.mesh.n_vertices
        if self._edge_keys is None:
            self._edge_keys = edge_keys(self.character.mesh.faces, n)
        ids = [m["vertex"]] if "vertex" in m else list(m["edge"])
        ok = all(0 <= int(v) < n for v in ids)
        if ok and "edge" in m:
            key = min(ids) * n + max(ids)
            i = int(np.searchsorted(self._edge_keys, key))
            ok = i < len(self._edge_keys) and self._edge_keys[i] == key and ids[0] != ids[1]
        if not ok:
            raise EditorError(422, f"that line point ({m}) is not a point of the mesh; click on another line")

    def snap_ink(self, frame: int, xy: Any) -> dict[str, Any]:
        """Snap a click to the nearest ink of the drawing at ``frame`` (or keep it if there is none near)."""
        with self.lock:
            self.example_index(frame)
            p = self._check_xy(xy, "the click")
            q = self._ink(frame).snap(p, INK_SNAP_PX)
            if q is None:
                return {"xy": [round(float(p[0]), 2), round(float(p[1]), 2)], "on_ink": False}
            return {"xy": [q[0], q[1]], "on_ink": True}

    def add_anchor(self, frame: int, mesh_xy: Any, xy: Any) -> int:
        """Add an anchor: ``mesh_xy`` snaps to a line of the rendering, ``xy`` to the drawing's ink."""
        with self.lock:
            k = self.example_index(frame)
            self._check_xy(mesh_xy, "the point on the rendering")
            self._check_xy(xy, "the point on the drawing")
            m = self.snap_mesh(frame, mesh_xy)
            d = self.snap_ink(frame, xy)
            entry = {**m["mesh"], "xy": d["xy"]}
            anchors = self.doc["examples"][k].get("anchors", [])
            if anchors == "auto":
                anchors = []
            if any(_same_point(a, entry) for a in anchors):
                raise EditorError(409, "that line point already has an anchor; drag the existing one instead")

            # the entry comes from snap_mesh/snap_ink: checked there
            self.edit(lambda doc: edits.add_anchor(doc, self.example_index(frame, doc), entry), anchors_of=None)
            return len(self.doc["examples"][k]["anchors"]) - 1

    def _anchor_index(self, frame: int, index: Any) -> tuple[int, int]:
        k = self.example_index(frame)
        anchors = self.doc["examples"][k].get("anchors", [])
        if anchors == "auto" or not isinstance(index, int) or not 0 <= index < len(anchors):
            raise EditorError(404, f"frame {frame} has no anchor {index!r}")
        return k, index

    def move_anchor(self, frame: int, index: int, mesh_xy: Any = None, xy: Any = None,
                    gesture: str | None = None) -> bool:  # fmt: skip
        """Drag an anchor's rendering end (re-snaps to the lines) or drawing end (re-snaps to the ink).

        Returns False, changing nothing, when the ends snap back to where the anchor already is.
        """
        with self.lock:
            k, i = self._anchor_index(frame, index)
            new: dict[str, Any] = {}
            if mesh_xy is not None:
                self._check_xy(mesh_xy, "the dragged end")  # a refusal that names the drag, not a click
                new.update(self.snap_mesh(frame, mesh_xy)["mesh"])
            if xy is not None:
                self._check_xy(xy, "the dragged end")
                new["xy"] = self.snap_ink(frame, xy)["xy"]
            if not new:
                raise EditorError(400, "give mesh_xy (rendering end) or xy (drawing end) to move the anchor to")
            now = self.doc["examples"][k]["anchors"][i]
            if all(now.get(f) == v for f, v in new.items()):
                return False  # snapped back to the same place: no edit, no undo step

            self.edit(lambda doc: edits.move_anchor(doc, self.example_index(frame, doc), i, new), gesture,
                      anchors_of=None)  # ditto
            return True

    def delete_anchor(self, frame: int, index: int) -> None:
        """Remove one anchor."""
        with self.lock:
            k, i = self._anchor_index(frame, index)
            self.edit(lambda doc: edits.delete_anchor(doc, self.example_index(frame, doc), i), anchors_of=None)

    def anchors_view(self, frame: int, curves: bool = True) -> dict[str, Any]:
        """Each anchor's two ends in the image (the mesh point as posed now, and the drawing point).

        With ``curves`` also the matched curves the correspondence stage traces between consecutive anchors.
        """
        with self.lock:
            k = self.example_index(frame)
            shot = self.shot
            ex = shot.examples[k]
            anchors = list(ex.anchors) if ex.anchors != "auto" else []
            at = self.camera.project(mesh_points(anchors, self._example_frame(frame).vertices))[0] if anchors else []
            out = []
            for a, p in zip(anchors, at, strict=True):
                mesh = {"vertex": a.vertex} if a.vertex is not None else {"edge": list(a.edge), "t": a.t}
                out.append({"mesh_at": rounded(p, 2), "xy": list(a.xy), "mesh": mesh})
        # not under the lock: tracing takes a while and clicks (snaps) and frames must not wait behind it
        found, notes = self._curves(frame, anchors) if curves and len(anchors) >= 2 else ([], [])
        return {"frame": frame, "anchors": out, "pairs_count": len(ex.pairs), "curves": found, "notes": notes,
                "with_curves": curves}  # fmt: skip

    def _curves(self, frame: int, anchors: list) -> tuple[list[dict[str, Any]], list[str]]:
        """Matched curves between consecutive anchors, and what the correspondence stage said about them."""
        if self.shot.examples[self.example_index(frame)].pairs:
            return [], ["this drawing brings its own dense pairs, so the lines between anchors are not traced"]
        try:
            found = self.correspondences(frame)
        except DrawoverError as err:
            return [], [" ".join(str(err).split())]
        curves = [{"mesh": np.round(c.mesh_curve, 1).tolist(), "ink": np.round(c.drawing_curve, 1).tolist(),
                   "used": bool(c.used), "anchors": list(c.anchors)} for c in found.curves]  # fmt: skip
        return curves, [w.message for w in found.warnings]


def _same_point(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if "vertex" in a and "vertex" in b:
        return a["vertex"] == b["vertex"]
    if "edge" in a and "edge" in b:
        ea, eb = a["edge"], b["edge"]
        if ea == eb:
            return abs(a["t"] - b["t"]) < 1e-9
        if ea == eb[::-1]:
            return abs(a["t"] - (1 - b["t"])) < 1e-9
    return False
