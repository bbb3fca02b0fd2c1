"""The editor's HTTP server: a FastAPI app over one :class:`~drawover.editor.session.Session`.

Every endpoint is thin: it parses the request, calls the session (which calls the library) and answers
JSON or PNG. Refused requests answer ``{"error": message}`` with a 4xx status and change nothing.

The slow requests — the traced curves, the preview, a pose fit, the first stylized frame (the whole-shot
solve) — run as background jobs (:mod:`drawover.editor.jobs`): the request waits for its job without
holding up the others, and a newer request of the same kind for the same example supersedes it (the older
one is answered ``409 {"error", "superseded": true, "cancelled": true}`` at once; the client drops such
answers). A job cancelled by ``DELETE /api/jobs/{id}`` answers the same with ``superseded`` false.

Endpoints (``{frame}`` is an example's frame):

=======  ===========================================  =================================================
GET      ``/``                                        the app (``static/index.html``)
GET      ``/api/state``                               shot, clip, image size, joints, flags
GET      ``/api/frame.png``                           ``frame, mode=original|edited|stylized,
                                                      style=toon|lines, scale, download``
GET      ``/api/skeleton``                            joint positions in the image at ``frame``
POST     ``/api/examples``                            ``{frame, before?, after?}`` add an example
PATCH    ``/api/examples/{frame}``                    ``{before?, after?, gesture?}`` its range
DELETE   ``/api/examples/{frame}``                    remove it
GET      ``/api/examples/{frame}/drawing``            the drawing
POST     ``/api/examples/{frame}/drawing``            multipart ``file`` (PNG/JPEG, <= 50 MB), ``name?``
POST     ``/api/examples/{frame}/pose``               ``{op, ...}`` rotate / ik / root / length / scale / reset
                                                      / fit (to the drawing; answers ``fit``: what it reached,
                                                      ``partial``, ``flags``, ``alternatives``; a fit that does
                                                      not converge is 422 and changes nothing) / alternative
                                                      (``index``: apply that depth alternative of the last
                                                      fit; 409 when stale, 422 a bad index)
POST     ``/api/examples/{frame}/snap``               ``{xy, side=mesh|ink}`` where a click would snap
GET      ``/api/examples/{frame}/anchors``            anchors with both ends in the image, and the matched
                                                      curves between them (``curves=0``: without)
POST     ``/api/examples/{frame}/anchors``            ``{mesh_xy, xy}`` add (both ends snap); the answers
                                                      of this and the next two leave the curves out
PATCH    ``/api/examples/{frame}/anchors/{i}``        ``{mesh_xy?, xy?, gesture?}`` drag an end (``changed``:
                                                      false when it snapped back to where it was)
DELETE   ``/api/examples/{frame}/anchors/{i}``        remove
GET      ``/api/examples/{frame}/preview.png``        the stylized frame at ``frame`` (``quick=1``: at once,
                                                      with the curves next to a changed anchor left out)
GET      ``/api/examples/{frame}/alternatives/{i}``   ``.png?scale``: depth alternative ``i`` of the last fit
                                                      as a thumbnail, not applied (409 when stale)
POST     ``/api/undo``, ``/api/redo``                 one step
POST     ``/api/save``                                write drawings and the shot file (atomically); 409 when
                                                      the file changed on disk since (``force=1``: write)
POST     ``/api/export``                              save, then stylize + render in the background
GET      ``/api/export``                              export progress
GET      ``/api/export/files/{name}``                 ``stylized.glb``, ``preview.mp4``, ``report.json``
GET      ``/api/jobs``                                the background jobs running: ``{"jobs": [{id, kind, key,
                                                      label, step, state, elapsed_s}]}``
DELETE   ``/api/jobs/{id}``                           cancel one (a cancelled fit changes nothing)
GET      ``/api/camera3d``                            the shot's camera for the 3D pane (``/viewer/``: the files
                                                      of ``drawover view``, three.js included)
GET      ``/api/warmup``                              the first-launch warm-up: ``{state, step, steps, label,
                                                      elapsed_s}`` (see :mod:`drawover.editor.warmup`)
=======  ===========================================  =================================================

Who may call them is :mod:`~drawover.editor.access`'s (the host and origin, the session token :func:`serve`
prints in the address, every ``/api/`` route but none of the page's files); how much a request may send is
:mod:`~drawover.editor.limits`'s.

The routes of :mod:`~drawover.editor.safety_api` (the page opened, changes on disk, reload, recovery, a drop
at the playhead) are added too; while the editor is read-only every request that would change the shot is
refused there with 423.
"""

from __future__ import annotations

import signal
import socket
import threading
from dataclasses import fields
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from drawover.errors import DrawoverError

from .access import TOKEN_QUERY, add_access_checks, allowed_hosts, new_token
from .export import ExportJob
from .jobs import JobCancelled, JobRunner, one_blas_thread
from .limits import BodyLimit
from .routes import add_anchor_routes, add_example_routes, add_history_routes, read_json, read_upload
from .safety import Safety
from .safety_api import add_safety_routes
from .session import EditorError, Session
from .warmup import Warmup, terminal_reporter

__all__ = ["STATIC", "create_app", "free_port", "probe_port", "serve"]

STATIC = Path(__file__).resolve().parent / "static"
"""The client: plain HTML, CSS and ES modules."""
VIEWER_STATIC = STATIC.parent.parent / "viewer" / "static"
"""``drawover view``'s page files (three.js and the viewer), for the 3D pane: files, not an import of the viewer."""


def create_app(session: Session, token: str | None = None, hosts: frozenset[str] | None = None) -> FastAPI:
    """The editor app for ``session``.

    Parameters
    ----------
    session : Session
    token : str, optional
        The session token every ``/api/`` request must carry (:mod:`~drawover.editor.access`); :func:`serve`
        always makes one. None (in-process tests, benchmarks): none is asked for.
    hosts : frozenset of str, optional
        The ``Host`` values answered (:func:`~drawover.editor.access.allowed_hosts`); None: any.

    Returns
    -------
    fastapi.FastAPI
    """
    app = FastAPI(title="drawover editor", docs_url=None, redoc_url=None, openapi_url="/api/openapi.json")
    app.state.session = session
    app.add_middleware(BodyLimit)  # every body limited as it arrives, before a route reads it
    export = ExportJob(session.path, session.folder / f"{session.path.stem}_export", len(session.shot.frame_indices))
    session.export = export
    add_safety_routes(app, Safety.of(session), read_json, read_upload)
    one_blas_thread()  # see there: a spinning BLAS pool made the tracing 10x slower on a busy machine
    jobs = app.state.jobs = JobRunner()
    warmup = app.state.warmup = Warmup(session)

    async def in_job(kind: str, key: Any, label: str, work, inputs: Any = None) -> Any:
        """Run ``work(job)`` as the current job of ``kind`` and ``key`` and wait for it (see the module notes)."""
        return await jobs.result(jobs.submit(kind, key, label, work, inputs))

    _add_error_handlers(app)
    _add_frame_routes(app, session, in_job)
    add_example_routes(app, session, in_job)
    add_anchor_routes(app, session, in_job)
    add_history_routes(app, session, export, jobs, warmup)
    app.mount("/viewer", StaticFiles(directory=VIEWER_STATIC), name="viewer")  # the 3D pane (static/viewer3d.js)

    @app.get("/api/camera3d")
    def camera3d() -> dict[str, Any]:  # the drawing camera, as viewer/scene.py camera_json gives it to the 3D pane
        cam = session.camera
        return {**{f.name: getattr(cam, f.name) for f in fields(cam)}, "T_world_camera": cam.T_world_camera.tolist()}

    if token is not None or hosts is not None:
        add_access_checks(app, hosts, token)  # outermost: refused requests reach nothing else
    return app


def _add_error_handlers(app: FastAPI) -> None:
    """Refused requests answer ``{"error": message}`` with their 4xx status (409 for a superseded job)."""

    @app.exception_handler(JobCancelled)
    async def _superseded(_request: Request, exc: JobCancelled) -> JSONResponse:
        superseded = exc.reason.startswith("superseded")
        return JSONResponse({"error": f"not done: {exc.reason}", "superseded": superseded, "cancelled": True},
                            status_code=409)  # fmt: skip

    @app.exception_handler(EditorError)
    async def _editor_error(_request: Request, exc: EditorError) -> JSONResponse:
        return JSONResponse({"error": str(exc)}, status_code=exc.status)

    @app.exception_handler(DrawoverError)
    async def _drawover_error(_request: Request, exc: DrawoverError) -> JSONResponse:
        return JSONResponse({"error": " ".join(str(exc).split())}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        what = "no such page or file" if exc.status_code == 404 else str(exc.detail)
        return JSONResponse({"error": f"{request.url.path}: {what}"}, status_code=exc.status_code)

    @app.exception_handler(RequestValidationError)
    async def _bad_request(_request: Request, exc: RequestValidationError) -> JSONResponse:
        parts = [f"{'.'.join(str(x) for x in e.get('loc', ()) if x not in ('query', 'path', 'body'))}: {e.get('msg')}"
                 for e in exc.errors()]  # fmt: skip
        return JSONResponse({"error": "bad request: " + "; ".join(parts)}, status_code=400)


def _add_frame_routes(app: FastAPI, session: Session, in_job) -> None:
    """The app, its state and the rendered frames."""

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/api/state")
    def get_state() -> dict[str, Any]:
        return session.state()

    @app.get("/api/frame.png")
    async def frame_png(frame: int, mode: str = "edited", style: str = "toon", scale: float = 1.0,
                        download: bool = False) -> Response:  # fmt: skip
        if mode == "stylized":  # the first stylized frame of a state solves the whole shot: a job, one per state
            await in_job("stylize", None, "solving the drawings for the whole shot",
                         lambda job: session.stylized(progress=job.set_step), inputs=session.version)  # fmt: skip
        return await run_in_threadpool(_frame, frame, mode, style, scale, download)

    def _frame(frame: int, mode: str, style: str, scale: float, download: bool) -> Response:
        png = session.render_png(frame, mode, style, scale, opaque=download)
        headers = {"Cache-Control": "no-store"}
        if download:
            kind = "lines" if style == "lines" else "frame"
            headers["Content-Disposition"] = f'attachment; filename="{session.path.stem}_{kind}_{frame:04d}.png"'
        return Response(png, media_type="image/png", headers=headers)

    @app.get("/api/skeleton")
    def skeleton(frame: int) -> dict[str, Any]:
        return session.skeleton_view(frame)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def probe_port(host: str, port: int) -> None:
    """Raise :class:`OSError` when ``host:port`` cannot be listened on now.

    The probe binds as the server's own socket does (``SO_REUSEADDR``): a port whose last connections wait in
    TIME_WAIT after an editor was killed is free, one another program listens on is not.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))


class _Terminated(Exception):
    """SIGTERM, raised in the main thread like Ctrl+C's KeyboardInterrupt."""


def _raise_terminated(_sig: int, _frame: object) -> None:
    raise _Terminated


def serve(session: Session, host: str = "127.0.0.1", port: int = 8765, announce=print, warm_report=None) -> None:
    """Serve the editor until Ctrl+C or SIGTERM.

    The address printed (``announce``) carries a new session token, ``http://127.0.0.1:PORT/?token=...``:
    only the page opened there, and clients that send the token, may use the API (:mod:`~.access`).
    The shot's lock is taken first (another editor has it: this one is read-only, and says so); unsaved
    changes found from an earlier run are announced (the page offers them). While serving, unsaved changes are
    autosaved to the recovery folder; on Ctrl+C or SIGTERM they are written there once more and one line says
    where. The first-launch warm-up (:mod:`~drawover.editor.warmup`) runs while the server starts.

    Parameters
    ----------
    session : Session
    host : str
        ``127.0.0.1`` (this computer only) unless asked otherwise.
    port : int
        ``0`` picks a free port.
    announce : callable
        Called with each line for the terminal (the URL, read-only, recovery, what happened at the stop).
    warm_report : callable, optional
        Called with each progress line of the first-launch warm-up (default: the terminal, stderr).
    """
    import uvicorn

    safety = Safety.of(session)
    token = new_token()  # only the page opened at the printed address may drive this editor
    previous = None
    serving = False
    app = None
    try:
        for line in safety.opening_lines():
            announce(line)
        if port == 0:
            port = free_port(host)
        else:
            try:
                probe_port(host, port)
            except OSError as e:
                if safety.holder is not None and safety.holder.port == port:  # the same shot, already open
                    raise DrawoverError(
                        f"{session.path.name} is already open in {safety.holder.describe()}: open the address "
                        "it printed (with its ?token=) in your browser (or add --port 0 to open it here too, "
                        "read-only)"
                    ) from None
                raise DrawoverError(
                    f"cannot listen on {host}:{port} ({e.strerror}); pick another port with --port, or --port 0"
                ) from None
        app = create_app(session, token, allowed_hosts(host, port))  # this computer's browser, the printed address
        safety.set_port(port)
        safety.start()
        serving = True
        shown = "127.0.0.1" if host in ("127.0.0.1", "localhost") else host
        announce(
            f"drawover editor: http://{shown}:{port}/?{TOKEN_QUERY}={token}  ({session.path.name}; press "
            "Ctrl+C to stop)"
        )
        app.state.warmup.start(warm_report or terminal_reporter())
        if threading.current_thread() is threading.main_thread():
            # uvicorn shuts down on SIGTERM, then raises it again with this handler back in place
            previous = signal.signal(signal.SIGTERM, _raise_terminated)
        try:
            uvicorn.run(app, host=host, port=port, log_level="warning")
        except (KeyboardInterrupt, _Terminated):
            pass  # uvicorn has stopped serving: the finally below keeps the unsaved changes
    finally:
        if serving:
            announce(safety.shutdown())
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if app is not None:
            app.state.jobs.shutdown()
        session.close()
