from __future__ import annotations

from fastapi import APIRouter, Depends

from ..deps import registry
from ..models import ActivateIn
from ..registry import Registry

router = APIRouter(tags=["calibrations"])


@router.get("/calibrations")
def list_calibrations(robot_id: str | None = None, camera_id: str | None = None,
                      reg: Registry = Depends(registry)) -> list[dict]:
    """Accepted calibrations, newest first: who, when, method, verification figures, active."""
    return reg.list_calibrations(robot_id, camera_id)


@router.get("/calibrations/active")
def active_calibration(robot_id: str | None = None, camera_id: str | None = None,
                       reg: Registry = Depends(registry)) -> dict:
    """The active calibration of a robot/camera pair (cam2tool 4×4, R, T, verification)."""
    return reg.active_calibration(robot_id, camera_id)


@router.get("/calibrations/audit")
def audit(robot_id: str | None = None, camera_id: str | None = None, limit: int = 200,
          reg: Registry = Depends(registry)) -> list[dict]:
    """Accepts and activations, newest first: at, cell_id, action, actor, calibration_id."""
    return reg.audit(robot_id, camera_id, max(1, min(int(limit), 10_000)))


@router.get("/calibrations/{calibration_id}")
def get_calibration(calibration_id: int, reg: Registry = Depends(registry)) -> dict:
    """One calibration of the history, with its full solve result."""
    return reg.calibration(calibration_id)


@router.post("/calibrations/{calibration_id}/activate")
def activate(calibration_id: int, body: ActivateIn | None = None,
             reg: Registry = Depends(registry)) -> dict:
    """Make an older calibration the active one of its pair again (roll back); optional
    ``{"activated_by": ...}`` is the audit's actor."""
    return reg.activate(calibration_id, actor=body.activated_by if body else None)
