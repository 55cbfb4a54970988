"""Serve viser's web client and relay its websocket on the app's own port.

A shop-floor firewall then needs one rule: the page is ``GET /viser/`` (the ``index.html``
installed with the viser package, never a copy, so client and server versions always match)
and the client opens its websocket at ``/viser`` (viser derives it from the page URL), which is
relayed to the viser server listening on 127.0.0.1 only.

``make_router(port_of)`` returns the routes; ``port_of()`` gives the viser server's port (or
None while it is not running, answered with 503).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

from fastapi import APIRouter, Depends, FastAPI, Request, WebSocket
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse
from pydantic import BaseModel, Field
from starlette.websockets import WebSocketDisconnect

from .deps import require_token

log = logging.getLogger("gantrycal.backend.viser_relay")

#: viser sends whole scenes (point clouds) in one frame: allow large ones (viser allows 50 MB)
MAX_FRAME_BYTES = 64 * 1024 * 1024


@lru_cache(maxsize=1)
def client_html() -> bytes:
    """The installed viser client (one self-contained file: no CDN, no fonts)."""
    import viser

    path = Path(viser.__file__).parent / "client" / "build" / "index.html"
    return path.read_bytes()


class FocusIn(BaseModel):
    """``PUT /viser/focus``: which session the 3D view shows, and the labels' language."""

    session_id: str | None = Field(None, max_length=64)
    lang: str | None = Field(None, max_length=16)


def _unavailable() -> JSONResponse:
    return JSONResponse(
        {
            "code": "viewer_unavailable",
            "message": "the 3D viewer is not running on this server",
            "hint": "start the server with the viewer enabled (it is on by default)",
        },
        status_code=503,
    )


def make_router(port_of: Callable[[], int | None],
                focus: Callable[[str | None], None] | None = None) -> APIRouter:
    """``/viser/`` (the client), ``/viser`` (its websocket) and ``PUT /viser/focus``.

    ``focus(session_id)`` tells the viewer which session the wizard shows; it changes only the
    picture, never session data.
    """
    # the token rule on the router itself: viewer.install() puts these routes in front of the
    # app's, where the app-wide dependency does not reach them
    router = APIRouter(include_in_schema=False, dependencies=[Depends(require_token)])

    @router.put("/viser/focus")
    async def viser_focus(request: Request, body: FocusIn):
        viewer = getattr(request.app.state, "viewer", None)
        if body.lang is not None and viewer is not None and hasattr(viewer, "set_language"):
            viewer.set_language(body.lang)  # the scene's few labels follow the wizard's language
        if focus is None or port_of() is None:
            return _unavailable()
        focus(body.session_id)
        return {"session_id": body.session_id}

    @router.get("/viser")
    async def viser_redirect():
        return RedirectResponse("/viser/", status_code=307)

    @router.get("/viser/")
    async def viser_page():
        if port_of() is None:
            return _unavailable()
        # no-store: after a viser upgrade the page must come from the new install
        return HTMLResponse(client_html(), headers={"Cache-Control": "no-store"})

    @router.websocket("/viser")
    async def viser_socket(ws: WebSocket):
        await relay(ws, port_of())

    return router


def install(app: FastAPI, port_of, focus=None) -> None:
    """Put the relay routes first on ``app`` (ahead of a static mount at ``/``), once."""
    if any(getattr(r, "path", None) == "/viser/" for r in _flat_routes(app.router.routes)):
        return
    router = make_router(port_of, focus)
    for route in reversed(router.routes):
        app.router.routes.insert(0, route)


def _flat_routes(routes):
    """Routes, with those of included routers (FastAPI keeps those as one entry) spread out."""
    for r in routes:
        inner = getattr(r, "original_router", None)
        if inner is not None:
            yield from _flat_routes(inner.routes)
        else:
            yield r


async def relay(ws: WebSocket, port: int | None) -> None:
    """Pump frames both ways between the browser and viser's own websocket server."""
    import websockets

    if port is None:
        await ws.close(code=1013)
        return
    offered = [p.strip() for p in ws.headers.get("sec-websocket-protocol", "").split(",")]
    viser_protos = [p for p in offered if p.startswith("viser-v")]
    try:
        upstream = await websockets.connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=viser_protos or None,
            max_size=MAX_FRAME_BYTES,
            compression=None,
            open_timeout=5,
            ping_interval=None,
        )
    except (TimeoutError, OSError, websockets.exceptions.WebSocketException):
        log.warning("viser server on port %s is not reachable", port)
        await ws.close(code=1013)
        return
    await ws.accept(subprotocol=upstream.subprotocol)

    async def browser_to_viser():
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                return
            if msg.get("bytes") is not None:
                await upstream.send(msg["bytes"])
            elif msg.get("text") is not None:
                await upstream.send(msg["text"])

    async def viser_to_browser():
        async for data in upstream:
            if isinstance(data, bytes):
                await ws.send_bytes(data)
            else:
                await ws.send_text(data)

    tasks = [asyncio.ensure_future(browser_to_viser()), asyncio.ensure_future(viser_to_browser())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            try:
                await t
            except (asyncio.CancelledError, WebSocketDisconnect, Exception):  # noqa: BLE001
                pass
        await upstream.close()
        try:
            await ws.close()
        except (RuntimeError, WebSocketDisconnect):  # already closed by the browser
            pass
