"""The drawings of the examples: uploads (and pen strokes) checked and kept until Save, and where each is read from.

A drawing the user made in the editor, or loaded, is kept in the session's temporary folder
(:class:`~drawover.editor.uploads.PendingFolder`) as a part of the state (:attr:`History.files
<drawover.editor.document.History>`) until Save writes it beside the shot. The pen sends every stroke as the
whole drawing under the example's own name, so an example has one drawing file (``drawings/f0038.png``), written
atomically on Save: the file on disk stays whole until the new one is. Uploads are checked before anything changes:
PNG or JPEG, the camera's size (read from the header first), a plain name inside the shot folder.

:class:`Drawings` is a part of :class:`~drawover.editor.session.Session` (a mixin): it uses the session's lock,
state and edits.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

from PIL import Image, UnidentifiedImageError

from drawover.shot.model import MAX_IMAGE_SIDE

from . import edits
from .errors import EditorError
from .snap import InkMap, load_ink
from .values import brief

__all__ = ["MAX_NAME_BYTES", "MAX_UPLOAD_BYTES", "Drawings"]

MAX_UPLOAD_BYTES = 50 * 1024 * 1024
"""Largest drawing upload accepted (50 MB)."""

MAX_NAME_BYTES = 200
"""Longest drawing name of an upload (UTF-8 bytes; the file system's limit is 255, and a ``-N`` may be added)."""


class Drawings:
    """The session's drawings (see the module notes)."""

    @property
    def pending(self) -> dict[str, Path]:
        """The current state's drawings not beside the shot yet: relative path -> the file holding it (read only)."""
        return self.history.files

    def _pending_file(self, data: bytes, suffix: str) -> Path:
        """A new file of ``data`` in the folder of drawings waiting to be saved (507 when it cannot be written)."""
        return self._pending_dir.write(data, suffix)

    def _in_folder(self, rel: str, refusal: str) -> Path:
        """``rel`` resolved; :class:`EditorError` 400 ``refusal`` when it is outside the shot folder, symbolic links
        followed (a linked ``drawings/`` must not let an upload land elsewhere)."""
        target = self._resolve(rel)
        real, folder = os.path.realpath(target), os.path.realpath(self.folder)
        if os.path.commonpath([real, folder]) != folder:
            raise EditorError(400, refusal)
        return target

    def _resolve(self, rel: str) -> Path:
        return Path(os.path.abspath(self.folder / rel))

    def _own_file(self, rel: str, frame: int) -> Path:
        """The drawing ``rel`` of the example at ``frame`` on disk; :class:`EditorError` 403 when it resolves
        (symbolic links followed) outside the shot folder: the editor serves and reads only the shot's own files."""
        p = self._resolve(rel)
        real, folder = os.path.realpath(p), os.path.realpath(self.folder)
        if os.path.commonpath([real, folder]) != folder:
            raise EditorError(403, f"the drawing of frame {frame}, {brief(rel)}, is outside the shot folder {folder}; "
                                   "the editor reads only the shot's own files: copy the drawing into the folder "
                                   "and name it from there")  # fmt: skip
        return p

    def set_drawing(self, frame: int, data: bytes, name: str | None = None) -> str:
        """Attach an uploaded drawing to the example at ``frame``; it is written beside the shot on save.

        Parameters
        ----------
        frame : int
        data : bytes
            A PNG or JPEG file of exactly the camera's image size.
        name : str, optional
            File name to use under ``drawings/`` (default ``fNNNN.png`` / ``.jpg``); must stay inside the
            shot folder. When it is the example's own drawing (the pen sends every stroke under the same name)
            the drawing is replaced under its name: one file per example, rewritten atomically on Save (the
            state before keeps its content for Undo, see :class:`~drawover.editor.document.History`).

        Returns
        -------
        str
            The drawing's path relative to the shot file.
        """
        self.example_index(frame)  # 404 when there is none
        if len(data) > MAX_UPLOAD_BYTES:
            raise EditorError(413, f"the drawing is {len(data) / 2**20:.0f} MB; drawings up to 50 MB are accepted")
        ext = ".png" if self._check_image(data) == "PNG" else ".jpg"
        with self.lock:  # the name and the waiting file are chosen under the lock: two uploads never share one
            rel = self._drawing_name(frame, name, ext)
            tmp = self._pending_file(data, ext)
            try:
                self.edit(lambda doc: edits.set_example(doc, self.example_index(frame, doc), drawing=rel),
                          anchors_of=None, files={**self.pending, rel: tmp})  # fmt: skip
            except BaseException:  # refused: nothing of the upload stays
                tmp.unlink(missing_ok=True)
                raise
        return rel

    def _check_image(self, data: bytes) -> str:
        """Refuse ``data`` unless it is a PNG or JPEG of the camera's size that decodes; the size is read from
        its header and checked before the pixels are decoded (a small file can declare 13000x13000).

        Returns ``"PNG"`` or ``"JPEG"``."""
        bad = EditorError(415, "that file is not a PNG or JPEG image; save the drawing as PNG and try again")
        w, h = self.camera.width, self.camera.height
        try:
            with Image.open(io.BytesIO(data)) as im:  # reads the header only
                fmt, size = im.format, im.size
                if fmt not in ("PNG", "JPEG"):
                    raise EditorError(415, f"the drawing is a {fmt} image; save it as PNG (or JPEG) and try again")
                if size != (w, h) or max(size) > MAX_IMAGE_SIDE:
                    raise EditorError(422, f"the drawing is {size[0]}x{size[1]} pixels but the frames are {w}x{h}; "
                                           "draw over the downloaded frame and keep its canvas size")  # fmt: skip
                im.load()
                return fmt
        except Image.DecompressionBombError:
            raise EditorError(422, f"the drawing declares far more pixels than the {w}x{h} frames; draw over the "
                                   "downloaded frame and keep its canvas size") from None  # fmt: skip
        except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
            raise bad from None  # SyntaxError: PIL's word for some broken PNG chunks

    def _drawing_name(self, frame: int, name: str | None, ext: str) -> str:
        if name is not None:
            size = len(name.encode("utf-8", "replace"))
            odd = any(ord(c) < 32 or ord(c) == 127 or 0xD800 <= ord(c) <= 0xDFFF for c in name)
            if size > MAX_NAME_BYTES or odd:
                why = "has control characters" if odd else f"is too long ({size} bytes)"
                raise EditorError(400, f"drawing name {brief(name)} {why}; give a plain file name of at most "
                                       f"{MAX_NAME_BYTES} bytes")  # fmt: skip
        if name:
            if "/" in name or "\\" in name or name in (".", "..") or name.startswith(".") or ":" in name:
                raise EditorError(
                    400, f"drawing name {name!r} leaves the shot folder's drawings/; give a plain file name"
                )
            stem, sfx = os.path.splitext(name)
            if sfx.lower() not in (".png", ".jpg", ".jpeg"):
                raise EditorError(400, f"drawing name {name!r} must end in .png or .jpg")
            rel = f"drawings/{stem}{ext}"
        else:
            rel = f"drawings/f{frame:04d}{ext}"
        self._in_folder(rel, f"drawing name {name!r} leaves the shot folder; give a plain file name")
        doc = self.doc
        own = [e["drawing"] for e in doc["examples"] if e["frame"] == frame]
        others = {e["drawing"] for e in doc["examples"] if e["frame"] != frame}
        if rel in own and rel not in others:
            return rel  # the example's own drawing, drawn again (the pen): replaced under its name
        # never take a file another example, an upload waiting for Save or another program's file has: number one
        stem = rel[: -len(ext)]
        n = 1
        while rel in others or rel in self.pending or self._resolve(rel).exists():
            n += 1
            rel = f"{stem}-{n}{ext}"
        return rel

    def drawing_rev(self, rel: str) -> str:
        """Which content of drawing ``rel`` the current state shows (the client reloads its pen layer when it
        changes; the name alone stays the same as the pen rewrites it): its waiting file, or the file on disk's
        stamp ("" when there is none)."""
        p = self.pending.get(rel)
        if p is not None:
            return p.name
        try:
            st = self._resolve(rel).stat()
        except OSError:
            return ""
        return f"disk-{st.st_mtime_ns}-{st.st_size}"

    def drawing_file(self, frame: int) -> Path:
        """The drawing of the example at ``frame`` (uploaded or on disk); 404 when there is none yet."""
        with self.lock:
            k = self.example_index(frame)
            rel = self.doc["examples"][k]["drawing"]
            p = self.pending.get(rel) or self._own_file(rel, frame)
            if not p.is_file():
                raise EditorError(404, f"frame {frame} has no drawing yet; upload one (Load drawing)")
            return p

    def drawing_file_exists(self, frame: int) -> bool:
        """True when the example at ``frame`` has a drawing (uploaded or on disk)."""
        try:
            self.drawing_file(frame)
        except EditorError:
            return False
        return True

    def _ink(self, frame: int) -> InkMap:
        return self._drawing(frame)[0]

    def _drawing(self, frame: int) -> tuple[InkMap, Any]:
        p = self.drawing_file(frame)
        st = p.stat()
        size = (self.camera.width, self.camera.height)
        return self.cache.get("ink", (str(p), st.st_mtime_ns, st.st_size), lambda: load_ink(p, size))

    def disk_drawings(self) -> list[Path]:
        """The drawing files on disk that the current state uses (uploads waiting for Save left out)."""
        with self.lock:
            return [self._resolve(e["drawing"]) for e in self.doc["examples"] if e["drawing"] not in self.pending]
