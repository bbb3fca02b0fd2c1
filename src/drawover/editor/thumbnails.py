"""Thumbnails of a pose fit's depth alternatives: the character in each pose, rendered without applying it.

The editor shows them beside the fit so the animator can pick a pose by its look. Every thumbnail of one fit
is cropped to the same box (the character in the current pose and in every alternative), so they can be
compared side by side; each is what the frame would show with that alternative applied, through the session's
own render path.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from drawover.rig.skinning import pose_clip

from .errors import EditorError
from .preview import check_scale, encode_png

if TYPE_CHECKING:
    from drawover.view.camera import Camera

    from .session import Session

__all__ = ["alternative_png", "crop_box"]

_PAD = 0.08  # margin around the character, as a fraction of its box's larger side


def crop_box(camera: Camera, vertices: list[np.ndarray], pad: float = _PAD) -> tuple[int, int, int, int]:
    """The pixel box ``(x0, y0, x1, y1)`` around every vertex set, padded, inside the image.

    Parameters
    ----------
    camera : Camera
    vertices : list of (V, 3) float
        Posed vertices (world space), one array per pose.
    pad : float
        Margin as a fraction of the box's larger side.

    Returns
    -------
    tuple of int
        The whole image when no vertex is in front of the camera.
    """
    W, H = camera.width, camera.height
    pts = []
    for V in vertices:
        xy, depth = camera.project(np.asarray(V, dtype=np.float64))
        pts.append(xy[depth > 0])
    xy = np.concatenate(pts) if pts else np.zeros((0, 2))
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    if not len(xy):
        return 0, 0, W, H
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    m = pad * float(np.max(hi - lo)) + 2.0
    x0, y0 = np.floor(np.maximum(lo - m, 0.0)).astype(int)
    x1, y1 = np.ceil(np.minimum(hi + m, [W, H])).astype(int)
    if x1 <= x0 or y1 <= y0:
        return 0, 0, W, H
    return int(x0), int(y0), int(x1), int(y1)


def alternative_png(session: Session, frame: int, index: int, scale: float = 0.3) -> bytes:
    """Depth alternative ``index`` of the last pose fit at ``frame``, rendered as a thumbnail (PNG bytes).

    Parameters
    ----------
    session : Session
    frame : int
        The example's frame.
    index : int
        The alternative, as the fit listed them.
    scale : float
        Render size relative to the camera image (0.2..1), before the crop.

    Returns
    -------
    bytes
        An RGBA PNG on white: the frame as it would look with the alternative applied, cropped to the box of
        :func:`crop_box` over the current pose and all alternatives.

    Raises
    ------
    EditorError
        400 a bad ``scale``, 404 no example, 409 no current fit (see
        :meth:`~drawover.editor.session.Session.alternative_docs`), 422 a bad ``index``.
    """
    check_scale(scale)
    with session.lock:
        docs = session.alternative_docs(frame)
        n = len(docs)
        if not 0 <= index < n:
            which = f"give 0 to {n - 1}" if n else "it found none"
            raise EditorError(422, f"alternative {index}: the last fit at frame {frame} found {n} depth "
                                   f"alternative(s); {which}")  # fmt: skip
        clips = [session.edited(d) for d in docs] + [session.edited()]
    poses = [pose_clip(session.character, c, [frame])[0] for c in clips]
    x0, y0, x1, y1 = crop_box(session.camera, poses)
    image = session._draw(poses[index], "toon", scale, opaque=True)
    h, w = image.shape[:2]
    sx, sy = w / session.camera.width, h / session.camera.height
    r0, c0 = int(y0 * sy), int(x0 * sx)
    crop = image[r0 : max(r0 + 1, round(y1 * sy)), c0 : max(c0 + 1, round(x1 * sx))]
    return encode_png(crop)
