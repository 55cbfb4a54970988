from __future__ import annotations

import asyncio

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from ..deps import events, session_data
from ..events import EventBroker, sse_format
from ..session_data import SessionData

router = APIRouter(tags=["events"])
KEEPALIVE_S = 15.0


def _stream(request: Request, broker: EventBroker, q, session_id: str | None, snapshot,
            max_events: int | None):

    async def gen():
        try:
            if snapshot is not None:
                yield sse_format({"type": "snapshot", "session_id": session_id, "seq": 0,
                                  "session": snapshot}, "snapshot")
            sent = 0
            while max_events is None or sent < max_events:
                try:
                    ev = await asyncio.wait_for(q.get(), KEEPALIVE_S)
                except TimeoutError:
                    if await request.is_disconnected():
                        return
                    yield ": keepalive\n\n"
                    continue
                yield sse_format(ev)
                sent += 1
        finally:
            broker.unsubscribe(q)

    return StreamingResponse(gen(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


@router.get("/sessions/{session_id}/events", response_class=StreamingResponse)
async def session_events(session_id: str, request: Request,
                         max_events: int | None = Query(None, ge=0),
                         broker: EventBroker = Depends(events),
                         data: SessionData = Depends(session_data)):
    """Server-sent events: a snapshot, then one event per change of this session."""
    q = broker.subscribe(session_id)  # before the snapshot: no change can fall between
    try:
        snapshot = await run_in_threadpool(data.get_session, session_id)  # 404 if unknown
    except BaseException:
        broker.unsubscribe(q)
        raise
    return _stream(request, broker, q, session_id, snapshot, max_events)


@router.get("/events", response_class=StreamingResponse)
async def all_events(request: Request, max_events: int | None = Query(None, ge=0),
                     broker: EventBroker = Depends(events)):
    """Server-sent events of every session, robot TCP pushes, sim moves and calibrations."""
    return _stream(request, broker, broker.subscribe(None), None, None, max_events)
