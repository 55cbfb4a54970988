from __future__ import annotations

from fastapi import APIRouter, Depends, Response

from ..deps import if_match, service
from ..models import SessionIn
from ..service import Service

router = APIRouter(tags=["sessions"])


def etag(response: Response, body: dict) -> dict:
    if "revision" in body:
        response.headers["ETag"] = f'"{body["revision"]}"'
    return body


@router.post("/sessions", status_code=201)
def create_session(body: SessionIn, response: Response,
                   svc: Service = Depends(service)) -> dict:
    """Start a calibration session (board, tolerance, method, robot/camera ids, operator)."""
    out = svc.create_session(body.model_dump(exclude_none=True))
    if svc.sim is not None:  # the simulator starts every session from the same rig
        svc.sim.reset()
        svc.events.publish("sim", None, what="reset")
    return etag(response, out)


@router.get("/sessions")
def list_sessions(svc: Service = Depends(service)) -> list[dict]:
    """All sessions, newest first (id, state, revision, robot/camera ids)."""
    return svc.list_sessions()


@router.get("/sessions/{session_id}")
def get_session(session_id: str, response: Response, svc: Service = Depends(service)) -> dict:
    """One session: state, revision, next_action, touches, stations, result, verification."""
    return etag(response, svc.get_session(session_id))


@router.delete("/sessions/{session_id}")
def delete_session(session_id: str, rev: int | None = Depends(if_match),
                   svc: Service = Depends(service)) -> dict:
    """Delete a session (its accepted calibration, if any, stays in the history)."""
    return svc.delete_session(session_id, rev)
