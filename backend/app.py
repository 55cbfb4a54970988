"""The FastAPI app: ``create_app(settings)`` wires store, sources, service and routers.

API under ``/api/v1`` (OpenAPI at ``/docs``); the static wizard (``frontend/``) at ``/`` when
``frontend/index.html`` exists. The 3D viewer hook: if ``backend/viewer.py`` exists and defines
``create_viewer(app, settings)``, it is called at startup (its return value is kept as
``app.state.viewer`` and its ``stop()`` or ``close()`` called at shutdown). The viewer reads
through ``app.state.service`` and follows changes with ``app.state.events.add_listener(fn)``.
"""

from __future__ import annotations

import json
import logging
import sqlite3
import sys
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

import calib_core
from calib_core.messages import sentence

from . import analysis, errors, staging, upload_parsing, viser_relay
from .config import Settings
from .deps import require_token
from .events import EventBroker
from .fastpath import TransformFastPath
from .http_limits import BodyDeadline, SlotCounter, UploadSlots
from .models import ERROR_RESPONSES
from .preview import CameraPreview
from .routers import (
    bundles,
    calibrations,
    catalog,
    events,
    exports,
    fixes,
    health,
    options,
    plan,
    preview,
    robot,
    sessions,
    sim,
    solve,
    stations,
    touches,
    transform,
)
from .service import Service
from .sim_rig import SimulatedRig
from .sources import RobotTcp, make_camera
from .store import StoreUnavailable, open_store
from .trusted_proxies import TrustedProxies
from .upload_rate import UploadRate

log = logging.getLogger("gantrycal.backend")
FRONTEND_DIR = Path(__file__).resolve().parents[1] / "frontend"
API = "/api/v1"
#: the interpreter's switch interval while the app runs (Python's default: 5 ms)
GIL_SWITCH_INTERVAL_S = 0.001


class BodyLimit:
    """Refuse request bodies over the cap with 413 — by Content-Length before reading, and by
    counting while streaming (chunked uploads)."""

    def __init__(self, app, settings: Settings) -> None:
        self.app = app
        self.default = settings.max_upload_bytes
        self.bundle = settings.max_bundle_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        limit = self.bundle if scope["path"] == f"{API}/bundles" else self.default
        for k, v in scope.get("headers", ()):
            if k == b"content-length":
                try:
                    length = int(v)
                except ValueError:
                    length = 0
                if length > limit:
                    return await _send_413(send, length, limit)
        seen = 0
        over = False
        responded = False

        async def limited():
            nonlocal seen, over
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > limit:
                    over = True
                    raise errors.PayloadTooLarge(
                        code="too_large", message_code="err_request_body_over",
                        params={"limit": str(limit)},
                        hint_items=[sentence("hint_request_body_over")], limit_bytes=limit)
            return msg

        async def guarded_send(msg):
            # frameworks may turn a failing body read into their own 400: answer 413 instead
            nonlocal responded
            if over:
                if not responded:
                    responded = True
                    await _send_413(send, seen, limit)
                return
            if msg["type"] == "http.response.start":
                responded = True
            await send(msg)

        try:
            await self.app(scope, limited, guarded_send)
        except errors.PayloadTooLarge:
            if not responded:
                await _send_413(send, seen, limit)


async def _send_413(send, length: int, limit: int) -> None:
    body = json.dumps(errors.error_body(
        "too_large", f"request body of {length}+ bytes is over the {limit} byte limit",
        "send smaller files, or start the server with a larger --max-upload-mb",
        size_bytes=length, limit_bytes=limit)).encode()
    await send({"type": "http.response.start", "status": 413,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


def _load_viewer_factory():
    """``backend.viewer.create_viewer`` (imported only when the 3D view is on: viser is slow
    to import), or None if it fails to import: the service runs without the 3D view."""
    try:
        from .viewer import create_viewer
    except Exception:  # a broken viewer must not take the calibration service down
        log.exception("backend.viewer failed to import; running without the 3D view")
        return None
    return create_viewer


def create_app(settings: Settings) -> FastAPI:
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    store = open_store(settings.store or settings.data_dir, data_dir=settings.data_dir,
                       cell_id=settings.cell_id, fallback_sqlite=settings.store_fallback)
    broker = EventBroker()
    rig = SimulatedRig(settings.sim_seed, store) if settings.source == "sim" else None
    camera = make_camera(settings, rig)
    robot_tcp = RobotTcp(store, rig)
    svc = Service(settings, store, broker, camera, robot_tcp, rig)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        # the event loop (the PLC's /transform) gets the GIL back from a busy request thread
        # (a bundle import) within 1 ms instead of 5 (docs/reliability.md §4)
        switch_s = sys.getswitchinterval()
        sys.setswitchinterval(min(switch_s, GIL_SWITCH_INTERVAL_S))
        if settings.analysis_timeout_s is not None:
            analysis.warm()
        if settings.upload_parse_timeout_s is not None:
            upload_parsing.warm()  # the first upload does not wait for a worker's imports
        if hasattr(camera, "watch"):
            camera.watch(lambda pair: broker.publish("camera", None, what="pair_ready", **pair))
        _drop_cut_off_work(svc)
        factory = _load_viewer_factory() if settings.viewer else None
        app.state.viewer = None
        if factory is not None:
            try:
                app.state.viewer = factory(app, settings)
            except Exception:
                log.exception("the 3D viewer failed to start; running without it")
        app.state.opcua = None
        if settings.opcua_url:  # the OPC UA server beside the REST API (docs/plc.md)
            from .opcua import start_opcua

            app.state.opcua = await start_opcua(svc, settings)
        try:
            yield
        finally:
            if app.state.opcua is not None:
                await app.state.opcua.stop()
            svc.plc.close()
            robot_tcp.flush()
            if hasattr(camera, "close"):
                camera.close()
            v = app.state.viewer
            for name in ("stop", "close"):
                if v is not None and hasattr(v, name):
                    try:
                        getattr(v, name)()
                    except Exception:
                        log.exception("viewer %s failed", name)
                    break
            if store.kind != "sqlite":  # its pool and listener thread (SQLite: one handle)
                store.close()
            sys.setswitchinterval(switch_s)

    app = FastAPI(
        title="gantrycal",
        version=calib_core.__version__,
        description="Guided hand-eye calibration for gantry robots with a 3D camera. "
        "Millimetres; `tool = cam2tool · cam`, `base = tool + tcp`.",
        lifespan=lifespan,
        dependencies=[Depends(require_token)],
    )
    app.state.settings = settings
    app.state.store = store
    app.state.events = broker
    app.state.sim = rig
    app.state.preview = CameraPreview(rig, settings.source)  # live preview (sim only)
    app.state.service = svc
    errors.install(app)
    for r in (health, sessions, touches, stations, solve, bundles, calibrations, robot,
              transform, sim, events, exports, plan, fixes, catalog, preview,
              options):
        app.include_router(r.router, prefix=API, responses=ERROR_RESPONSES)
    app.add_middleware(TransformFastPath, service=svc.registry, settings=settings)
    # shared with the station routes, which take their slot after their own checks
    app.state.upload_slots = SlotCounter(max_uploads=settings.max_concurrent_uploads)
    app.add_middleware(UploadSlots, slots=app.state.upload_slots)
    app.add_middleware(BodyLimit, settings=settings)  # caps the fast path too; 413 before 503
    # a flooding client, or one importing bundles all the time: 429 at the headers
    app.add_middleware(UploadRate, rate_per_s=settings.upload_rate_per_s,
                       burst=settings.upload_burst, import_share=settings.import_share,
                       import_burst_s=settings.import_burst_s,
                       trusted=TrustedProxies.of(settings))
    app.add_middleware(BodyDeadline, idle_timeout_s=settings.body_idle_timeout_s,
                       min_rate_bps=settings.body_min_rate_bps)  # times every body read
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=list(settings.cors_origins),
                           allow_methods=["*"], allow_headers=["*"],
                           expose_headers=["ETag"])

    # the 3D view's page and websocket, ahead of the static mount (503 while it is off)
    app.include_router(viser_relay.make_router(
        lambda: app.state.viewer.port if getattr(app.state, "viewer", None) else None,
        lambda sid: app.state.viewer and app.state.viewer.focus(sid)))

    if (FRONTEND_DIR / "index.html").is_file():
        app.mount("/", StaticFiles(directory=FRONTEND_DIR, html=True), name="frontend")
    else:
        @app.get("/", include_in_schema=False, response_class=HTMLResponse)
        def index() -> str:
            return (
                "<!doctype html><meta charset=utf-8><title>gantrycal</title>"
                "<h1>gantrycal</h1><p>The wizard is not installed. "
                "The API is documented at <a href=/docs>/docs</a> "
                f"(base path <code>{API}</code>).</p>"
            )
    return app


def _drop_cut_off_work(svc: Service) -> None:
    """What a killed server left unfinished: bundle imports still marked importing, and
    staging folders of processes that are gone (backend/staging.py)."""
    try:
        svc.bundles.drop_cut_off_imports()
        staging.sweep(svc.store.staging_root)
    except (OSError, StoreUnavailable, sqlite3.Error) as e:  # a read-only or absent store:
        log.warning("could not drop unfinished imports at start: %s", e)  # the writes say it
