from __future__ import annotations

import time

from fastapi import APIRouter, Depends, Request

import calib_core
from calib_core.options import defaults

from ..deps import store_description

router = APIRouter(tags=["health"])


@router.head("/health", include_in_schema=False)  # a monitor's probe; GET documents it
@router.get("/health")
def health(request: Request, store: dict = Depends(store_description)) -> dict:
    """Liveness and what this server is: version, camera source, whether a token is needed,
    the store (kind, cell, fallback to SQLite and why, database reachable)."""
    s = request.app.state.settings
    # still 200 (the process lives); "degraded" while the database cannot be reached, and on
    # the SQLite fallback (this cell's accepts are not in the plant's registry)
    status = ("ok" if store.get("reachable", True) and not store.get("fallback")
              else "degraded")
    return {"status": status, "version": calib_core.__version__, "source": s.source,
            "auth_required": bool(s.token), "operator_required": bool(s.require_operator),
            "preview": request.app.state.preview.available,
            "time": time.time(), "store": store, "defaults": defaults()}
