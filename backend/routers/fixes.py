from __future__ import annotations

from fastapi import APIRouter, Depends, Response

from ..deps import if_match, session_data
from ..session_data import SessionData
from .sessions import etag

router = APIRouter(tags=["fixes"])


@router.post("/sessions/{session_id}/fixes/{code}/apply")
def apply_fix(session_id: str, code: str, response: Response,
              rev: int | None = Depends(if_match),
              data: SessionData = Depends(session_data)) -> dict:
    """Apply the fix the session's consistency analysis offers for the mistake ``code``."""
    return etag(response, data.apply_fix(session_id, code, rev))
