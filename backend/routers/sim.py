from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Body, Depends
from starlette.concurrency import run_in_threadpool

from calib_core.errors import InvalidInputError

from ..deps import events, sim_rig
from ..errors import Conflict
from ..events import EventBroker
from ..models import BoardPoseIn, JogIn
from ..sim_rig import SimulatedRig

router = APIRouter(tags=["sim"])


def _rig(sim: SimulatedRig | None) -> SimulatedRig:
    if sim is None:
        raise Conflict("this server runs without the simulated rig",
                       code="sim_disabled", hint="start it with --source sim")
    return sim


@router.get("/sim")
def sim_state(sim: SimulatedRig | None = Depends(sim_rig)) -> dict:
    """The simulated rig: current TCP, the TCP that centres the board in view, board moves."""
    return _rig(sim).state()


@router.get("/sim/truth")
def sim_truth(sim: SimulatedRig | None = Depends(sim_rig)) -> dict:
    """Ground truth of the simulation (cam2tool, board pose) — to check a result by script."""
    return _rig(sim).truth()


@router.post("/sim/jog")
def jog(body: JogIn, sim: SimulatedRig | None = Depends(sim_rig),
        broker: EventBroker = Depends(events)) -> dict:
    """Move the simulated gantry: {"tcp": [x, y, z]} absolute or {"delta": [dx, dy, dz]}."""
    rig = _rig(sim)
    if (body.tcp is None) == (body.delta is None):
        raise InvalidInputError("give exactly one of 'tcp' or 'delta'", field="tcp")
    target = body.tcp if body.tcp is not None else (
        rig.tcp + np.asarray(body.delta, float) if len(body.delta) == 3 else body.delta)
    rig.jog(target)
    broker.publish("sim", None, what="jog", tcp=rig.tcp.tolist())
    return rig.state()


@router.post("/sim/board")
async def move_board(body: BoardPoseIn = Body(default_factory=BoardPoseIn),
                     sim: SimulatedRig | None = Depends(sim_rig),
                     broker: EventBroker = Depends(events)) -> dict:
    """Move the simulated board: a given 4×4 board2base, or a random plausible new pose."""
    rig = _rig(sim)
    await run_in_threadpool(rig.move_board, body.board2base)
    broker.publish("sim", None, what="board_moved")
    return rig.state()


@router.post("/sim/reset")
def reset(sim: SimulatedRig | None = Depends(sim_rig),
          broker: EventBroker = Depends(events)) -> dict:
    """Put the simulated board back at its start pose and the gantry at the start TCP."""
    rig = _rig(sim)
    rig.reset()
    broker.publish("sim", None, what="reset", tcp=rig.tcp.tolist())
    return rig.state()
