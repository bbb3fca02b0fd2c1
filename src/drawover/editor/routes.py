"""The editor's routes for the examples, their drawings and poses, the anchors and the preview, the history,
saving and export (the endpoints are listed in :mod:`~drawover.editor.server`).

Every route is thin: it parses the request, calls the session (which calls the library) and answers JSON or PNG;
the slow ones run as background jobs through ``in_job`` (:func:`~drawover.editor.server.create_app`'s).
"""

from __future__ import annotations

import os
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, Response
from starlette.concurrency import run_in_threadpool

from .drawings import MAX_UPLOAD_BYTES
from .errors import EditorError
from .export import EXPORT_FILES, ExportJob
from .jobs import JobRunner
from .preview import check_scale
from .safety import Safety
from .session import Session
from .thumbnails import alternative_png
from .warmup import Warmup

__all__ = ["add_anchor_routes", "add_example_routes", "add_history_routes", "json_body", "read_json", "read_upload"]


def json_body(body: Any) -> dict[str, Any]:
    if not isinstance(body, dict):
        raise EditorError(400, "the request body must be a JSON object")
    return body


async def read_json(request: Request) -> dict[str, Any]:
    try:
        body = await request.json()
    except (ValueError, RecursionError):  # RecursionError: nested thousands deep
        raise EditorError(400, "the request body is not valid JSON (or is nested too deep)") from None
    return json_body(body)


async def read_upload(request: Request) -> tuple[bytes, str | None]:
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


def add_example_routes(app: FastAPI, session: Session, in_job) -> None:
    """Drawing frames, their drawings, and their poses (hand edits, the fit, its alternatives)."""

    @app.post("/api/examples")
    async def add_example(request: Request) -> dict[str, Any]:
        body = await read_json(request)
        await run_in_threadpool(session.add_example, body.get("frame"), body.get("before"), body.get("after"))
        return session.state()

    @app.patch("/api/examples/{frame}")
    async def patch_example(frame: int, request: Request) -> dict[str, Any]:
        body = await read_json(request)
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
        data, name = await read_upload(request)
        rel = await run_in_threadpool(session.set_drawing, frame, data, name)
        return {**session.state(), "drawing": rel}

    @app.post("/api/examples/{frame}/pose")
    async def pose(frame: int, request: Request) -> dict[str, Any]:
        body = await read_json(request)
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


def add_anchor_routes(app: FastAPI, session: Session, in_job) -> None:
    """Snapping, anchors, and the preview."""

    @app.post("/api/examples/{frame}/snap")
    async def snap(frame: int, request: Request) -> dict[str, Any]:
        body = await read_json(request)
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
        body = await read_json(request)
        i = await run_in_threadpool(session.add_anchor, frame, body.get("mesh_xy"), body.get("xy"))
        return {**session.anchors_view(frame, curves=False), "index": i, "state": session.state()}

    @app.patch("/api/examples/{frame}/anchors/{index}")
    async def move_anchor(frame: int, index: int, request: Request) -> dict[str, Any]:
        body = await read_json(request)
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


def add_history_routes(app: FastAPI, session: Session, export: ExportJob, jobs: JobRunner, warmup: Warmup) -> None:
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
