from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Depends

from calib_core.errors import InvalidInputError
from calib_core.transforms import base_from_camera

from ..config import Settings
from ..deps import registry, robot_tcp, settings
from ..errors import PayloadTooLarge
from ..models import TransformIn
from ..registry import Registry
from ..sources import RobotTcp

router = APIRouter(tags=["transform"])


@router.post("/transform")
async def transform(body: TransformIn, reg: Registry = Depends(registry),
                    robot: RobotTcp = Depends(robot_tcp),
                    config: Settings = Depends(settings)) -> dict:
    """Camera points (mm) → base frame with the active (or a named) calibration."""
    n = len(body.points)
    limit = config.max_transform_points
    if n > limit:
        raise PayloadTooLarge(f"{n} points in one call; the limit is {limit}",
                              code="too_large", hint="split the points over several calls",
                              points=n, limit=limit)
    cal_id, robot_id, camera_id, camera2tool = reg.transform_calibration(
        body.robot_id, body.camera_id, body.calibration_id, body.calibration_name)
    if body.tcp is not None:
        tcp = np.asarray(body.tcp, float)
        if tcp.shape != (3,) or not np.isfinite(tcp).all():
            raise InvalidInputError("tcp must be three finite numbers [x, y, z] in mm",
                                    field="tcp")
        tcp_source = "request"
    else:
        tcp, tcp_source = robot.require(robot_id)
    try:
        pts = np.asarray(body.points, float) if n else np.zeros((0, 3))
    except ValueError:  # ragged: some point is not three numbers
        pts = np.zeros((0, 0))
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.isfinite(pts).all():
        bad = next((i for i, p in enumerate(body.points)
                    if len(p) != 3 or not np.isfinite(p).all()), None)
        raise InvalidInputError(
            f"points[{bad}] must be three finite numbers [x, y, z] in mm",
            hint="drop invalid (NaN) camera points before sending", field=f"points[{bad}]",
        )
    base = base_from_camera(camera2tool, pts, tcp)
    return {"points_base": base.tolist(), "calibration_id": cal_id, "robot_id": robot_id,
            "camera_id": camera_id, "tcp": tcp.tolist(), "tcp_source": tcp_source}
