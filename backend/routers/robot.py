from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from starlette.concurrency import run_in_threadpool

from calib_core.messages import sentence

from ..deps import service
from ..errors import NotFound
from ..models import RobotTcpIn
from ..service import Service, jsonable

router = APIRouter(tags=["robot"])


@router.post("/robot/tcp")
async def push_tcp(body: RobotTcpIn, request: Request, svc: Service = Depends(service)) -> dict:
    """The gateway pushes the robot's current TCP (base mm); touches from_robot use it."""
    entry = await run_in_threadpool(svc.robot.push, body.tcp, body.robot_id)
    svc.events.publish("robot_tcp", None, **entry)
    svc.plc.on_tcp(body.robot_id, entry["tcp"])  # arrival at a planned station: capture it
    return jsonable(entry)


@router.get("/camera")
def camera(svc: Service = Depends(service)) -> dict:
    """The camera source; for a folder source, the complete pairs waiting there, newest first."""
    cam = svc.camera
    out = {"source": cam.kind}
    if cam.kind == "folder":
        from ..sources import summary

        out["folder"] = str(cam.folder)
        out["pairs"] = [summary(p) for p in cam.pairs()[:20]]
    return out


@router.get("/robot/tcp")
def get_tcp(robot_id: str = "default", svc: Service = Depends(service)) -> dict:
    """The latest TCP of a robot (the simulated rig's TCP on --source sim)."""
    e = svc.robot.latest(robot_id)
    if e is None:
        raise NotFound(code="no_robot_tcp", message_code="err_no_robot_tcp",
                       params={"robot_id": robot_id},
                       hint_items=[sentence("hint_robot_tcp_gateway")])
    return jsonable(e)
