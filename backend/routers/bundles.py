from __future__ import annotations

from fastapi import APIRouter, Depends, Request, Response
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from calib_core.errors import InvalidInputError
from calib_core.formats.bundle import upload_name

from ..bundles import Bundles
from ..deps import bundles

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
                        parts: Bundles = Depends(bundles)) -> dict:
    """Upload a bundle zip (raw body + ?filename= or multipart 'bundle'); answers with the
    solved session."""
    ctype = request.headers.get("content-type", "")
    if ctype.startswith("multipart/form-data"):
        async with request.form(max_files=1, max_fields=8) as form:
            f = form.get("bundle")
            if not isinstance(f, UploadFile):
                raise InvalidInputError(message_code="err_upload_no_bundle_field",
                                        hint_code="hint_upload_bundle_field")
            data = await f.read()
            filename = f.filename or filename
    else:
        data = await request.body()
    if not data:
        raise InvalidInputError(message_code="err_upload_empty", hint_code="hint_upload_empty")
    overrides = {"method": method, "lift": lift, "robot_id": robot_id, "camera_id": camera_id,
                 "filename": upload_name(filename)}
    return await run_in_threadpool(parts.import_bundle, data, overrides)
