from __future__ import annotations

from fastapi import APIRouter, Body, Depends, Response

from ..calibration import Calibration
from ..deps import calibration, if_match
from ..models import AcceptIn, SolveIn, VerifyIn
from .sessions import etag

router = APIRouter(tags=["solve"])


@router.post("/sessions/{session_id}/solve")
def solve(session_id: str, response: Response, body: SolveIn = Body(default_factory=SolveIn),
          rev: int | None = Depends(if_match), cal: Calibration = Depends(calibration)) -> dict:
    """Solve cam2tool from the touches and calibration stations (method, lift optional)."""
    return etag(response, cal.solve(session_id, body.model_dump(exclude_none=True), rev))


@router.post("/sessions/{session_id}/verify")
def verify(session_id: str, response: Response, body: VerifyIn = Body(default_factory=VerifyIn),
           rev: int | None = Depends(if_match), cal: Calibration = Depends(calibration)) -> dict:
    """Check the solved calibration against the verification touches (paper eq. 21)."""
    return etag(response, cal.verify(session_id, body.model_dump(exclude_none=True), rev))


@router.post("/sessions/{session_id}/accept")
def accept(session_id: str, response: Response, body: AcceptIn = Body(default_factory=AcceptIn),
           rev: int | None = Depends(if_match), cal: Calibration = Depends(calibration)) -> dict:
    """Accept a verified calibration: it becomes the active one of its robot/camera pair."""
    return etag(response, cal.accept(session_id, body.model_dump(exclude_none=True), rev))
