from __future__ import annotations

from fastapi import APIRouter, Depends, Request, Response
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from calib_core.errors import InvalidInputError

from .. import upload_parsing
from ..config import Settings
from ..deps import failed_captures, if_match, session_data, settings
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


async def _put_station(phase: str, session_id: str, name: str, request: Request,
                       rev: int | None, data: SessionData, cfg: Settings) -> dict:
    ctype = request.headers.get("content-type", "")
    if ctype.startswith("multipart/form-data"):
        # refused before its body is read (no session, stale revision, wrong state, no slot):
        # the answer then closes the connection (backend/http_limits.py)
        await run_in_threadpool(data.precheck_station_upload, session_id, phase, name, rev)
        with request.app.state.upload_slots.held(request.scope):
            # the raw body here; multipart, image and cloud are parsed in a worker process
            body = await request.body()
            up = await run_in_threadpool(upload_parsing.run, upload_parsing.station_upload_job,
                                         (body, ctype), cfg.upload_parse_timeout_s,
                                         "station upload")
            del body
            return await run_in_threadpool(
                data.put_station_upload, session_id, phase, name, image=up["image"],
                image_name=up["image_name"] or "image.png", cloud=up["cloud"],
                cloud_name=up["cloud_name"] or "cloud.npy", tcp=up["tcp"], if_match=rev,
                units="mm",  # the worker converted the cloud to mm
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
                      data: SessionData = Depends(session_data),
                      cfg: Settings = Depends(settings)) -> dict:
    """Record (or redo) a calibration station: multipart upload or {"capture": true}."""
    return etag(response, await _put_station("calibration", session_id, name, request, rev,
                                             data, cfg))


@router.put("/sessions/{session_id}/verification/stations/{name}", openapi_extra=_BODY_DOC)
async def put_verification_station(session_id: str, name: str, request: Request,
                                   response: Response, rev: int | None = Depends(if_match),
                                   data: SessionData = Depends(session_data),
                                   cfg: Settings = Depends(settings)) -> dict:
    """Record (or redo) a verification station: multipart upload or {"capture": true}."""
    return etag(response, await _put_station("verification", session_id, name, request, rev,
                                             data, cfg))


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
