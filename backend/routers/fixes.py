from __future__ import annotations

from fastapi import APIRouter, Depends, Response

from ..deps import if_match, service
from ..service import Service
from .sessions import etag

router = APIRouter(tags=["fixes"])


@router.post("/sessions/{session_id}/fixes/{code}/apply")
def apply_fix(session_id: str, code: str, response: Response,
              rev: int | None = Depends(if_match), svc: Service = Depends(service)) -> dict:
    """Apply the fix the session's consistency analysis offers for the mistake ``code``."""
    return etag(response, svc.apply_fix(session_id, code, rev))
