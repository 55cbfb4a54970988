"""Station plans: where to put the gantry next, computed from the session's first capture."""

from __future__ import annotations

from collections.abc import Callable

from fastapi import APIRouter, Depends
from starlette.concurrency import run_in_threadpool

from calib_core.errors import DegenerateDataError
from calib_core.messages import sentence, untranslated
from calib_core.options import LIFTS
from calib_core.plan import PLANS, PlanKind, max_step_mm, paper_plan, recommended_plan

from ..deps import plc, station_analysis
from ..plc_plan import PlcPlanner

router = APIRouter(tags=["plan"])


def _plan(analysed: Callable, session_id: str, kind: str) -> dict:
    a, board, (w, h) = analysed(session_id, "P0", lift=LIFTS[0])
    if a is None:
        raise DegenerateDataError(message_code="err_plan_needs_p0",
                                  hint_code="hint_plan_capture_p0")
    if not a.usable:
        det = a.detection
        reason = (sentence(det.reason_code, **det.reason_params) if det.reason_code
                  else untranslated(det.reason))
        raise DegenerateDataError(message_code="err_plan_p0_not_found",
                                  params={"reason": reason}, hint=det.hint, station="P0",
                                  hint_items=[sentence(p["code"], **p["params"])
                                              for p in det.hint_parts])
    step = max_step_mm(a.detection.centres_px, a.centres_cam, (w, h),
                       diameter_mm=board.diameter_mm)
    if step < 10.0:
        raise DegenerateDataError(message_code="err_plan_no_room", params={"mm": f"{step:.0f}"},
                                  hint_code="hint_plan_no_room", step_mm=step)
    plan = (recommended_plan if kind == "recommended" else paper_plan)(a.tcp, step_mm=step)
    return {**plan.to_dict(), "max_step_mm": step, "from_station": "P0"}


@router.get("/sessions/{session_id}/plan")
async def station_plan(session_id: str, kind: PlanKind = PLANS[0],  # type: ignore[assignment]
                       analysed: Callable = Depends(station_analysis)) -> dict:
    """Named station TCPs (base mm) at the longest step that keeps the board in view."""
    return await run_in_threadpool(_plan, analysed, session_id, kind)


@router.get("/sessions/{session_id}/next_move")
async def next_move(session_id: str, arm: bool = True,
                    planner: PlcPlanner = Depends(plc)) -> dict:
    """The next station of the session's plan (or done); arrival at its TCP captures it."""
    return await run_in_threadpool(lambda: planner.next_move(session_id, arm=arm))
