from __future__ import annotations

from fastapi import APIRouter, Depends, Request, Response
from starlette.concurrency import run_in_threadpool

from calib_core.formats.bundle import upload_name

from .. import upload_parsing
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
    # the raw body here; multipart and the zip are read in a worker process
    body = await request.body()
    session = await run_in_threadpool(upload_parsing.run, upload_parsing.bundle_job,
                                      (body, ctype, cfg, filename), cfg.upload_parse_timeout_s,
                                      "bundle")
    del body
    overrides = {"method": method, "lift": lift, "robot_id": robot_id, "camera_id": camera_id,
                 "filename": upload_name(filename),
                 "bundle_name": upload_name(filename) if filename else None}
    return await run_in_threadpool(parts.import_bundle, session, overrides)
