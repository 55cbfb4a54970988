from __future__ import annotations

from fastapi import APIRouter, Depends, Response

from ..deps import events, if_match, session_data, sim_rig
from ..events import EventBroker
from ..models import SessionIn
from ..session_data import SessionData
from ..sim_rig import SimulatedRig

router = APIRouter(tags=["sessions"])


def etag(response: Response, body: dict) -> dict:
    if "revision" in body:
        response.headers["ETag"] = f'"{body["revision"]}"'
    return body


@router.post("/sessions", status_code=201)
def create_session(body: SessionIn, response: Response,
                   data: SessionData = Depends(session_data),
                   sim: SimulatedRig | None = Depends(sim_rig),
                   broker: EventBroker = Depends(events)) -> dict:
    """Start a calibration session (board, tolerance, method, robot/camera ids, operator)."""
    out = data.create_session(body.model_dump(exclude_none=True))
    if sim is not None:  # the simulator starts every session from the same rig
        sim.reset()
        broker.publish("sim", None, what="reset")
    return etag(response, out)


@router.get("/sessions")
def list_sessions(data: SessionData = Depends(session_data)) -> list[dict]:
    """All sessions, newest first (id, state, revision, robot/camera ids)."""
    return data.list_sessions()


@router.get("/sessions/{session_id}")
def get_session(session_id: str, response: Response,
                data: SessionData = Depends(session_data)) -> dict:
    """One session: state, revision, next_action, touches, stations, result, verification."""
    return etag(response, data.get_session(session_id))


@router.delete("/sessions/{session_id}")
def delete_session(session_id: str, rev: int | None = Depends(if_match),
                   data: SessionData = Depends(session_data)) -> dict:
    """Delete a session (its accepted calibration, if any, stays in the history)."""
    return data.delete_session(session_id, rev)
