from __future__ import annotations

from fastapi import APIRouter, Depends, Request, Response
from starlette.concurrency import run_in_threadpool

from calib_core.formats.bundle import upload_name

from .. import bundle_prep, staging, upload_parsing
from ..bundles import Bundles
from ..config import Settings
from ..deps import bundles, settings

router = APIRouter(tags=["bundles"])


@router.get("/sessions/{session_id}/bundle", response_class=Response,
            responses={200: {"content": {"application/zip": {}}}})
def export_bundle(session_id: str, parts: Bundles = Depends(bundles)) -> Response:
    """The session as a bundle zip (solves offline with `gantrycal solve`)."""
    data = parts.export_bundle(session_id)
    return Response(data, media_type="application/zip", headers={
        "Content-Disposition": f'attachment; filename="gantrycal-{session_id}.zip"'})


@router.post("/bundles", status_code=201, openapi_extra={"requestBody": {"content": {
    "application/zip": {"schema": {"type": "string", "format": "binary"}},
    "multipart/form-data": {"schema": {"type": "object", "properties": {
        "bundle": {"type": "string", "format": "binary"}}}}}}})
async def import_bundle(request: Request, method: str | None = None, lift: str | None = None,
                        robot_id: str | None = None, camera_id: str | None = None,
                        filename: str | None = None,
                        parts: Bundles = Depends(bundles),
                        cfg: Settings = Depends(settings)) -> dict:
    """Upload a bundle zip (raw body + ?filename= or multipart 'bundle'); answers with the
    solved session."""
    ctype = request.headers.get("content-type", "")
    overrides = {"method": method, "lift": lift, "robot_id": robot_id, "camera_id": camera_id,
                 "filename": upload_name(filename),
                 "bundle_name": upload_name(filename) if filename else None}
    # the body goes to a staging file, a worker reads and prepares it there (checks, analyses,
    # blob files): this process never holds the bundle's bytes (backend/bundle_prep.py)
    length = request.headers.get("content-length", "")
    stage = await run_in_threadpool(parts.new_staging,
                                    int(length) if length.isdigit() else None)
    try:
        body_path = stage / "body"
        await _receive_to(request, body_path)
        prepared = await run_in_threadpool(
            upload_parsing.run, bundle_prep.prepare_bundle_job,
            (str(body_path), ctype, cfg, overrides, str(stage)), cfg.upload_parse_timeout_s,
            "bundle")
        return await run_in_threadpool(parts.import_bundle, prepared)
    finally:
        await run_in_threadpool(staging.remove, stage)


#: the body is written to its staging file in pieces of this size, each in a thread (a write
#: can wait for the disk; the event loop must not)
RECEIVE_PIECE_BYTES = 1 << 20


async def _receive_to(request: Request, path) -> None:
    """The request's body into the file ``path`` (its size and pace capped by the app's
    BodyLimit and BodyDeadline, as for ``request.body()``)."""
    with open(path, "wb") as f:
        pending, size = [], 0
        async for chunk in request.stream():
            pending.append(chunk)
            size += len(chunk)
            if size >= RECEIVE_PIECE_BYTES:
                await run_in_threadpool(f.writelines, pending)
                pending, size = [], 0
        if pending:
            await run_in_threadpool(f.writelines, pending)
