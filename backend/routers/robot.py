from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from starlette.concurrency import run_in_threadpool

from calib_core.jsonable import jsonable
from calib_core.messages import sentence

from ..deps import camera as camera_source
from ..deps import events, plc, robot_tcp
from ..events import EventBroker
from ..models import RobotTcpIn
from ..plc_plan import PlcPlanner
from ..sources import CameraSource, RobotTcp

router = APIRouter(tags=["robot"])


@router.post("/robot/tcp")
async def push_tcp(body: RobotTcpIn, request: Request, robot: RobotTcp = Depends(robot_tcp),
                   broker: EventBroker = Depends(events),
                   planner: PlcPlanner = Depends(plc)) -> dict:
    """The gateway pushes the robot's current TCP (base mm); touches from_robot use it."""
    entry = await run_in_threadpool(robot.push, body.tcp, body.robot_id)
    broker.publish("robot_tcp", None, **entry)
    planner.on_tcp(body.robot_id, entry["tcp"])  # arrival at a planned station: capture it
    return jsonable(entry)


@router.get("/camera")
def camera(cam: CameraSource = Depends(camera_source)) -> dict:
    """The camera source; for a folder source, the complete pairs waiting there, newest first."""
    out = {"source": cam.kind}
    if cam.kind == "folder":
        from ..sources import summary

        out["folder"] = str(cam.folder)
        out["pairs"] = [summary(p) for p in cam.pairs()[:20]]
    return out


@router.get("/robot/tcp")
def get_tcp(robot_id: str = "default", robot: RobotTcp = Depends(robot_tcp)) -> dict:
    """The latest TCP of a robot (the simulated rig's TCP on --source sim). Before the gateway
    pushed one: 200 with ``tcp: null`` and the ``reason`` (a state, not an error)."""
    e = robot.latest(robot_id)
    if e is None:
        said = sentence("err_no_robot_tcp", robot_id=robot_id)
        reason = {**said, "code": "no_robot_tcp", "message_code": "err_no_robot_tcp"}
        return {"robot_id": robot_id, "tcp": None, "source": "robot", "reason": reason,
                "hint_items": [sentence("hint_robot_tcp_gateway")]}
    return jsonable(e)
