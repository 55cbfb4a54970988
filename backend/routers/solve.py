from __future__ import annotations

from fastapi import APIRouter, Body, Depends, Response

from ..deps import if_match, service
from ..models import AcceptIn, SolveIn, VerifyIn
from ..service import Service
from .sessions import etag

router = APIRouter(tags=["solve"])


@router.post("/sessions/{session_id}/solve")
def solve(session_id: str, response: Response, body: SolveIn = Body(default_factory=SolveIn),
          rev: int | None = Depends(if_match), svc: Service = Depends(service)) -> dict:
    """Solve cam2tool from the touches and calibration stations (method, lift optional)."""
    return etag(response, svc.solve(session_id, body.model_dump(exclude_none=True), rev))


@router.post("/sessions/{session_id}/verify")
def verify(session_id: str, response: Response, body: VerifyIn = Body(default_factory=VerifyIn),
           rev: int | None = Depends(if_match), svc: Service = Depends(service)) -> dict:
    """Check the solved calibration against the verification touches (paper eq. 21)."""
    return etag(response, svc.verify(session_id, body.model_dump(exclude_none=True), rev))


@router.post("/sessions/{session_id}/accept")
def accept(session_id: str, response: Response, body: AcceptIn = Body(default_factory=AcceptIn),
           rev: int | None = Depends(if_match), svc: Service = Depends(service)) -> dict:
    """Accept a verified calibration: it becomes the active one of its robot/camera pair."""
    return etag(response, svc.accept(session_id, body.model_dump(exclude_none=True), rev))
