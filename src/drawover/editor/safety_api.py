"""The editor's routes for :mod:`~drawover.editor.safety`, and a drop of a drawing at the playhead.

=======  ===========================================  =================================================
POST     ``/api/opened``                              the page was (re)loaded: re-read the shot file if it
                                                      changed on disk and nothing is unsaved; answers the
                                                      state and :meth:`~.safety.Safety.poll`'s ``disk``
GET      ``/api/disk``                                what changed on disk (polled): ``read_only``,
                                                      ``shot_changed``, ``drawings`` saved again,
                                                      ``recovery`` (the offer), ``took_over``
POST     ``/api/reload``                              ``{discard}`` re-read the shot file (one undo step)
POST     ``/api/recovery``                            ``{action: recover|discard}`` the offered changes
POST     ``/api/frames/{frame}/drawing``              multipart ``file``, ``name?``; query
                                                      ``anchors=keep|clear``: the drawing of clip frame
                                                      ``frame``, making a drawing frame there if there is
                                                      none (one undo step)
=======  ===========================================  =================================================

While the editor is read-only every other request that would change the shot answers 423 with the reason;
while a recovery waits to be decided, 409.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from .safety import Safety
from .session import EditorError, Session

__all__ = ["add_safety_routes", "drop_drawing"]


def drop_drawing(session: Session, frame: int, data: bytes, name: str | None = None,
                 anchors: str = "keep") -> dict[str, Any]:  # fmt: skip
    """Make ``data`` the drawing of clip frame ``frame``, adding a drawing frame there if there is none.

    One undo step, whatever it takes (adding the drawing frame, the drawing, removing its anchors).

    Parameters
    ----------
    session : Session
    frame : int
        The frame under the playhead.
    data : bytes
        The PNG or JPEG file (see :meth:`Session.set_drawing`).
    name : str, optional
        File name under ``drawings/``.
    anchors : {"keep", "clear"}
        What happens to the anchors of a drawing it replaces: kept (a corrected drawing of the same pose)
        or removed (a new pose).

    Returns
    -------
    dict
        ``drawing`` (its path), ``created`` (a drawing frame was added), ``anchors_removed`` (how many).
    """
    if anchors not in ("keep", "clear"):
        raise EditorError(422, f"anchors={anchors!r}: use keep (the new drawing is the same pose) or clear")
    with session.lock:
        before = session.doc
        created = not any(e["frame"] == frame for e in session.doc["examples"])
        if created:
            session.add_example(frame)
        try:
            rel = session.set_drawing(frame, data, name)
        except Exception:
            if created:  # a refused drawing leaves no empty drawing frame behind
                session.undo()
                session.redo_stack.pop()
            raise
        k = session.example_index(frame)
        placed = session.doc["examples"][k].get("anchors")
        removed = len(placed) if anchors == "clear" and isinstance(placed, list) else 0
        if removed:
            session.edit(lambda doc: doc["examples"][k].__setitem__("anchors", []), anchors_of=None)
        # the steps above are one for Undo: drop the undo entries they pushed after the first
        stack = session.undo_stack
        for i in range(len(stack) - 1, -1, -1):
            if stack[i] is before:
                del stack[i + 1:]
                break
    return {"drawing": rel, "created": created, "anchors_removed": removed}


def add_safety_routes(app: FastAPI, safety: Safety, read_json, read_upload) -> None:
    """Add the routes above, and the refusal of edits while read-only, to ``app``.

    Parameters
    ----------
    app : fastapi.FastAPI
    safety : Safety
    read_json, read_upload : callable
        ``await read_json(request) -> dict`` and ``await read_upload(request) -> (data, name)``: the server's
        reading of a JSON body and of a drawing upload (with its size limits).
    """
    session = safety.session

    @app.middleware("http")
    async def _refuse_edits(request: Request, call_next):
        refusal = safety.refusal(request.method, request.url.path)
        if refusal is not None:
            return JSONResponse({"error": str(refusal)}, status_code=refusal.status)
        return await call_next(request)

    @app.post("/api/opened")
    async def opened() -> dict[str, Any]:
        disk = await run_in_threadpool(safety.opened)
        return {**session.state(), "disk": disk}

    @app.get("/api/disk")
    async def disk() -> dict[str, Any]:
        return await run_in_threadpool(safety.poll)

    @app.post("/api/reload")
    async def reload(request: Request) -> dict[str, Any]:
        body = await read_json(request)
        await run_in_threadpool(safety.reload, body.get("discard", False))
        return {**session.state(), "disk": safety.poll()}

    @app.post("/api/recovery")
    async def recovery(request: Request) -> dict[str, Any]:
        action = (await read_json(request)).get("action")
        if action == "recover":
            await run_in_threadpool(safety.restore)
        elif action == "discard":
            safety.discard()
        else:
            raise EditorError(422, f"action {action!r}: use recover or discard")
        return {**session.state(), "disk": safety.poll()}

    @app.post("/api/frames/{frame}/drawing")
    async def drop(frame: int, request: Request, anchors: str = "keep") -> dict[str, Any]:
        data, name = await read_upload(request)
        out = await run_in_threadpool(drop_drawing, session, frame, data, name, anchors)
        return {**session.state(), **out}

