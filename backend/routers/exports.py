"""Hand-over: exports in controller/ROS conventions, the HTML report, the printable board.

Exports and reports are made from the stored solve outcome (``Calibration.stored_calibration``,
``Registry.accepted_calibration``), never by solving again: what is downloaded is what the
server applies at ``/transform``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

from fastapi import APIRouter, Depends, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from calib_core.board import Board, Polarity
from calib_core.board_print import board_pdf, board_svg
from calib_core.catalog import normalize_lang
from calib_core.exports import FILE_SUFFIXES, MEDIA_TYPES, ExportFormat, export_outcome
from calib_core.outcome import StoredCalibration
from calib_core.report import build_report_html, html_to_pdf

from ..deps import accepted_calibration, stored_calibration

router = APIRouter(tags=["exports"])


def _export(stored: StoredCalibration, fmt: str, name: str, lang: str = "en") -> Response:
    text = export_outcome(stored.outcome, fmt, session=stored.session, created=stored.solved_at,
                          lang=normalize_lang(lang))
    name = f"{name}{FILE_SUFFIXES.get(fmt, '.txt')}"
    return Response(text, media_type=MEDIA_TYPES.get(fmt, "text/plain"),
                    headers={"Content-Disposition": f'attachment; filename="{name}"'})


@router.get("/sessions/{session_id}/export", response_class=Response)
async def export_session(session_id: str, format: ExportFormat = "json", lang: str = "en",
                         read: Callable = Depends(stored_calibration)) -> Response:
    """The session's stored calibration in one export format (json, yaml-opencv, csv, ...);
    ``lang`` (en, zh-CN): the language of the comment lines."""
    stored = await run_in_threadpool(read, session_id)
    return _export(stored, format, f"gantrycal-{session_id}", lang)


@router.get("/calibrations/{calibration_id}/export", response_class=Response)
async def export_calibration(calibration_id: int, format: ExportFormat = "json",
                             lang: str = "en",
                             read: Callable = Depends(accepted_calibration)) -> Response:
    """An accepted calibration in one export format, as it was accepted (never changes; per
    ``lang`` of the comment lines)."""
    stored = await run_in_threadpool(read, calibration_id)
    return _export(stored, format, f"gantrycal-calibration-{calibration_id}", lang)


@router.get("/sessions/{session_id}/report", response_class=Response)
async def report(session_id: str, request: Request, format: Literal["html", "pdf"] = "html",
                 lang: str | None = None,
                 read: Callable = Depends(stored_calibration)) -> Response:
    """The calibration report of the session: self-contained HTML, or PDF (needs Chromium), in
    ``lang`` (en, zh-CN; default: the Accept-Language header)."""
    lang = normalize_lang(lang or request.headers.get("accept-language"))
    stored = await run_in_threadpool(lambda: read(session_id, report=True))
    # dated by the acceptance (else the solve): the same report every time it is downloaded
    created = stored.report_date
    html = await run_in_threadpool(
        lambda: build_report_html(stored.outcome, stored.session, created=created, lang=lang))
    if format == "pdf":
        pdf = await run_in_threadpool(lambda: html_to_pdf(html, created=created))
        name = f"gantrycal-report-{session_id}.pdf"
        return Response(pdf, media_type="application/pdf",
                        headers={"Content-Disposition": f'attachment; filename="{name}"'})
    return Response(html, media_type="text/html; charset=utf-8")


@router.get("/board", response_class=Response)
def printable_board(
    format: Literal["svg", "pdf"] = "svg", paper: Literal["A4", "A3"] = "A4",
    cols: int = Query(4, ge=2, le=64), rows: int = Query(11, ge=2, le=64),
    spacing_mm: float = Query(12.0, gt=0, le=1000), diameter_mm: float = Query(9.0, gt=0),
    polarity: Polarity = "dark_on_light",
) -> Response:
    """The printable 1:1 board (A–D labels, origin, 100 mm ruler) as SVG or PDF."""
    board = Board(cols=cols, rows=rows, spacing_mm=spacing_mm, diameter_mm=diameter_mm,
                  polarity=polarity)
    if format == "pdf":
        return Response(board_pdf(board, paper=paper), media_type="application/pdf")
    return Response(board_svg(board, paper=paper), media_type="image/svg+xml")
