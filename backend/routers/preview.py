"""GET /camera/preview.jpg: what the camera would see now (backend/preview.py)."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Request, Response
from starlette.concurrency import run_in_threadpool

router = APIRouter(tags=["camera"])

#: the longest a poll is held for the next frame (s); the pacing's gap is far shorter
MAX_HOLD_S = 2.0


@router.get("/camera/preview.jpg", response_class=Response,
            responses={200: {"content": {"image/jpeg": {}}}, 304: {"description": "unchanged"}})
async def camera_preview(request: Request) -> Response:
    """The camera's live preview at the gantry's current TCP, detected centres drawn in green
    (simulated rig only; other sources answer 409 ``preview_unavailable``). ``X-Circles-Found``
    / ``X-Circles-Expected`` / ``X-Preview-Tcp`` describe it; send ``If-None-Match`` with the
    last ``ETag`` to get 304 while nothing moved. A poll while the gantry moves is held until
    the next frame may be rendered (renders are paced, backend/preview.py), so one request at a
    time, re-sent when it returns, follows the gantry."""
    preview = request.app.state.preview
    # held here on the event loop (no worker thread waits), then the frame at the latest TCP
    wait = min(MAX_HOLD_S, preview.due_in_s())
    if wait > 0:  # + 10 ms: asyncio may wake a timer up to its clock resolution early
        await asyncio.sleep(wait + 0.01)
    frame = await run_in_threadpool(preview.frame)
    headers = {"ETag": f'"{frame.etag}"', "Cache-Control": "no-cache",
               "X-Circles-Found": str(frame.found), "X-Circles-Expected": str(frame.expected),
               "X-Preview-Tcp": ",".join(f"{x:.3f}" for x in frame.tcp)}
    if request.headers.get("if-none-match", "").strip('"') == frame.etag:
        return Response(status_code=304, headers=headers)
    return Response(frame.jpeg, media_type="image/jpeg", headers=headers)
