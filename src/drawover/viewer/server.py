"""The viewer's HTTP server: the page, the file and what was found beside it, on this computer only.

=======  ============================  ==============================================================
GET      ``/``                         the page (``static/index.html``)
GET      ``/static/...``               its scripts and three.js (vendored)
GET      ``/api/scene``                :meth:`~drawover.viewer.scene.Result.as_json`
GET      ``/api/model.glb``            the file, read afresh each time (a re-stylized file shows on reload)
GET      ``/api/drawings/{i}``         drawing ``i``'s image, shown in the drawing camera's frustum
=======  ============================  ==============================================================

Who may ask is the editor's rule, reused (:mod:`drawover.editor.access`): it listens on 127.0.0.1, answers only
at the printed host and port, refuses other pages' requests, and every ``/api/`` request carries the session
token printed in the address (the page opened there gets it as a cookie). The page's own files load without it.
"""

from __future__ import annotations

import socket
import threading
import webbrowser
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from drawover.editor.access import TOKEN_QUERY, add_access_checks, allowed_hosts, new_token
from drawover.errors import DrawoverError
from drawover.viewer.scene import Result

__all__ = ["STATIC", "create_app", "listen", "serve"]

STATIC = Path(__file__).resolve().parent / "static"
"""The page: HTML, CSS, ES modules and three.js."""

_IMAGE_ONLY = "default-src 'none'; style-src 'unsafe-inline'"
_MEDIA = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml"}


def create_app(result: Result, token: str | None = None, hosts: frozenset[str] | None = None) -> FastAPI:
    """The viewer app showing ``result``.

    Parameters
    ----------
    result : Result
        From :func:`~drawover.viewer.scene.open_result`.
    token : str, optional
        The session token every ``/api/`` request must carry; None (in-process tests): none is asked for.
    hosts : frozenset of str, optional
        The ``Host`` values answered (:func:`~drawover.editor.access.allowed_hosts`); None: any.
    """
    app = FastAPI(title="drawover viewer", docs_url=None, redoc_url=None, openapi_url=None)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        what = "no such page or file" if exc.status_code == 404 else str(exc.detail)
        return JSONResponse({"error": f"{request.url.path}: {what}"}, status_code=exc.status_code)

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> Response:
        return Response(status_code=204)  # none: no 404 in the browser's console

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/api/scene")
    def scene() -> dict[str, Any]:
        return result.as_json()

    @app.get("/api/model.glb")
    def model() -> Any:
        if not result.glb.is_file():
            return JSONResponse({"error": f"{result.glb} is gone; stylize again, then reload"}, status_code=404)
        return FileResponse(result.glb, media_type="model/gltf-binary", headers={"Cache-Control": "no-store"})

    @app.get("/api/drawings/{index}")
    def drawing(index: int) -> Any:
        path = result.drawings[index].path if 0 <= index < len(result.drawings) else None
        if path is None or not path.is_file():
            return JSONResponse({"error": f"drawing {index}: no image for it"}, status_code=404)
        # an SVG is shown as an image, never run as a page of this origin
        headers = {"Cache-Control": "no-store", "Content-Security-Policy": _IMAGE_ONLY}
        return FileResponse(path, media_type=_MEDIA.get(path.suffix.lower(), "application/octet-stream"),
                            headers=headers)  # fmt: skip

    if token is not None or hosts is not None:
        add_access_checks(app, hosts, token)  # outermost: refused requests reach nothing else
    return app


def listen(host: str, port: int) -> socket.socket:
    """A listening socket on ``host:port`` (``0``: a free port), bound before the address is printed.

    Raises
    ------
    DrawoverError
        When the port cannot be listened on.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(64)
    except OSError as e:
        sock.close()
        raise DrawoverError(f"cannot listen on {host}:{port} ({e.strerror}); pick another port with --port, or "
                            "--port 0") from None  # fmt: skip
    return sock


def serve(result: Result, port: int = 0, open_browser: bool = True, announce: Callable[[str], Any] = print) -> None:
    """Serve the viewer on 127.0.0.1 until Ctrl+C (or SIGTERM).

    Parameters
    ----------
    result : Result
    port : int
        ``0`` (the default) picks a free port.
    open_browser : bool
        Open the printed address in the default browser.
    announce : callable
        Called with each line for the terminal: the notes about the camera, then the address with its token.
    """
    import uvicorn

    host = "127.0.0.1"
    sock = listen(host, port)
    port = int(sock.getsockname()[1])
    token = new_token()
    app = create_app(result, token, allowed_hosts(host, port))
    url = f"http://{host}:{port}/?{TOKEN_QUERY}={token}"
    for line in result.notes:
        announce(line)
    announce(f"drawover view: {url}  ({result.glb.name}; press Ctrl+C to stop)")
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
    if open_browser:
        threading.Timer(0.3, webbrowser.open, args=(url,)).start()
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()

