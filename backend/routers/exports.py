"""Hand-over: exports in controller/ROS conventions, the HTML report, the printable board."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, Query, Response
from starlette.concurrency import run_in_threadpool

from calib_core.board import Board
from calib_core.board_print import board_pdf, board_svg
from calib_core.exports import FILE_SUFFIXES, MEDIA_TYPES, export_outcome
from calib_core.pipeline import calibrate
from calib_core.report import build_report_html, html_to_pdf

from ..deps import service
from ..errors import NotFound
from ..service import Service, _no_session

router = APIRouter(tags=["exports"])
ExportFormat = Literal["json", "yaml-opencv", "csv", "matrix", "ros2", "conventions"]


def _solved(svc: Service, session_id: str):
    rec = svc.store.load_session(session_id)
    if rec is None:
        raise NotFound(f"no session {session_id!r}", code="session_not_found",
                       hint="list the sessions with GET /api/v1/sessions",
                       **_no_session(session_id))
    session = svc._core_session(rec, verification=True)
    outcome = calibrate(session, method=rec.setup["method"], lift=rec.setup["lift"])
    return session, outcome


@router.get("/sessions/{session_id}/export", response_class=Response)
async def export_session(session_id: str, format: ExportFormat = "json",
                         svc: Service = Depends(service)) -> Response:
    """The solved calibration in one export format (json, yaml-opencv, csv, matrix, ros2, ...)."""
    session, outcome = await run_in_threadpool(_solved, svc, session_id)
    text = export_outcome(outcome, format, session=session)
    name = f"gantrycal-{session_id}{FILE_SUFFIXES.get(format, '.txt')}"
    return Response(text, media_type=MEDIA_TYPES.get(format, "text/plain"),
                    headers={"Content-Disposition": f'attachment; filename="{name}"'})


@router.get("/sessions/{session_id}/report", response_class=Response)
async def report(session_id: str, format: Literal["html", "pdf"] = "html",
                 svc: Service = Depends(service)) -> Response:
    """The calibration report of the session: self-contained HTML, or PDF (needs Chromium)."""
    session, outcome = await run_in_threadpool(_solved, svc, session_id)
    html = await run_in_threadpool(build_report_html, outcome, session)
    if format == "pdf":
        pdf = await run_in_threadpool(html_to_pdf, html)
        name = f"gantrycal-report-{session_id}.pdf"
        return Response(pdf, media_type="application/pdf",
                        headers={"Content-Disposition": f'attachment; filename="{name}"'})
    return Response(html, media_type="text/html; charset=utf-8")


@router.get("/board", response_class=Response)
def printable_board(
    format: Literal["svg", "pdf"] = "svg", paper: Literal["A4", "A3"] = "A4",
    cols: int = Query(4, ge=2, le=64), rows: int = Query(11, ge=2, le=64),
    spacing_mm: float = Query(12.0, gt=0, le=1000), diameter_mm: float = Query(9.0, gt=0),
    polarity: Literal["dark_on_light", "light_on_dark"] = "dark_on_light",
) -> Response:
    """The printable 1:1 board (A–D labels, origin, 100 mm ruler) as SVG or PDF."""
    board = Board(cols=cols, rows=rows, spacing_mm=spacing_mm, diameter_mm=diameter_mm,
                  polarity=polarity)
    if format == "pdf":
        return Response(board_pdf(board, paper=paper), media_type="application/pdf")
    return Response(board_svg(board, paper=paper), media_type="image/svg+xml")
