"""How much a request may send: bodies are limited while they arrive, before anything is kept of them.

A drawing upload (``POST .../drawing``) may be :data:`~drawover.editor.session.MAX_UPLOAD_BYTES` (and the
multipart wrapping); every other request is a small JSON object, at most :data:`MAX_JSON_BYTES`. A declared
``Content-Length`` over the limit is answered 413 before a byte is read; a body sent without one (chunked) is
counted as it streams and the request is answered 413 as soon as it passes the limit, so a 2 GB upload is
never spooled to the temporary folder.
"""

from __future__ import annotations

import re

from starlette.datastructures import Headers
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .drawings import MAX_UPLOAD_BYTES
from .errors import EditorError

__all__ = ["MAX_JSON_BYTES", "BodyLimit", "body_limit"]

MAX_JSON_BYTES = 1024 * 1024
"""Largest JSON request body (1 MB; the editor's requests are a few hundred bytes)."""

MULTIPART_SLACK = 64 * 1024
"""What the multipart wrapping of an upload (boundaries, headers, the name field) may add to the file."""

_UPLOAD = re.compile(r"^/api/(examples|frames)/[^/]+/drawing$")


def body_limit(method: str, path: str) -> int:
    """The most bytes a ``method`` request to ``path`` may send."""
    if method == "POST" and _UPLOAD.match(path):
        return MAX_UPLOAD_BYTES + MULTIPART_SLACK
    return MAX_JSON_BYTES


def _too_large(size: str, limit: int) -> EditorError:
    what = "drawings up to 50 MB are accepted" if limit > MAX_JSON_BYTES else "requests are JSON of at most 1 MB"
    return EditorError(413, f"the request body is {size}; {what}")


class BodyLimit:
    """ASGI middleware: refuse (413) a request body over :func:`body_limit`, declared or streamed.

    Parameters
    ----------
    app : ASGI app
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = body_limit(scope["method"], scope["path"])
        length = Headers(scope=scope).get("content-length")
        if length is not None:
            refusal = None
            if not length.isdigit() or len(length) > 18:
                refusal = EditorError(400, f"Content-Length {length[:40]!r} is not a number of bytes")
            elif int(length) > limit:
                refusal = _too_large(f"{int(length) / 2**20:.1f} MB", limit)
            if refusal is not None:
                await JSONResponse({"error": str(refusal)}, status_code=refusal.status)(scope, receive, send)
                return
        received = 0

        async def limited() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:  # the route's reading stops here; the error handler answers 413
                    raise _too_large(f"over {limit / 2**20:.1f} MB", limit)
            return message

        started = False

        async def sending(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, limited, sending)
        except EditorError as e:  # raised by ``limited`` where no route's error handler answered it
            if started or e.status != 413:
                raise
            await JSONResponse({"error": str(e)}, status_code=413)(scope, receive, send)
