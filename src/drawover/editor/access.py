"""Who may talk to the editor: only this computer's browser, at the address the editor printed.

The editor listens on 127.0.0.1, but a page open in the same browser can still reach it:

- through *DNS rebinding* (``evil.example`` made to resolve to 127.0.0.1): the browser then sends
  ``Host: evil.example:PORT``. Every request must name the host and port the editor serves on (``127.0.0.1``,
  ``localhost`` or ``[::1]``, or the host given to ``--host``);
- through *cross-site requests* (a form or a ``fetch`` from another page posting to 127.0.0.1): the browser
  sends that page's ``Origin``. A request that has one must come from the editor's own page;
- a cross-site form can only send ``text/plain``, ``application/x-www-form-urlencoded`` or
  ``multipart/form-data`` without a preflight: a request that changes the shot must carry a JSON body, a
  multipart upload (the drawing), or no body at all.

Refused requests answer 403 (415 for another body) with ``{"error": ...}`` and change nothing.
"""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

__all__ = ["add_access_checks", "allowed_hosts"]

_WRITES = ("POST", "PUT", "PATCH", "DELETE")
_BODIES = ("application/json", "multipart/form-data")


def allowed_hosts(host: str, port: int) -> frozenset[str]:
    """The ``Host`` header values the editor answers when serving on ``host:port``."""
    names = {"127.0.0.1", "localhost", "[::1]"} if host in ("127.0.0.1", "localhost", "::1") else {host}
    return frozenset(f"{name}:{port}" for name in names)


def add_access_checks(app: FastAPI, hosts: frozenset[str]) -> None:
    """Refuse every request to ``app`` that does not come from the editor's own page at one of ``hosts``."""
    origins = frozenset(f"http://{h}" for h in hosts)
    shown = f"http://{min(hosts)}/"

    @app.middleware("http")
    async def _access(request: Request, call_next):
        host = request.headers.get("host", "")
        if host not in hosts:
            return JSONResponse({"error": f"this editor answers only at {shown} (the request named {host!r}); "
                                          "open that address"}, status_code=403)  # fmt: skip
        origin = request.headers.get("origin")
        if origin is not None and origin not in origins:
            return JSONResponse({"error": f"a request from another page ({origin}) is refused; use the editor's "
                                          f"own page at {shown}"}, status_code=403)  # fmt: skip
        if request.method in _WRITES:
            kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
            length = request.headers.get("content-length")
            has_body = kind != "" or (length not in (None, "0")) or "transfer-encoding" in request.headers
            if has_body and kind not in _BODIES:
                return JSONResponse({"error": f"a {kind or 'body'} request body is refused; send JSON (or the "
                                              "drawing as a multipart upload)"}, status_code=415)  # fmt: skip
        return await call_next(request)
