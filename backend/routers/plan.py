"""Station plans: where to put the gantry next, computed from the session's first capture."""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

from fastapi import APIRouter, Depends
from starlette.concurrency import run_in_threadpool

from calib_core.errors import DegenerateDataError
from calib_core.plan import max_step_mm, paper_plan, recommended_plan

from ..deps import plc, station_analysis
from ..plc_plan import PlcPlanner

router = APIRouter(tags=["plan"])


def _plan(analysed: Callable, session_id: str, kind: str) -> dict:
    a, board, (w, h) = analysed(session_id, "P0", lift="plane")
    if a is None:
        raise DegenerateDataError(
            "the plan is computed from the first capture: capture P0 first",
            hint="capture station P0 with the whole board in view",
        )
    if not a.usable:
        raise DegenerateDataError(f"P0: the grid was not found ({a.detection.reason})",
                                  hint=a.detection.hint, station="P0")
    step = max_step_mm(a.detection.centres_px, a.centres_cam, (w, h),
                       diameter_mm=board.diameter_mm)
    if step < 10.0:
        raise DegenerateDataError(
            f"the board leaves too little room in the image for moves ({step:.0f} mm)",
            hint="centre the board in the view or move the camera farther away, then capture P0",
            step_mm=step,
        )
    plan = (recommended_plan if kind == "recommended" else paper_plan)(a.tcp, step_mm=step)
    return {**plan.to_dict(), "max_step_mm": step, "from_station": "P0"}


@router.get("/sessions/{session_id}/plan")
async def station_plan(session_id: str, kind: Literal["recommended", "paper"] = "recommended",
                       analysed: Callable = Depends(station_analysis)) -> dict:
    """Named station TCPs (base mm) at the longest step that keeps the board in view."""
    return await run_in_threadpool(_plan, analysed, session_id, kind)


@router.get("/sessions/{session_id}/next_move")
async def next_move(session_id: str, arm: bool = True,
                    planner: PlcPlanner = Depends(plc)) -> dict:
    """The next station of the session's plan (or done); arrival at its TCP captures it."""
    return await run_in_threadpool(lambda: planner.next_move(session_id, arm=arm))
