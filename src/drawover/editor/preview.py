"""The editor's side of the one per-example solver: what it keeps between edits, and the quick stand-in.

The preview of an example is :func:`drawover.stylize.example.solve_example` — the function the pipeline runs for
every example — given the editor's caches through its ``correspond`` callable (:class:`CorrespondenceCache`) and
the pipeline's pose-fit callable (:class:`FitCache`). Where another example's range reaches this one's frame the
pipeline solves the examples against each other, and the preview is the whole shot's stylized frame; so what
the editor previews is what export writes.

Keys say what a result depends on: a correspondence on the example's anchors and drawing (a digest of its bytes),
and on the posed mesh it was found on (a digest of its vertices, so an overlapping pass that moves the mesh finds
it again); a pose fit on every example's timing and pose and on the anchors and drawing of every ``"auto"`` one.

:class:`Previewing` is the session's part that renders frames, previews and the stylized result with them; the
caches and :func:`~drawover.editor.solve_cache.carry_over`, the quick stand-in for stage 2 while an anchor is
dragged, are in :mod:`~drawover.editor.solve_cache`.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import io
from collections.abc import Callable
from typing import Any

import numpy as np
from PIL import Image

from drawover.rig.clip import Clip
from drawover.rig.skinning import pose_clip
from drawover.shot import Shot
from drawover.stylize.assemble import example_weights
from drawover.stylize.example import (
    ExampleContext,
    PosedFrame,
    example_drawing,
    posed_frame,
    shown_vertices,
    solve_example,
)
from drawover.stylize.example_pose import edited_clip, fit_drawing
from drawover.stylize.pipeline import StylizeResult, example_frames, stylize, stylized_vertices
from drawover.view.render import RenderStyle, render_buffers

from .cache import key_of
from .document import strip_pairs
from .errors import EditorError
from .solve_cache import CorrespondenceCache, FitCache, carry_over, vertex_key

__all__ = ["CorrespondenceCache", "FitCache", "Previewing", "carry_over", "check_scale", "encode_png", "vertex_key"]


def encode_png(image: np.ndarray) -> bytes:
    """An RGBA image as PNG bytes, quickly (light compression: these go to the browser on this computer)."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def check_scale(scale: float) -> None:
    """:class:`EditorError` 400 unless ``scale`` (a picture's size relative to the camera's) is in 0.2..1."""
    if not 0.2 <= scale <= 1.0:
        raise EditorError(400, f"scale {scale!r}: use a value between 0.2 and 1")


class Previewing:
    """The session's frames, previews and stylized result (a part of :class:`~drawover.editor.session.Session`).

    Frames are rendered by the toon renderer from the pose-edited clip (what one draws over), the source clip or
    the stylized result; the preview at a drawing frame is the export's solve there (see the module notes).
    """

    def _example_frame(self, frame: int) -> PosedFrame:
        """The posed mesh at ``frame`` as the user sees it, rendered (cached while the pose stays the same)."""
        return self._posed_at(frame, self.edited(), self._pose_key())

    def _posed_at(self, frame: int, clip: Clip, pose_key: str) -> PosedFrame:
        """The mesh at ``frame`` of ``clip`` (whose poses ``pose_key`` names) rendered as the pipeline renders it."""

        def make() -> PosedFrame:
            G, bind = example_frames(self.character, clip, [frame])
            return posed_frame(self.context, shown_vertices(self.character, G[0], bind[0]))

        return self.cache.get("posed", (frame, pose_key), make)

    def _drawing_id(self, rel: str) -> str:
        """Identity of a drawing file's content, for cache keys: a digest of its bytes.

        Where the file is does not enter: a drawing waiting to be saved and the same drawing saved beside the shot
        are one, so a Save keeps every trace, fit and preview made from it. The digest is read once per file stamp
        (path, modification time, size).
        """
        try:
            p = self.pending.get(rel) or self._own_file(rel, -1)
            st = p.stat()
        except EditorError:  # outside the shot folder: never read (its solve is refused)
            return f"outside:{rel}"
        except OSError:
            return f"missing:{rel}"

        def digest() -> str:
            try:
                return hashlib.blake2b(p.read_bytes(), digest_size=16).hexdigest()
            except OSError:
                return f"missing:{rel}"

        return self.cache.get("digest", (str(p), st.st_mtime_ns, st.st_size), digest)

    def _describe(self, doc: dict[str, Any]) -> Callable[[int], tuple]:
        """What each example's stage 2 depends on in ``doc`` (:class:`.preview.CorrespondenceCache`), read now
        (under the lock: a drawing saved or changed on disk later does not change what these keys name)."""
        described = []
        for e in doc["examples"]:
            anchors = e.get("anchors")
            key = key_of([anchors, e.get("pose") == "auto", id(e.get("pairs"))])
            described.append((e["frame"], key, self._drawing_id(e["drawing"]), copy.deepcopy(anchors)))
        return described.__getitem__

    def _solve_shot(self) -> Shot:
        """The current shot with drawings uploaded but not saved yet read from where they wait (under the lock).

        A drawing on disk must be inside the shot folder (:meth:`~.session.Session._own_file`, 403 otherwise)."""
        shot = self.shot
        examples = tuple(dataclasses.replace(ex, drawing=self.pending.get(e["drawing"])
                                             or self._own_file(e["drawing"], e["frame"]))
                         for ex, e in zip(shot.examples, self.doc["examples"], strict=True))  # fmt: skip
        return dataclasses.replace(shot, examples=examples)

    def _context(self, shot: Shot) -> ExampleContext:
        if shot.layers == self.context.layers:
            return self.context
        return dataclasses.replace(self.context, layers=shot.layers)

    def _example_drawing_of(self, shot: Shot, k: int) -> Callable[[], tuple]:
        """How to read :func:`~drawover.stylize.example.example_drawing` of ``shot`` (from :meth:`_solve_shot`),
        keyed now (under the lock); the reading (cached) can run outside it."""
        e = self.doc["examples"][k]
        anchors = e.get("anchors")
        key = ("example", k, self._drawing_id(e["drawing"]), isinstance(anchors, list) and len(anchors) > 0)
        size = (self.camera.width, self.camera.height)
        return lambda: self.cache.get("drawing", key, lambda: example_drawing(shot, k, size))

    def correspondences(self, frame: int, quick: bool = False):
        """Stage 2 at the example frame, on the pose as shown (cached), as the pipeline finds it.

        Parameters
        ----------
        frame : int
        quick : bool
            When the full result for the current anchors is not ready, return at once the earlier result
            with the curves next to changed anchors left out (:func:`~drawover.editor.preview.carry_over`).

        Raises
        ------
        BadShotError
            When the correspondence stage refuses the anchors (no ink near one, two at one place, ...).
        """
        with self.lock:
            k = self.example_index(frame)
            shot = self._solve_shot()
            clip, key = self.edited(), self._pose_key()
            drawing_of = self._example_drawing_of(shot, k)
            hook = self._found.hook(self._describe(self.doc), quick, self.lock)
        # rendering and tracing take a while: other requests (scrubbing, posing) go on meanwhile; the inputs are
        # snapshots
        return hook(self._context(shot), shot, k, self._posed_at(frame, clip, key), drawing_of()[0])

    def render_png(self, frame: int, mode: str = "edited", style: str = "toon", scale: float = 1.0,
                   opaque: bool = False) -> bytes:  # fmt: skip
        """A frame as PNG bytes.

        Parameters
        ----------
        frame : int
            Clip frame.
        mode : {"original", "edited", "stylized"}
            The source clip, the clip with the pose edits (R(t), what one draws over), or the stylized result.
        style : {"toon", "lines"}
        scale : float
            Image size relative to the camera's (0.25..1); the editor renders drags at half size.
        opaque : bool
            Toon frames over white (for drawing over) instead of transparent.
        """
        frame = self._frame_arg(frame)
        if mode not in ("original", "edited", "stylized"):
            raise EditorError(400, f"mode {mode!r}: use original, edited or stylized")
        if style not in ("toon", "lines"):
            raise EditorError(400, f"style {style!r}: use toon or lines")
        check_scale(scale)
        with self.lock:
            if mode == "original":
                dep = ""
            elif mode == "edited":
                dep = self._pose_key()
            else:
                dep = self._stylize_key()
            key = (mode, dep, frame, style, round(scale, 3), opaque)
            if ("frame", key) in self.cache:
                return self.cache.get("frame", key)
            if mode != "stylized":
                V = self._vertices(frame, mode)
        if mode == "stylized":  # the first stylized frame solves the whole shot: not under the lock
            V = stylized_vertices(self.character, self.stylized(), np.array([frame]))[0]
        png = encode_png(self._draw(V, style, scale, opaque))
        with self.lock:
            return self.cache.keep("frame", key, png)

    def _vertices(self, frame: int, mode: str) -> np.ndarray:
        if mode == "original":
            return pose_clip(self.character, self.clip, [frame])[0]
        return pose_clip(self.character, self.edited(), [frame])[0]

    def _draw(self, V: np.ndarray, style: str, scale: float, opaque: bool, quick_lines: bool = False) -> np.ndarray:
        mesh = self.character.mesh
        cam = self.camera
        if scale != 1.0:
            cam = cam.with_size(max(16, round(cam.width * scale)), max(16, round(cam.height * scale)))
        extra: dict[str, Any] = {}
        if (quick_lines or scale < 1.0) and "line_method" in RenderStyle.__dataclass_fields__:
            extra["line_method"] = "face-pair"  # drags, playback and the live preview: the renderer's quicker lines
        st = RenderStyle(lines_only=style == "lines", background=(1.0, 1.0, 1.0, 1.0) if opaque else None, **extra)
        return render_buffers(cam, V, mesh.faces, mesh.colors, st, weld=self.weld, topology=self.topology).image

    def _stylize_key(self) -> str:
        doc = strip_pairs(self.doc)
        doc["examples"] = [{**e, "drawing": self._drawing_id(e["drawing"]), "pairs": id(full.get("pairs"))}
                           for e, full in zip(doc["examples"], self.doc["examples"], strict=True)]  # fmt: skip
        return key_of(doc)

    def _export_key(self) -> str:
        """What the export's pose-edited clip depends on: every pose, and what the ``"auto"`` ones are fitted to."""
        return key_of([[e["frame"], e["before"], e["after"], e.get("pose")]
                     + ([e.get("anchors"), self._drawing_id(e["drawing"])] if e.get("pose") == "auto" else [])
                     for e in self.doc["examples"]])  # fmt: skip

    def _fitter(self, shot: Shot):
        """The pose fits of ``shot`` (from :meth:`_solve_shot`) through the cache, keyed by the state now."""
        key = self._export_key()
        return self._fits.hook(lambda k: (key, k), shot, self.character, self.camera,
                               lambda k: fit_drawing(shot, k, self.camera))  # fmt: skip

    def _export_clip(self, shot: Shot) -> tuple[Callable[[], Clip], str]:
        """How to make the pose-edited clip as the export makes it, and its key (called under the lock).

        The maker runs the ``pose: "auto"`` fits (seconds each the first time): call it outside the lock. It raises
        :class:`~drawover.errors.SolverError` for a fit that does not converge or explains only part of the drawing.
        """
        if not any(e.get("pose") == "auto" for e in self.doc["examples"]):
            clip = self.edited()
            return lambda: clip, self._pose_key()
        key, fitter = self._export_key(), self._fitter(shot)
        return lambda: self.cache.get("clip", ("export", key), lambda: edited_clip(shot, self.character, self.clip,
                                                                                fitter=fitter)), key  # fmt: skip

    def stylized(self, progress: Callable[[str], None] | None = None) -> StylizeResult:
        """The whole shot stylized by :func:`~drawover.stylize.pipeline.stylize` (cached per state).

        Drawings uploaded but not saved yet are used from where they wait; the editor's correspondences and pose
        fits are reused. The solve runs outside the session's lock, on a snapshot of the shot. ``progress`` gets
        the pipeline's stage labels; what it raises (a cancelled job) stops the solve.
        """
        with self.lock:
            key = self._stylize_key()
            if ("stylized", key) in self.cache:
                return self.cache.get("stylized", key)
            shot = self._solve_shot()
            fitter = self._fitter(shot)
            hook = self._found.hook(self._describe(self.doc), False, self.lock)
        result = stylize(shot, self.character, self.clip, self.camera, context=self._context(shot), correspond=hook,
                         fitter=fitter, progress=progress)  # fmt: skip
        with self.lock:
            return self.cache.keep("stylized", key, result)

    def keep_stylized(self) -> Callable[[StylizeResult], None]:
        """A callback that keeps a result solved elsewhere for the shot as it is now (the export's solve of the
        saved shot) as its stylized result: the first stylized frame after an export is drawn at once."""
        with self.lock:
            key = self._stylize_key()

        def keep(result: StylizeResult) -> None:
            with self.lock:
                if self._stylize_key() == key:  # else the shot changed meanwhile: the result is not of this state
                    self.cache.keep("stylized", key, result)

        return keep

    def _overlapped(self, k: int) -> bool:
        """Whether another example's range reaches example ``k``'s frame (then the pipeline solves them together)."""
        ex = self.doc["examples"]
        alpha = example_weights(self.clip.n_frames, [(e["frame"], e["before"], e["after"]) for e in ex])
        others = alpha[ex[k]["frame"]].copy()
        others[k] = 0.0
        return bool(np.any(others > 0))

    def preview_vertices(self, frame: int, quick: bool = False) -> np.ndarray:
        """The stylized mesh at the example frame ``frame``: what the export shows there. ``-> (V, 3)`` world.

        The example is solved by :func:`~drawover.stylize.example.solve_example`, as the pipeline solves it; where
        another example's range reaches this frame, the whole shot is stylized (:meth:`stylized`). ``quick``: right
        after an anchor changed, the earlier curves that did not change are used (see :meth:`correspondences`)
        and the other examples are not solved against this one.
        """
        with self.lock:
            k = self.example_index(frame)
            if self._overlapped(k) and not quick:
                whole = True
            else:
                whole = False
                shot = self._solve_shot()
                make_clip, key = self._export_clip(shot)
                drawing_of = self._example_drawing_of(shot, k)
                hook = self._found.hook(self._describe(self.doc), quick, self.lock)
        # fits, rendering, reading the drawing and solving: not under the lock (clicks and frames go on meanwhile)
        if whole:  # the first stylized frame solves the whole shot
            return stylized_vertices(self.character, self.stylized(), np.array([frame]))[0]
        clip = make_clip()
        G, bind = example_frames(self.character, clip, [frame])
        posed, drawing = self._posed_at(frame, clip, key), drawing_of()
        sol = solve_example(self._context(shot), shot, k, G[0], bind[0], drawing, frame=posed, correspond=hook)
        return shown_vertices(self.character, G[0], bind[0] + sol.offsets)

    def preview_png(self, frame: int, scale: float = 1.0, quick: bool = False) -> bytes:
        """The stylized frame at the example frame ``frame`` (:meth:`preview_vertices`; transparent PNG).

        ``quick`` (and any ``scale`` below 1) draws the quicker face-pair lines; the full-size full preview is drawn
        as the export renders it.
        """
        with self.lock:
            self.example_index(frame)
            key = (frame, self._stylize_key(), scale)
            if ("preview", key) in self.cache:  # the full preview (a quick one is not kept: the full one replaces it)
                return self.cache.get("preview", key)
        png = encode_png(self._draw(self.preview_vertices(frame, quick), "toon", scale, False, quick_lines=quick))
        if quick:
            return png
        with self.lock:
            return self.cache.keep("preview", key, png)
