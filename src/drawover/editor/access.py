"""Who may talk to the editor: only this computer's browser, at the address the editor printed, with its token.

The editor listens on 127.0.0.1, but a page open in the same browser can still reach it:

- through *DNS rebinding* (``evil.example`` made to resolve to 127.0.0.1): the browser then sends
  ``Host: evil.example:PORT``. Every request must name the host and port the editor serves on (``127.0.0.1``,
  ``localhost`` or ``[::1]``, or the host given to ``--host``);
- through *cross-site requests* (a form or a ``fetch`` from another page posting to 127.0.0.1): the browser
  sends that page's ``Origin``. A request that has one must come from the editor's own page;
- a cross-site form can only send ``text/plain``, ``application/x-www-form-urlencoded`` or
  ``multipart/form-data`` without a preflight: a request that changes the shot must carry a JSON body, a
  multipart upload (the drawing), or no body at all;
- and, as Jupyter does, every ``/api/`` request must carry the *session token*, a random string made when the
  editor starts and printed in the address it opens (``http://127.0.0.1:PORT/?token=...``): no other page, and
  no other program of another user of this computer, can know it. The page loaded with the right ``?token=``
  gets it as a cookie (``HttpOnly``, ``SameSite=Strict``, named after the port so two editors do not mix them
  up), which the browser sends with every request of the page, the ``<img>`` frames included; other clients
  send it in the ``X-Drawover-Token`` header or the ``token`` query parameter. The page itself (``/``) and its
  scripts load without it, and then say which address to open.

Refused requests answer 403 (415 for another body) with ``{"error": ...}`` and change nothing.
"""

from __future__ import annotations

import secrets

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

__all__ = ["TOKEN_HEADER", "TOKEN_QUERY", "add_access_checks", "allowed_hosts", "new_token", "token_cookie"]

_WRITES = ("POST", "PUT", "PATCH", "DELETE")
_BODIES = ("application/json", "multipart/form-data")

TOKEN_HEADER = "X-Drawover-Token"
"""The request header a client other than the page sends the session token in."""

TOKEN_QUERY = "token"
"""The query parameter of the printed address (and of any request) that carries the session token."""


def new_token() -> str:
    """A fresh session token (256 random bits, URL-safe)."""
    return secrets.token_urlsafe(32)


def token_cookie(port: int | None) -> str:
    """The cookie name of the token of the editor on ``port`` (cookies are per host, not per port)."""
    return f"drawover-token-{port}" if port else "drawover-token"


def allowed_hosts(host: str, port: int) -> frozenset[str]:
    """The ``Host`` header values the editor answers when serving on ``host:port``."""
    names = {"127.0.0.1", "localhost", "[::1]"} if host in ("127.0.0.1", "localhost", "::1") else {host}
    return frozenset(f"{name}:{port}" for name in names)


def _same(given: str | None, token: str) -> bool:
    return given is not None and secrets.compare_digest(given.encode("utf-8", "replace"), token.encode())


def add_access_checks(app: FastAPI, hosts: frozenset[str] | None, token: str | None = None) -> None:
    """Refuse every request to ``app`` that does not come from the editor's own page.

    Parameters
    ----------
    app : fastapi.FastAPI
    hosts : frozenset of str or None
        The ``host:port`` values of :func:`allowed_hosts` (None: any host and origin, for in-process tests).
    token : str, optional
        The session token every ``/api/`` request must carry (None: none is asked for).
    """
    origins = frozenset(f"http://{h}" for h in hosts) if hosts else frozenset()
    shown = f"http://{min(hosts)}/" if hosts else "/"

    @app.middleware("http")
    async def _access(request: Request, call_next):
        host = request.headers.get("host", "")
        if hosts is not None and host not in hosts:
            return JSONResponse({"error": f"this editor answers only at {shown} (the request named {host!r}); "
                                          "open that address"}, status_code=403)  # fmt: skip
        origin = request.headers.get("origin")
        if hosts is not None and origin is not None and origin not in origins:
            return JSONResponse({"error": f"a request from another page ({origin}) is refused; use the editor's "
                                          f"own page at {shown}"}, status_code=403)  # fmt: skip
        if request.method in _WRITES:
            kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
            length = request.headers.get("content-length")
            has_body = kind != "" or (length not in (None, "0")) or "transfer-encoding" in request.headers
            if has_body and kind not in _BODIES:
                return JSONResponse({"error": f"a {kind or 'body'} request body is refused; send JSON (or the "
                                              "drawing as a multipart upload)"}, status_code=415)  # fmt: skip
        if token is None:
            return await call_next(request)
        cookie = token_cookie(request.url.port)
        path = request.url.path
        if path.startswith("/api/") or path == "/api":
            given = (request.headers.get(TOKEN_HEADER) or request.query_params.get(TOKEN_QUERY)
                     or request.cookies.get(cookie))  # fmt: skip
            if not _same(given, token):
                why = "a wrong token" if given else "no token"
                return JSONResponse({"error": f"this request has {why}: open the address the editor printed in the "
                                              f"terminal ({shown}?token=...), which lets this page in",
                                     "token": True}, status_code=403)  # fmt: skip
            return await call_next(request)
        response = await call_next(request)
        if path == "/" and _same(request.query_params.get(TOKEN_QUERY), token):
            # the page opened at the printed address: its requests (fetch, <img>) carry the token from now on
            response.set_cookie(cookie, token, httponly=True, samesite="strict", path="/")
        return response
