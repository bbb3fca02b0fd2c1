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

import os
import signal
import socket
import threading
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
from .export import EXPORT_FILES, ExportJob
from .jobs import JobCancelled, JobRunner, one_blas_thread
from .limits import BodyLimit
from .preview import check_scale
from .safety import Safety
from .safety_api import add_safety_routes
from .session import MAX_UPLOAD_BYTES, EditorError, Session
from .thumbnails import alternative_png
from .warmup import Warmup, terminal_reporter

__all__ = ["STATIC", "create_app", "free_port", "probe_port", "serve"]

STATIC = Path(__file__).resolve().parent / "static"
"""The client: plain HTML, CSS and ES modules."""


def _json_body(body: Any) -> dict[str, Any]:
    if not isinstance(body, dict):
        raise EditorError(400, "the request body must be a JSON object")
    return body


async def _read_json(request: Request) -> dict[str, Any]:
    try:
        body = await request.json()
    except (ValueError, RecursionError):  # RecursionError: nested thousands deep
        raise EditorError(400, "the request body is not valid JSON (or is nested too deep)") from None
    return _json_body(body)


async def _read_upload(request: Request) -> tuple[bytes, str | None]:
    """The drawing file (and the ``name`` field) of a multipart upload, at most :data:`MAX_UPLOAD_BYTES`
    (the body's size is limited as it arrives: :mod:`~drawover.editor.limits`)."""
    try:
        form = await request.form(max_files=1, max_fields=4)
    except EditorError:  # the body passed its limit
        raise
    except Exception:  # noqa: BLE001 - any malformed multipart body
        raise EditorError(400, "send the drawing as a multipart form with a 'file' field") from None
    try:
        upload = form.get("file")
        if upload is None or isinstance(upload, str):
            raise EditorError(400, "send the drawing as a multipart form with a 'file' field")
        data = await upload.read(MAX_UPLOAD_BYTES + 1)
        name = form.get("name")
    finally:
        await form.close()
    return data, name if isinstance(name, str) else None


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
    add_safety_routes(app, Safety.of(session), _read_json, _read_upload)
    one_blas_thread()  # see there: a spinning BLAS pool made the tracing 10x slower on a busy machine
    jobs = app.state.jobs = JobRunner()
    warmup = app.state.warmup = Warmup(session)

    async def in_job(kind: str, key: Any, label: str, work, inputs: Any = None) -> Any:
        """Run ``work(job)`` as the current job of ``kind`` and ``key`` and wait for it (see the module notes)."""
        return await jobs.result(jobs.submit(kind, key, label, work, inputs))

    _add_error_handlers(app)
    _add_frame_routes(app, session, in_job)
    _add_example_routes(app, session, in_job)
    _add_anchor_routes(app, session, in_job)
    _add_history_routes(app, session, export, jobs, warmup)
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


def _add_example_routes(app: FastAPI, session: Session, in_job) -> None:
    """Drawing frames, their drawings, and their poses (hand edits, the fit, its alternatives)."""

    @app.post("/api/examples")
    async def add_example(request: Request) -> dict[str, Any]:
        body = await _read_json(request)
        await run_in_threadpool(session.add_example, body.get("frame"), body.get("before"), body.get("after"))
        return session.state()

    @app.patch("/api/examples/{frame}")
    async def patch_example(frame: int, request: Request) -> dict[str, Any]:
        body = await _read_json(request)
        if "auto_anchors" in body:
            await run_in_threadpool(session.set_auto_anchors, frame, body["auto_anchors"])
        if "before" in body or "after" in body:
            await run_in_threadpool(session.set_range, frame, body.get("before"), body.get("after"),
                                    body.get("gesture"))  # fmt: skip
        return session.state()

    @app.delete("/api/examples/{frame}")
    def delete_example(frame: int) -> dict[str, Any]:
        session.remove_example(frame)
        return session.state()

    @app.get("/api/examples/{frame}/drawing")
    def get_drawing(frame: int) -> FileResponse:
        p = session.drawing_file(frame)
        media = "image/jpeg" if p.suffix.lower() in (".jpg", ".jpeg") else "image/png"
        return FileResponse(p, media_type=media, headers={"Cache-Control": "no-store"})

    @app.post("/api/examples/{frame}/drawing")
    async def upload_drawing(frame: int, request: Request) -> dict[str, Any]:
        session.example_index(frame)
        data, name = await _read_upload(request)
        rel = await run_in_threadpool(session.set_drawing, frame, data, name)
        return {**session.state(), "drawing": rel}

    @app.post("/api/examples/{frame}/pose")
    async def pose(frame: int, request: Request) -> dict[str, Any]:
        body = await _read_json(request)
        if body.get("op") == "fit":  # seconds of work: a cancellable job (a cancelled fit writes nothing)
            fit = await in_job("fit", frame, f"fitting the pose of frame {frame} to the drawing",
                               lambda job: session.fit_pose(frame, joints=body.get("joints"), joint=body.get("joint"),
                                                            chain=body.get("chain"), root=body.get("root"),
                                                            check=job.check, should_stop=job.stopping))  # fmt: skip
            extra = {"fit": fit}
        else:
            extra = await run_in_threadpool(session.pose_op, frame, body)
        out = {"version": session.version, "dirty": session.dirty, "can_undo": session.history.can_undo,
               "can_redo": session.history.can_redo, "pose": session.doc["examples"][session.example_index(frame)]
               .get("pose")}  # fmt: skip
        out.update(extra or {})
        return out

    @app.get("/api/examples/{frame}/alternatives/{index}.png")
    def alternative_thumbnail(frame: int, index: int, scale: float = 0.3) -> Response:
        png = alternative_png(session, frame, index, scale)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})


def _add_anchor_routes(app: FastAPI, session: Session, in_job) -> None:
    """Snapping, anchors, and the preview."""

    @app.post("/api/examples/{frame}/snap")
    async def snap(frame: int, request: Request) -> dict[str, Any]:
        body = await _read_json(request)
        side = body.get("side", "mesh")
        if side == "mesh":
            return await run_in_threadpool(session.snap_mesh, frame, body.get("xy"))
        if side == "ink":
            return await run_in_threadpool(session.snap_ink, frame, body.get("xy"))
        raise EditorError(400, f"side {side!r}: use mesh (the rendering) or ink (the drawing)")

    @app.get("/api/examples/{frame}/anchors")
    async def anchors(frame: int, curves: bool = True) -> dict[str, Any]:
        if not curves:
            return await run_in_threadpool(session.anchors_view, frame, False)
        return await in_job("trace", frame, f"tracing the lines between the anchors of frame {frame}",
                            lambda job: session.anchors_view(frame, True), inputs=session.version)  # fmt: skip

    @app.post("/api/examples/{frame}/anchors")
    async def add_anchor(frame: int, request: Request) -> dict[str, Any]:
        body = await _read_json(request)
        i = await run_in_threadpool(session.add_anchor, frame, body.get("mesh_xy"), body.get("xy"))
        return {**session.anchors_view(frame, curves=False), "index": i, "state": session.state()}

    @app.patch("/api/examples/{frame}/anchors/{index}")
    async def move_anchor(frame: int, index: int, request: Request) -> dict[str, Any]:
        body = await _read_json(request)
        changed = await run_in_threadpool(session.move_anchor, frame, index, body.get("mesh_xy"), body.get("xy"),
                                          body.get("gesture"))  # fmt: skip
        return {**session.anchors_view(frame, curves=False), "changed": changed, "state": session.state()}

    @app.delete("/api/examples/{frame}/anchors/{index}")
    def delete_anchor(frame: int, index: int) -> dict[str, Any]:
        session.delete_anchor(frame, index)
        return {**session.anchors_view(frame, curves=False), "state": session.state()}

    @app.get("/api/examples/{frame}/preview.png")
    async def preview(frame: int, scale: float = 1.0, quick: bool = False) -> Response:
        check_scale(scale)
        label = f"bending frame {frame} to the drawing" + (" (quick)" if quick else "")
        png = await in_job("preview-quick" if quick else "preview", frame, label,
                           lambda job: session.preview_png(frame, scale, quick),
                           inputs=(session.version, scale))  # fmt: skip
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})


def _add_history_routes(app: FastAPI, session: Session, export: ExportJob, jobs: JobRunner, warmup: Warmup) -> None:
    """Undo and redo, save, export and its files, the jobs and the warm-up."""

    @app.post("/api/undo")
    def undo() -> dict[str, Any]:
        if not session.undo():
            raise EditorError(409, "nothing to undo")
        return session.state()

    @app.post("/api/redo")
    def redo() -> dict[str, Any]:
        if not session.redo():
            raise EditorError(409, "nothing to redo")
        return session.state()

    @app.post("/api/save")
    def save(force: bool = False) -> dict[str, Any]:
        saved = session.save(force)
        Safety.of(session).forget()  # the recovery folder's changes are in the shot file now
        return {**session.state(), **saved}

    @app.post("/api/export")
    def start_export() -> dict[str, Any]:
        if export.state == "running":
            raise EditorError(409, "an export is already running; wait for it to finish")
        missing = [e["frame"] for e in session.doc["examples"] if not session.drawing_file_exists(e["frame"])]
        if missing:
            raise EditorError(
                409, f"frame(s) {', '.join(map(str, missing))} have no drawing yet; load one or remove them"
            )
        session.save()
        Safety.of(session).forget()
        try:
            export.start(on_result=session.keep_stylized())
        except RuntimeError:  # a second Export pressed while the first was starting
            raise EditorError(409, "an export is already running; wait for it to finish") from None
        return export.status()

    @app.get("/api/export")
    def export_status() -> dict[str, Any]:
        return export.status()

    @app.get("/api/jobs")
    def jobs_running() -> dict[str, Any]:
        return {"jobs": jobs.active()}

    @app.delete("/api/jobs/{job_id}")
    def cancel_job(job_id: int) -> dict[str, Any]:
        if not jobs.cancel(job_id):
            raise EditorError(404, f"no job {job_id} is running (it may have finished); nothing to cancel")
        return {"jobs": jobs.active()}

    @app.get("/api/warmup")
    def warmup_status() -> dict[str, Any]:
        return warmup.status()

    @app.get("/api/export/files/{name:path}")
    def export_file(name: str) -> FileResponse:
        if name not in EXPORT_FILES:
            status = 404 if "/" not in name and ".." not in name else 400
            raise EditorError(status, f"{name!r} is not an export output; ask for one of {', '.join(EXPORT_FILES)}")
        p = export.out_dir / name
        real, folder = os.path.realpath(p), os.path.realpath(session.folder)
        if os.path.commonpath([real, folder]) != folder:
            raise EditorError(403, f"{p} leads outside the shot folder {folder} (a symbolic link); the editor serves "
                                   "only the shot's own files: remove the link and export again")  # fmt: skip
        if not p.is_file():
            raise EditorError(404, f"{name} has not been exported yet; press Export first")
        media = {"stylized.glb": "model/gltf-binary", "preview.mp4": "video/mp4"}.get(name, "application/json")
        return FileResponse(p, media_type=media, filename=name)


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
