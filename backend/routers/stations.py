from __future__ import annotations

import json

from fastapi import APIRouter, Depends, Request, Response
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from calib_core.errors import InvalidInputError

from ..deps import failed_captures, if_match, session_data
from ..failed_captures import FailedCaptures
from ..models import CaptureIn
from ..session_data import SessionData
from .sessions import etag

router = APIRouter(tags=["stations"])

_BODY_DOC = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["image", "cloud"],
                    "properties": {
                        "image": {"type": "string", "format": "binary",
                                  "description": "png/tif/bmp/jpg, same size as the cloud"},
                        "cloud": {"type": "string", "format": "binary",
                                  "description": "organized cloud: npy/npz/pcd/ply/tif, mm"},
                        "tcp": {"type": "string", "description": "[x, y, z] base mm; default: "
                                "the TCP last pushed by the gateway"},
                        "units": {"type": "string", "enum": ["mm", "m"]},
                    },
                }
            },
            "application/json": {"schema": CaptureIn.model_json_schema()},
        },
    }
}


def _parse_tcp(value) -> list[float] | None:
    if value is None or value == "":
        return None
    text = str(value).strip()
    try:
        v = json.loads(text if text.startswith("[") else f"[{text}]")
    except (ValueError, RecursionError):
        raise InvalidInputError(message_code="err_station_tcp_text", params={"value": repr(text)},
                                field="tcp") from None
    return v


async def _put_station(phase: str, session_id: str, name: str, request: Request,
                       rev: int | None, data: SessionData) -> dict:
    ctype = request.headers.get("content-type", "")
    if ctype.startswith("multipart/form-data"):
        async with request.form(max_files=4, max_fields=16) as form:
            image, cloud = form.get("image"), form.get("cloud")
            if not isinstance(image, UploadFile) or not isinstance(cloud, UploadFile):
                raise InvalidInputError(message_code="err_station_two_files",
                                        hint_code="hint_station_two_files")
            image_bytes, cloud_bytes = await image.read(), await cloud.read()
            return await run_in_threadpool(
                data.put_station_upload, session_id, phase, name, image=image_bytes,
                image_name=image.filename or "image.png", cloud=cloud_bytes,
                cloud_name=cloud.filename or "cloud.npy", tcp=_parse_tcp(form.get("tcp")),
                if_match=rev, units=str(form.get("units") or "mm"),
            )
    if ctype.startswith("application/json") or not ctype:
        raw = await request.body()
        try:
            body = CaptureIn.model_validate_json(raw or b"{}")
        except ValidationError as e:
            from fastapi.exceptions import RequestValidationError

            raise RequestValidationError(e.errors()) from None
        return await run_in_threadpool(data.put_station_capture, session_id, phase, name,
                                       body.model_dump(), rev)
    raise InvalidInputError(message_code="err_station_content_type", params={"ctype": repr(ctype)},
                            hint_code="hint_station_content_type")


@router.put("/sessions/{session_id}/stations/{name}", openapi_extra=_BODY_DOC)
async def put_station(session_id: str, name: str, request: Request, response: Response,
                      rev: int | None = Depends(if_match),
                      data: SessionData = Depends(session_data)) -> dict:
    """Record (or redo) a calibration station: multipart upload or {"capture": true}."""
    return etag(response, await _put_station("calibration", session_id, name, request, rev,
                                             data))


@router.put("/sessions/{session_id}/verification/stations/{name}", openapi_extra=_BODY_DOC)
async def put_verification_station(session_id: str, name: str, request: Request,
                                   response: Response, rev: int | None = Depends(if_match),
                                   data: SessionData = Depends(session_data)) -> dict:
    """Record (or redo) a verification station: multipart upload or {"capture": true}."""
    return etag(response, await _put_station("verification", session_id, name, request, rev,
                                             data))


@router.get("/sessions/{session_id}/stations/{name}/image.png",
            response_class=Response, responses={200: {"content": {"image/png": {}}}})
def station_image(session_id: str, name: str,
                  data: SessionData = Depends(session_data)) -> Response:
    """The calibration station's image as PNG."""
    return Response(data.station_image_png(session_id, "calibration", name),
                    media_type="image/png")


@router.get("/sessions/{session_id}/verification/stations/{name}/image.png",
            response_class=Response, responses={200: {"content": {"image/png": {}}}})
def verification_station_image(session_id: str, name: str,
                               data: SessionData = Depends(session_data)) -> Response:
    """The verification station's image as PNG."""
    return Response(data.station_image_png(session_id, "verification", name),
                    media_type="image/png")


@router.get("/sessions/{session_id}/failed_capture.png",
            response_class=Response, responses={200: {"content": {"image/png": {}}}})
def failed_capture_image(session_id: str, phase: str = "calibration",
                         failed: FailedCaptures = Depends(failed_captures)) -> Response:
    """The image of the session's last refused capture of ``phase`` (kept in memory)."""
    from ..errors import NotFound

    item = failed.get(session_id, phase)
    if item is None:
        raise NotFound(code="no_failed_capture", message_code="err_no_failed_capture",
                       params={"session_id": session_id, "phase": phase})
    return Response(item["png"], media_type="image/png", headers={"Cache-Control": "no-store"})
