from __future__ import annotations

from fastapi import APIRouter, Depends, Response

from ..deps import if_match, session_data
from ..models import TouchIn
from ..session_data import SessionData
from .sessions import etag

router = APIRouter(tags=["touches"])


@router.put("/sessions/{session_id}/touches/{corner}")
def put_touch(session_id: str, corner: str, body: TouchIn, response: Response,
              rev: int | None = Depends(if_match),
              data: SessionData = Depends(session_data)) -> dict:
    """Record (or redo) calibration corner A–D: {"base": [x, y, z]} or {"from_robot": true}."""
    return etag(response, data.put_touch(session_id, "calibration", corner,
                                        body.model_dump(), rev))


@router.put("/sessions/{session_id}/verification/touches/{corner}")
def put_verification_touch(session_id: str, corner: str, body: TouchIn, response: Response,
                           rev: int | None = Depends(if_match),
                           data: SessionData = Depends(session_data)) -> dict:
    """Record (or redo) a verification touch of corner A–D after the board was moved."""
    return etag(response, data.put_touch(session_id, "verification", corner,
                                        body.model_dump(), rev))
